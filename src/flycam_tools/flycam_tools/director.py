"""flycam-director: the best-view schedule of a run (SPEC 8) and its video.

``flycam-director BAG [--out DIR] [--overwrite] [--tau-min 50] [--tau-max 150] [--seed 0]
[--max-angle 135] [--video/--no-video] [--png STEP ...]`` reads the bag's ground truth and
detections, picks which camera to show at every step with :func:`best_view_schedule` and writes
into DIR (default ``<BAG>_director`` beside the bag; a DIR that is not empty is refused unless
``--overwrite``; everything is written into a staging folder first, so an error or Ctrl-C leaves
DIR as it was):

- ``schedule.csv``: one row per shot, columns ``start_step, end_step, agent_id, relaxed``
  (both steps inclusive; ``relaxed`` is :data:`RELAX_NONE` or the rule level that had to be
  dropped, see below);
- ``best_view.mp4`` (unless ``--no-video``): one frame per step at 25 fps (one step is 0.04 s,
  so the video runs in real time), H.264 in MP4, yuv420p, index first (plays in browsers and on
  GitHub; :mod:`flycam_tools.video`). Each frame shows the chosen camera's image
  enlarged 4 times (nearest neighbour) with the detected target marked by a cross, a strip of
  every camera below, and the caption ``step k  camera i``. Bags recorded in projection mode have
  no images; their frames show a synthetic view rendered from the ground truth
  (:func:`flycam_tools.frames.synthetic_view`);
- ``frame_<step>.png`` for every ``--png STEP`` (lossless copies of those frames).

The rule (SPEC 8). At a switch step k pick, among the cameras whose target is DETECTED at k, the
one whose detection is nearest its image centre (smallest ``|x~|``; ties go to the camera listed
first). Keep it for ``tau_v ~ U{tau_min, ..., tau_max}`` steps (whole steps, both ends included,
drawn from ``numpy.random.default_rng(seed)``, one draw per shot); the last shot is cut at the
end of the run, so it may be shorter than ``tau_min``. At the next switch the new camera must be

1. not the same camera as the one just shown ("same"),
2. not adjacent to it on the ring: the cameras listed just before and just after it in
   ``agent_ids``, cyclically, i.e. ids i - 1 and i + 1 mod N for ids 1..N ("adjacent"),
3. looking within ``max_angle_deg`` (135 deg, inclusive) of the one just shown: the angle between
   the new camera's optical axis at step k and the old camera's optical axis at step k - 1, its
   last step on screen ("angle").

When no detected camera satisfies all three, the rules are relaxed cumulatively in this order
and the shot records the level reached (its ``relaxed`` field):

- ``"angle"``: rule 3 dropped;
- ``"adjacent"``: rules 3 and 2 dropped (always the case for N <= 3, where every other camera
  is adjacent);
- ``"same"``: every rule dropped: the best detected camera, which may be the one just shown
  (then the picture simply continues; this happens only when no other camera detects the
  target);
- ``"detection"``: no camera detects the target at k: the camera just shown is kept (at the
  very first step: the first camera).

Pure Python + numpy + OpenCV + PyAV (+ rosbags to read the bag): no rclpy.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from flycam_agent.common import contract
from flycam_agent.common.geometry import FloatArray
from flycam_tools.bag import NS_PER_S, RunRecord, iter_messages, read_run
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import BagError, FlycamError
from flycam_tools.frames import TileInfo, UInt8Image, compose_frame, frame_layout, synthetic_view
from flycam_tools.metrics import DETECTED, DetectionSeries, GroundTruthSeries
from flycam_tools.outputs import OVERWRITE_OPTION, beside_bag, check_output_dir, staged_output
from flycam_tools.video import H264Writer

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_MAX_ANGLE_DEG",
    "DEFAULT_TAU_MAX",
    "DEFAULT_TAU_MIN",
    "RELAX_LEVELS",
    "RELAX_NONE",
    "VIDEO_FPS",
    "DirectorResult",
    "Shot",
    "best_view_schedule",
    "default_output_dir",
    "main",
    "read_schedule_csv",
    "run",
    "shot_of_rows",
    "viewing_directions",
    "write_schedule_csv",
]

PROG = "flycam-director"
EXIT_OK = 0
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
OUTPUT_SUFFIX = "_director"
SCHEDULE_FILE = "schedule.csv"
VIDEO_FILE = "best_view.mp4"
PNG_PATTERN = "frame_{step}.png"
VIDEO_FPS = 25.0
"""Frames per second of the video: one frame per control step of dk = 0.04 s, so it plays in real time."""
DEFAULT_TAU_MIN = 50
DEFAULT_TAU_MAX = 150
DEFAULT_MAX_ANGLE_DEG = 135.0
MAX_ANGLE_LIMIT_DEG = 180.0
ANGLE_TOLERANCE = 1e-12  # cos-space slack, so an angle of exactly max_angle_deg counts as within
IMAGE_TYPE = contract.AGENT_TOPIC_TYPES[contract.IMAGE]
FRAME_LAG_STEPS = 2
"""An image row is complete once an image this many steps later has been read (bags are in time order)."""
DEFAULT_TARGET_SIZE_M = 1.0
OWNED_FILES = (SCHEDULE_FILE, VIDEO_FILE, "frame_*.png")
"""What the director writes into DIR (replaced by ``--overwrite``)."""

RELAX_NONE = "none"
RELAX_ANGLE = "angle"
RELAX_ADJACENT = "adjacent"
RELAX_SAME = "same"
RELAX_DETECTION = "detection"
RELAX_LEVELS: tuple[str, ...] = (RELAX_NONE, RELAX_ANGLE, RELAX_ADJACENT, RELAX_SAME, RELAX_DETECTION)
"""Rule levels of a shot, from "every rule held" to "no camera detected the target" (module docstring)."""
CSV_COLUMNS: tuple[str, ...] = ("start_step", "end_step", "agent_id", "relaxed")


@dataclass(frozen=True)
class Shot:
    """One shot of the best-view video.

    Attributes:
        start_step: first step shown (a step number of the series, not a row index).
        end_step: last step shown, inclusive.
        agent_id: the camera (drone id) shown.
        relaxed: :data:`RELAX_NONE`, or the rule level that had to be dropped to pick this camera.
    """

    start_step: int
    end_step: int
    agent_id: int
    relaxed: str = RELAX_NONE

    def __post_init__(self) -> None:
        if self.end_step < self.start_step:
            raise ValueError(f"shot ends at step {self.end_step}, before its start step {self.start_step}")
        if self.relaxed not in RELAX_LEVELS:
            raise ValueError(f"relaxed must be one of {RELAX_LEVELS}, got {self.relaxed!r}")

    @property
    def is_relaxed(self) -> bool:
        """True when a rule had to be dropped to pick this shot's camera."""
        return self.relaxed != RELAX_NONE


def viewing_directions(gt: GroundTruthSeries) -> FloatArray:
    """Optical axes [unit; world ENU] of every camera at every step, shape (K, N, 3): ``camera_rotation[..., :, 2]``."""
    return np.asarray(gt.camera_rotation[..., :, 2], dtype=np.float64)


def _check_schedule_inputs(
    detections: DetectionSeries, directions: FloatArray, tau_min: int, tau_max: int, max_angle_deg: float
) -> FloatArray:
    """Unit viewing directions (K, N, 3), or ValueError naming the bad input."""
    for name, value in (("tau_min", tau_min), ("tau_max", tau_max)):
        if isinstance(value, bool) or int(value) != value:
            raise ValueError(f"{name} must be a whole number of steps, got {value!r}")
    if tau_min < 1:
        raise ValueError(f"tau_min must be >= 1 step, got {tau_min}")
    if tau_max < tau_min:
        raise ValueError(f"tau_max must be >= tau_min ({tau_min}), got {tau_max}")
    if not (math.isfinite(max_angle_deg) and 0.0 <= max_angle_deg <= MAX_ANGLE_LIMIT_DEG):
        raise ValueError(f"max_angle_deg must be in [0, 180] degrees, got {max_angle_deg}")
    dirs = np.asarray(directions, dtype=np.float64)
    want = (detections.n_steps, detections.n_agents, 3)
    if dirs.shape != want:
        raise ValueError(f"viewing_directions must have shape {want} (steps, cameras, 3), got {dirs.shape}")
    norms = np.linalg.norm(dirs, axis=2)
    if not np.all(np.isfinite(norms)) or np.any(norms <= 0.0):
        bad = np.argwhere(~np.isfinite(norms) | (norms <= 0.0))[0]
        raise ValueError(
            f"viewing direction of camera {int(detections.agent_ids[bad[1]])} at step "
            f"{int(detections.steps[bad[0]])} is {dirs[bad[0], bad[1]].tolist()}: not a finite non-zero vector"
        )
    return np.asarray(dirs / norms[..., None], dtype=np.float64)


def _ring_adjacent(n: int, previous: int) -> np.ndarray:
    """Mask (N,) of the cameras next to index ``previous`` on the ring (never ``previous`` itself)."""
    index = np.arange(n)
    diff = (index - previous) % n
    return np.asarray(((diff == 1) | (diff == n - 1)) & (index != previous), dtype=bool)


def _pick(
    row: int,
    previous: int | None,
    detections: DetectionSeries,
    directions: FloatArray,
    cos_max: float,
) -> tuple[int, str]:
    """Camera index to show from row ``row`` on, and the rule level that allowed it."""
    uv = detections.uv[row]
    detected = (detections.status[row] == DETECTED) & np.all(np.isfinite(uv), axis=1)
    score = np.where(detected, np.hypot(uv[:, 0], uv[:, 1]), np.inf)
    if not np.any(detected):
        return (0 if previous is None else previous), RELAX_DETECTION
    if previous is None:
        return int(np.argmin(score)), RELAX_NONE
    n = detections.n_agents
    not_same = np.arange(n) != previous
    not_adjacent = ~_ring_adjacent(n, previous)
    within = directions[row] @ directions[row - 1, previous] >= cos_max - ANGLE_TOLERANCE
    levels = (
        (RELAX_NONE, not_same & not_adjacent & within),
        (RELAX_ANGLE, not_same & not_adjacent),
        (RELAX_ADJACENT, not_same),
        (RELAX_SAME, np.ones(n, dtype=bool)),
    )
    for level, allowed in levels:
        candidates = detected & allowed
        if np.any(candidates):
            return int(np.argmin(np.where(candidates, score, np.inf))), level
    raise AssertionError("unreachable: some camera is detected")


def best_view_schedule(
    detections: DetectionSeries,
    viewing_directions: FloatArray,
    *,
    tau_min: int = DEFAULT_TAU_MIN,
    tau_max: int = DEFAULT_TAU_MAX,
    seed: int = 0,
    max_angle_deg: float = DEFAULT_MAX_ANGLE_DEG,
) -> list[Shot]:
    """The best-view schedule of SPEC 8 (rules and relaxation order in the module docstring).

    Args:
        detections: what each camera reported, K steps x N cameras.
        viewing_directions: optical axes [world ENU; any positive length], shape (K, N, 3), e.g.
            :func:`viewing_directions` of the ground truth.
        tau_min, tau_max: shot length bounds [steps], 1 <= tau_min <= tau_max; lengths are drawn
            uniformly from the whole numbers tau_min..tau_max.
        seed: seed of the shot-length draws.
        max_angle_deg: largest allowed angle [deg] between consecutive cameras' optical axes.

    Returns:
        Shots in order; together they cover every step of ``detections`` exactly once.
    """
    dirs = _check_schedule_inputs(detections, viewing_directions, tau_min, tau_max, max_angle_deg)
    rng = np.random.default_rng(seed)
    cos_max = math.cos(math.radians(max_angle_deg))
    shots: list[Shot] = []
    row, previous = 0, None
    while row < detections.n_steps:
        col, level = _pick(row, previous, detections, dirs, cos_max)
        length = int(rng.integers(int(tau_min), int(tau_max) + 1))
        end = min(row + length, detections.n_steps) - 1
        shots.append(
            Shot(int(detections.steps[row]), int(detections.steps[end]), int(detections.agent_ids[col]), level)
        )
        previous, row = col, end + 1
    return shots


def shot_of_rows(shots: Sequence[Shot], steps: Sequence[int] | np.ndarray) -> np.ndarray:
    """Index into ``shots`` of the shot showing each step of ``steps``, shape (K,); ValueError if one is uncovered."""
    step_arr = np.asarray(steps, dtype=np.int64)
    out = np.full(step_arr.size, -1, dtype=np.int64)
    for index, shot in enumerate(shots):
        out[(step_arr >= shot.start_step) & (step_arr <= shot.end_step)] = index
    if np.any(out < 0):
        raise ValueError(f"steps {step_arr[out < 0][:5].tolist()} are in no shot")
    return out


def write_schedule_csv(path: str | os.PathLike[str], shots: Sequence[Shot]) -> Path:
    """Write ``shots`` as CSV (:data:`CSV_COLUMNS`) and return the path."""
    out = Path(path)
    with out.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for shot in shots:
            writer.writerow([shot.start_step, shot.end_step, shot.agent_id, shot.relaxed])
    return out


def read_schedule_csv(path: str | os.PathLike[str]) -> list[Shot]:
    """Read a schedule written by :func:`write_schedule_csv`."""
    with Path(path).open(newline="", encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    return [Shot(int(r["start_step"]), int(r["end_step"]), int(r["agent_id"]), r["relaxed"]) for r in rows]


# --------------------------------------------------------------------------- the video


def default_output_dir(bag: str | os.PathLike[str]) -> Path:
    """``<BAG>_director`` beside the bag (:func:`flycam_tools.outputs.beside_bag`)."""
    return beside_bag(bag, OUTPUT_SUFFIX)


def _target_size(record: RunRecord) -> float:
    """The scenario's ``target_size`` [m] from the bag metadata, else 1 m."""
    try:
        document = yaml.safe_load(record.scenario_yaml or "")
        value = document["/**"]["ros__parameters"]["target_size"]
        size = float(value)
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return DEFAULT_TARGET_SIZE_M
    return size if math.isfinite(size) and size > 0 else DEFAULT_TARGET_SIZE_M


def _image_array(bag: Path, topic: str, msg: Any) -> UInt8Image:
    """RGB (H, W, 3) uint8 of a sensor_msgs/Image (rgb8, bgr8 or mono8)."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(str(msg.encoding))
    if channels is None:
        raise BagError(f"{bag}: {topic}: image encoding {msg.encoding!r} is not supported (rgb8, bgr8, mono8)")
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < width * channels or data.size < height * step:
        raise BagError(f"{bag}: {topic}: image of {width}x{height} px has {data.size} bytes with row step {step}")
    pixels = data[: height * step].reshape(height, step)[:, : width * channels].reshape(height, width, channels)
    if channels == 1:
        return np.ascontiguousarray(np.repeat(pixels, 3, axis=2))
    return np.ascontiguousarray(pixels[..., ::-1] if msg.encoding == "bgr8" else pixels)


def _image_rows(record: RunRecord, gt: GroundTruthSeries) -> Iterator[tuple[int, dict[int, UInt8Image]]]:
    """(row, {camera index: RGB image}) for every ground-truth row, in order; empty dicts without images.

    Images are matched to rows by their header stamp; the bag is read once, in time order,
    holding only the last :data:`FRAME_LAG_STEPS` rows in memory.
    """
    col_of = {contract.drone_topic(int(agent), contract.IMAGE): col for col, agent in enumerate(gt.agent_ids)}
    row_of_ns = {round(float(t) * NS_PER_S): row for row, t in enumerate(gt.time)}
    pending: dict[int, dict[int, UInt8Image]] = {}
    next_row = 0
    bag = record.path
    for topic, msgtype, _timestamp, msg in iter_messages(bag, topics=list(col_of)):
        if msgtype != IMAGE_TYPE:
            continue
        stamp_ns = int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
        row = row_of_ns.get(stamp_ns)
        if row is None or row < next_row:  # no such step, or a late duplicate of a shown one
            continue
        pending.setdefault(row, {}).setdefault(col_of[topic], _image_array(bag, topic, msg))
        while next_row <= row - FRAME_LAG_STEPS:
            yield next_row, pending.pop(next_row, {})
            next_row += 1
    while next_row < gt.n_steps:
        yield next_row, pending.pop(next_row, {})
        next_row += 1


@dataclass(frozen=True)
class DirectorResult:
    """What :func:`run` wrote.

    Attributes:
        shots: the schedule.
        schedule_path: schedule.csv.
        video_path: best_view.mp4, None with ``video=False``.
        png_paths: the ``frame_<step>.png`` files.
        n_frames: frames written to the video (one per step).
        synthetic_frames: frames whose chosen camera had no recorded image (synthetic view shown).
    """

    shots: list[Shot]
    schedule_path: Path
    video_path: Path | None
    png_paths: tuple[Path, ...]
    n_frames: int
    synthetic_frames: int


def _tiles(
    gt: GroundTruthSeries,
    det: DetectionSeries,
    row: int,
    images: Mapping[int, UInt8Image],
    target_size: float,
) -> tuple[list[TileInfo], list[bool]]:
    """One tile per camera (recorded image, else the synthetic view) and which ones are synthetic."""
    tiles, synthetic = [], []
    for col, agent in enumerate(gt.agent_ids):
        image = images.get(col)
        if image is None or image.shape[:2] != (gt.height, gt.width):
            image = synthetic_view(
                gt.drone_position[row, col], gt.camera_rotation[row, col], gt.target_position[row],
                focal_px=gt.focal_px, width=gt.width, height=gt.height, target_size=target_size,
            )
            synthetic.append(True)
        else:
            synthetic.append(False)
        uv = det.uv[row, col]
        detected = int(det.status[row, col]) == DETECTED and bool(np.all(np.isfinite(uv)))
        tiles.append(TileInfo(str(int(agent)), image, (float(uv[0]), float(uv[1])) if detected else None))
    return tiles, synthetic


def run(
    bag: str | os.PathLike[str],
    output_dir: str | os.PathLike[str],
    *,
    tau_min: int = DEFAULT_TAU_MIN,
    tau_max: int = DEFAULT_TAU_MAX,
    seed: int = 0,
    max_angle_deg: float = DEFAULT_MAX_ANGLE_DEG,
    video: bool = True,
    png_steps: Sequence[int] = (),
) -> DirectorResult:
    """Schedule, CSV, video and PNG frames of one bag (headless entry point of ``flycam-director``).

    Raises :class:`~flycam_tools.errors.FlycamError` (BagError for bag problems) and ValueError for bad options.
    """
    record = read_run(bag)
    gt, det = record.ground_truth, record.detections
    if gt is None:
        raise BagError(f"{record.path}: no /flycam/ground_truth: the director needs the cameras' viewing directions")
    if det is None:
        raise BagError(f"{record.path}: no /fc<i>/detection messages: nothing to choose the best view from")
    shots = best_view_schedule(
        det, viewing_directions(gt), tau_min=tau_min, tau_max=tau_max, seed=seed, max_angle_deg=max_angle_deg
    )
    unknown = sorted(set(int(s) for s in png_steps) - set(int(s) for s in gt.steps))
    if unknown:
        raise ValueError(f"--png steps {unknown} are not steps of the run ({gt.steps[0]}..{gt.steps[-1]})")
    out = Path(output_dir)
    with staged_output(out, owned=OWNED_FILES) as stage:
        try:
            write_schedule_csv(stage / SCHEDULE_FILE, shots)
        except OSError as err:
            raise FlycamError(f"{out}: cannot write the schedule: {err.strerror or err}") from err
        if not video and not png_steps:
            return DirectorResult(shots, out / SCHEDULE_FILE, None, (), 0, 0)
        frames, synthetic_count, pngs = _write_frames(record, gt, det, shots, stage, video=video, png_steps=png_steps)
    return DirectorResult(shots, out / SCHEDULE_FILE, out / VIDEO_FILE if video else None,
                          tuple(out / p.name for p in pngs), frames, synthetic_count)


def _write_frames(
    record: RunRecord,
    gt: GroundTruthSeries,
    det: DetectionSeries,
    shots: Sequence[Shot],
    out: Path,
    *,
    video: bool,
    png_steps: Sequence[int],
) -> tuple[int, int, list[Path]]:
    """Write best_view.mp4 (if ``video``) and the PNG frames into ``out``: (frames, synthetic frames, PNGs)."""

    shot_index = shot_of_rows(shots, gt.steps)
    col_of = {int(a): c for c, a in enumerate(gt.agent_ids)}
    layout = frame_layout(gt.n_agents, gt.width, gt.height)
    target_size = _target_size(record)
    writer = H264Writer(out / VIDEO_FILE, layout.width, layout.height, VIDEO_FPS) if video else None
    wanted_png = {int(s) for s in png_steps}
    png_paths: list[Path] = []
    frames = synthetic_count = 0
    try:
        for row, images in _image_rows(record, gt):
            step = int(gt.steps[row])
            if writer is None and step not in wanted_png:
                continue
            shot = shots[int(shot_index[row])]
            chosen = col_of[shot.agent_id]
            tiles, synthetic = _tiles(gt, det, row, images, target_size)
            frame = compose_frame(tiles, chosen, f"step {step}  camera {shot.agent_id}", layout=layout)
            if writer is not None:
                writer.write(frame)
                frames += 1
                synthetic_count += int(synthetic[chosen])
            if step in wanted_png:
                png = out / PNG_PATTERN.format(step=step)
                if not cv2.imwrite(str(png), frame):
                    raise FlycamError(f"{png}: cannot write the PNG frame")
                png_paths.append(png)
    finally:
        if writer is not None:
            writer.close()
    return frames, synthetic_count, png_paths


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog=PROG,
        description="Best-view schedule (SPEC 8) of a recorded flycam run: schedule.csv and best_view.mp4.",
    )
    parser.add_argument("bag", metavar="BAG", help="run bag: a rosbag2 directory (or a bare .mcap file)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help=f"output directory (default: <BAG>{OUTPUT_SUFFIX} beside the bag)")
    parser.add_argument(OVERWRITE_OPTION, action="store_true",
                        help="write into a DIR that is not empty, replacing the director's earlier results in it")
    parser.add_argument("--tau-min", type=int, default=DEFAULT_TAU_MIN, help="shortest shot [steps] (default 50)")
    parser.add_argument("--tau-max", type=int, default=DEFAULT_TAU_MAX, help="longest shot [steps] (default 150)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the shot lengths (default 0)")
    parser.add_argument("--max-angle", type=float, default=DEFAULT_MAX_ANGLE_DEG, dest="max_angle_deg",
                        help="largest angle between consecutive cameras' optical axes [deg] (default 135)")
    parser.add_argument("--video", action=argparse.BooleanOptionalAction, default=True,
                        help="write best_view.mp4 (default: yes)")
    parser.add_argument("--png", type=int, action="append", default=[], metavar="STEP",
                        help="also write frame_<STEP>.png (repeatable)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0, or 2 on any error)."""
    args = _parser().parse_args(argv)
    out = Path(args.out) if args.out is not None else default_output_dir(args.bag)
    try:
        check_output_dir(out, overwrite=args.overwrite, typed=args.out is not None)
        result = run(
            args.bag, out, tau_min=args.tau_min, tau_max=args.tau_max, seed=args.seed,
            max_angle_deg=args.max_angle_deg, video=args.video, png_steps=args.png,
        )
    except (FlycamError, ValueError) as err:
        print(f"{PROG}: error: {FlycamError(str(err))}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing written to {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    relaxed = sum(1 for s in result.shots if s.is_relaxed)
    print(f"{len(result.shots)} shots, {relaxed} with a relaxed rule; schedule {result.schedule_path}")
    if result.video_path is not None:
        print(f"video {result.video_path}: {result.n_frames} frames at {VIDEO_FPS:g} fps, H.264"
              + (f" ({result.synthetic_frames} synthetic)" if result.synthetic_frames else ""))
    for png in result.png_paths:
        print(f"frame {png}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
