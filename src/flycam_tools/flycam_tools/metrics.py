"""Measures of a flycam run (SPEC 7), on plain per-step numpy arrays.

The judge fills :class:`GroundTruthSeries` and :class:`DetectionSeries` from a bag
(:mod:`flycam_tools.bag`); the single-process reference loop fills them from its
in-memory state. Both then call the same functions here, so the numbers agree.

Conventions: K steps, N cameras (one per drone). Index ``k`` runs over the rows of
``steps`` (the step numbers themselves need not start at 0 or be contiguous, but must
increase), index ``i`` over ``agent_ids``. World frame: ENU, z up, origin at the
target's start. The camera centre is the drone's position (the ground truth carries no
camera offset); ``camera_rotation`` maps optical coordinates (x right, y down, z
forward) into world coordinates, as :func:`flycam_agent.geometry.project_points`
expects.

Choices written down here (SPEC 7 leaves them open):

- Formation error uses 3-D distances ``|x_i - x_j|``: the formation keeps its altitude
  (v_z = 0, SPEC 3), so the 3-D and horizontal errors differ only by altitude errors,
  which are formation errors too.
- Formation speed is the mean over drones of the horizontal speed ``|v_i,xy|``; the
  target speed is ``|v_t,xy|`` (cf. paper Fig. 9).
- A camera with no detection message at a step (``MISSING``) counts as not detecting.

Pure numpy (+ :mod:`flycam_agent.common.geometry`): no rclpy, no rosbags, no message types.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.contract import MISSING_DETECTION, DetectionStatus
from flycam_agent.common.geometry import FloatArray, in_image, project_points

__all__ = [
    "DETECTED",
    "DROPPED",
    "MISSING",
    "NOT_VISIBLE",
    "SERIES_COLUMNS",
    "SUMMARY_KEYS",
    "DetectionSeries",
    "GroundTruthSeries",
    "IntArray",
    "centre_distance",
    "detection_ratio",
    "first_step_below",
    "formation_error",
    "formation_speed",
    "lost_recovery",
    "neighbour_pairs",
    "ring_pairs",
    "summarise",
    "target_visible",
    "turn_response",
    "turn_steps",
    "view_ratio",
]

IntArray = NDArray[np.int64]

# Detection status codes of flycam_msgs/msg/Detection (the contract), and MISSING: no Detection
# message of this camera arrived for this step (not a message value).
DETECTED = int(DetectionStatus.DETECTED)
NOT_VISIBLE = int(DetectionStatus.NOT_VISIBLE)
DROPPED = int(DetectionStatus.DROPPED)
MISSING = MISSING_DETECTION

FULL_RATIO = 1.0
XY = slice(0, 2)  # horizontal components of an ENU vector
POSITION_DIM = 3
QUATERNION_DIM = 4

SUMMARY_KEYS: tuple[str, ...] = (
    "view_ratio_mean",
    "view_ratio_min",
    "steps",
    "n_cameras",
    "detection_ratio_mean",
    "detection_ratio_min",
    "formation_error_mean",
    "formation_error_max",
    "centre_distance_mean",
    "centre_distance_max",
    "formation_speed_mean",
    "target_speed_mean",
    "first_step_below_one",
)
"""Scalar keys of :func:`summarise`, in report order (the dict also holds ``"series"``)."""

SERIES_COLUMNS: tuple[str, ...] = (
    "step",
    "time",
    "view_ratio",
    "detection_ratio",
    "formation_error",
    "centre_distance",
    "formation_speed",
    "target_speed",
)
"""Keys of ``summarise(...)["series"]`` and the columns of the judge's steps.csv."""


def _as_float(name: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    """``value`` as a float64 array of exactly ``shape`` (-1 = any length), else ValueError."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, arr.shape, strict=True)):
        raise ValueError(f"{name} must have shape {shape} (-1 = any), got {arr.shape}")
    return arr


def _as_int(name: str, value: object, shape: tuple[int, ...]) -> IntArray:
    """``value`` as an int64 array of exactly ``shape`` (-1 = any length), else ValueError."""
    arr = np.asarray(value)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integers, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if arr.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, arr.shape, strict=True)):
        raise ValueError(f"{name} must have shape {shape} (-1 = any), got {arr.shape}")
    return arr


def _check_steps(steps: IntArray) -> None:
    if steps.size == 0:
        raise ValueError("a series needs at least one step, got 0")
    if steps.size > 1 and not np.all(np.diff(steps) > 0):
        raise ValueError(f"steps must be strictly increasing, got {steps[:10].tolist()}...")


def _check_ids(agent_ids: IntArray) -> None:
    if agent_ids.size == 0:
        raise ValueError("agent_ids is empty: a run needs at least one camera")
    if np.unique(agent_ids).size != agent_ids.size:
        raise ValueError(f"agent_ids must be unique, got {agent_ids.tolist()}")


@dataclass(frozen=True, eq=False)
class GroundTruthSeries:
    """Ground truth of a run, one row per step (from /flycam/ground_truth, flycam_msgs/WorldState).

    Attributes:
        steps: step numbers k, shape (K,), strictly increasing.
        time: sim time t [s] of each step, shape (K,).
        target_position: target centre [m; world ENU], shape (K, 3).
        target_velocity: target velocity [m/s; world ENU], shape (K, 3).
        agent_ids: drone ids i, shape (N,), same order in every per-drone array.
        drone_position: drone (and camera centre) position [m; world ENU], shape (K, N, 3).
        drone_velocity: drone velocity [m/s; world ENU], shape (K, N, 3).
        camera_rotation: camera rotation, optical (x right, y down, z forward) to world, shape (K, N, 3, 3).
        focal_px: pinhole focal length [px], shared by all cameras.
        width: image width W [px].
        height: image height H [px].
        drone_orientation: body attitude, quaternion (x, y, z, w) body to world, shape (K, N, 4); None if unknown.
        odom_origin: world position [m; world ENU] of each drone's odometry origin (its take-off point),
            shape (N, 3); None if unknown.
    """

    steps: IntArray
    time: FloatArray
    target_position: FloatArray
    target_velocity: FloatArray
    agent_ids: IntArray
    drone_position: FloatArray
    drone_velocity: FloatArray
    camera_rotation: FloatArray
    focal_px: float
    width: int
    height: int
    drone_orientation: FloatArray | None = None
    odom_origin: FloatArray | None = None

    def __post_init__(self) -> None:
        steps = _as_int("steps", self.steps, (-1,))
        _check_steps(steps)
        ids = _as_int("agent_ids", self.agent_ids, (-1,))
        _check_ids(ids)
        k, n = steps.size, ids.size
        fields: dict[str, object] = {
            "steps": steps,
            "agent_ids": ids,
            "time": _as_float("time", self.time, (k,)),
            "target_position": _as_float("target_position", self.target_position, (k, POSITION_DIM)),
            "target_velocity": _as_float("target_velocity", self.target_velocity, (k, POSITION_DIM)),
            "drone_position": _as_float("drone_position", self.drone_position, (k, n, POSITION_DIM)),
            "drone_velocity": _as_float("drone_velocity", self.drone_velocity, (k, n, POSITION_DIM)),
            "camera_rotation": _as_float("camera_rotation", self.camera_rotation, (k, n, POSITION_DIM, POSITION_DIM)),
        }
        if self.drone_orientation is not None:
            fields["drone_orientation"] = _as_float("drone_orientation", self.drone_orientation, (k, n, QUATERNION_DIM))
        if self.odom_origin is not None:
            fields["odom_origin"] = _as_float("odom_origin", self.odom_origin, (n, POSITION_DIM))
        focal = float(self.focal_px)
        if not (math.isfinite(focal) and focal > 0.0):
            raise ValueError(f"focal_px must be a positive finite number of pixels, got {self.focal_px}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or int(value) <= 0:
                raise ValueError(f"{name} must be a positive whole number of pixels, got {value}")
            fields[name] = int(value)
        fields["focal_px"] = focal
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    @property
    def n_steps(self) -> int:
        """Number of steps K."""
        return int(self.steps.size)

    @property
    def n_agents(self) -> int:
        """Number of drones (cameras) N."""
        return int(self.agent_ids.size)


@dataclass(frozen=True, eq=False)
class DetectionSeries:
    """What each camera reported (from /fc<i>/detection, flycam_msgs/Detection), one row per step.

    Attributes:
        steps: step numbers k, shape (K,), strictly increasing.
        agent_ids: drone ids i, shape (N,).
        status: DETECTED / NOT_VISIBLE / DROPPED, or MISSING when no message arrived, shape (K, N).
        uv: centred image coordinates (u right, v down) [px] of the detected target, NaN unless
            DETECTED, shape (K, N, 2).
        time: sim time [s] of each step (the detections' stamps), shape (K,); None if unknown.
    """

    steps: IntArray
    agent_ids: IntArray
    status: IntArray
    uv: FloatArray
    time: FloatArray | None = None

    def __post_init__(self) -> None:
        steps = _as_int("steps", self.steps, (-1,))
        _check_steps(steps)
        ids = _as_int("agent_ids", self.agent_ids, (-1,))
        _check_ids(ids)
        k, n = steps.size, ids.size
        status = _as_int("status", self.status, (k, n))
        known = np.isin(status, (DETECTED, NOT_VISIBLE, DROPPED, MISSING))
        if not np.all(known):
            raise ValueError(
                f"status must be DETECTED={DETECTED}, NOT_VISIBLE={NOT_VISIBLE}, DROPPED={DROPPED} or "
                f"MISSING={MISSING}, got {np.unique(status[~known]).tolist()}"
            )
        fields: dict[str, object] = {
            "steps": steps,
            "agent_ids": ids,
            "status": status,
            "uv": _as_float("uv", self.uv, (k, n, 2)),
        }
        if self.time is not None:
            fields["time"] = _as_float("time", self.time, (k,))
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    @property
    def n_steps(self) -> int:
        """Number of steps K."""
        return int(self.steps.size)

    @property
    def n_agents(self) -> int:
        """Number of drones (cameras) N."""
        return int(self.agent_ids.size)


def target_visible(gt: GroundTruthSeries) -> NDArray[np.bool_]:
    """Mask (K, N): the target centre, projected from ground truth, is in camera i's image at step k.

    "In the image" means in front of the camera (depth > 0) and inside
    ``[-W/2, W/2] x [-H/2, H/2]`` with the border counted as inside
    (:func:`flycam_agent.geometry.project_points` and :func:`~flycam_agent.geometry.in_image`).
    """
    visible = np.zeros((gt.n_steps, gt.n_agents), dtype=bool)
    for k in range(gt.n_steps):
        target = gt.target_position[k]
        for i in range(gt.n_agents):
            uv, in_front = project_points(target, gt.drone_position[k, i], gt.camera_rotation[k, i], gt.focal_px)
            visible[k, i] = bool(in_front[0] and in_image(uv, gt.width, gt.height)[0])
    return visible


def view_ratio(gt: GroundTruthSeries) -> FloatArray:
    """View ratio r(k) (SPEC 7), shape (K,): fraction of the N cameras whose image contains the target centre."""
    return np.asarray(target_visible(gt).mean(axis=1), dtype=np.float64)


def detection_ratio(det: DetectionSeries) -> FloatArray:
    """Detection-based ratio, shape (K,): fraction of the N cameras that reported DETECTED at step k."""
    return np.asarray((det.status == DETECTED).mean(axis=1), dtype=np.float64)


def ring_pairs(n_agents: int) -> list[tuple[int, int]]:
    """Ring neighbour pairs (i, i+1 mod N) as 0-based indices into ``agent_ids``.

    N = 1 has no pair, N = 2 has the single pair (0, 1), N >= 3 has N pairs.
    """
    if n_agents < 0:
        raise ValueError(f"number of agents must be >= 0, got {n_agents}")
    if n_agents < 2:
        return []
    if n_agents == 2:
        return [(0, 1)]
    return [(i, (i + 1) % n_agents) for i in range(n_agents)]


def neighbour_pairs(n_agents: int, neighbours: int = 2) -> list[tuple[int, int]]:
    """The pairs of the formation graph D (SPEC 4, ``neighbours`` nearest on the ring), 0-based, each once.

    ``neighbours`` = 2 gives :func:`ring_pairs` (in its order); k > 2 appends the pairs (i, i + d mod N)
    for d = 2 .. k/2, so the formation error covers every pair an agent keeps its distance to.
    """
    if isinstance(neighbours, bool) or not isinstance(neighbours, int) or neighbours < 2 or neighbours % 2:
        raise ValueError(f"neighbours must be an even integer >= 2, got {neighbours!r}")
    pairs = ring_pairs(n_agents)
    seen = {frozenset(p) for p in pairs}
    for offset in range(2, neighbours // 2 + 1):
        for i in range(n_agents):
            pair = (i, (i + offset) % n_agents)
            if pair[0] != pair[1] and frozenset(pair) not in seen:
                seen.add(frozenset(pair))
                pairs.append(pair)
    return pairs


def _pair_indices(gt: GroundTruthSeries, neighbour_pairs: Sequence[tuple[int, int]] | None) -> IntArray:
    pairs = ring_pairs(gt.n_agents) if neighbour_pairs is None else list(neighbour_pairs)
    arr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    bad = (arr < 0) | (arr >= gt.n_agents)
    if np.any(bad) or np.any(arr[:, 0] == arr[:, 1]):
        raise ValueError(
            f"neighbour pairs must be distinct 0-based indices below N = {gt.n_agents}, got {arr.tolist()}"
        )
    return arr


def formation_error(gt: GroundTruthSeries, neighbour_pairs: Sequence[tuple[int, int]] | None = None) -> FloatArray:
    """Formation error [m], shape (K,): mean over neighbour pairs of ``| |x_i(k) - x_j(k)| - d_ij(0) |``.

    ``neighbour_pairs`` are 0-based index pairs into ``agent_ids``; default :func:`ring_pairs`.
    Distances are 3-D, world frame; ``d_ij(0)`` is taken at the first row of the series.
    NaN at every step when there is no pair (N = 1).
    """
    pairs = _pair_indices(gt, neighbour_pairs)
    if pairs.shape[0] == 0:
        return np.full(gt.n_steps, np.nan)
    diff = gt.drone_position[:, pairs[:, 0], :] - gt.drone_position[:, pairs[:, 1], :]
    dist = np.linalg.norm(diff, axis=2)  # (K, P) [m]
    return np.asarray(np.abs(dist - dist[0]).mean(axis=1), dtype=np.float64)


def centre_distance(gt: GroundTruthSeries) -> FloatArray:
    """Horizontal distance [m], shape (K,), from the formation centroid (mean drone position) to the target."""
    centroid = gt.drone_position[:, :, XY].mean(axis=1)
    return np.asarray(np.linalg.norm(centroid - gt.target_position[:, XY], axis=1), dtype=np.float64)


def formation_speed(gt: GroundTruthSeries) -> tuple[FloatArray, FloatArray]:
    """Speeds [m/s] per step (cf. paper Fig. 9): (mean horizontal drone speed (K,), horizontal target speed (K,))."""
    drones = np.linalg.norm(gt.drone_velocity[:, :, XY], axis=2).mean(axis=1)
    target = np.linalg.norm(gt.target_velocity[:, XY], axis=1)
    return np.asarray(drones, dtype=np.float64), np.asarray(target, dtype=np.float64)


def first_step_below(steps: IntArray, ratio: FloatArray, threshold: float = FULL_RATIO) -> int | None:
    """First step number whose ratio is below ``threshold``, or None if there is none."""
    below = np.flatnonzero(np.asarray(ratio) < threshold)
    return int(np.asarray(steps)[below[0]]) if below.size else None


RECOVERY_HOLD_STEPS = 25
"""A ratio counts as recovered once it stays back for this many steps (1 s at dk = 0.04 s)."""


def lost_recovery(ratio: Sequence[float], *, start: int, steps: int) -> dict[str, float | int | None]:
    """Recovery from a forced loss of detections over steps ``start .. start + steps - 1``.

    Args:
        ratio: view ratio per step (index = step, from 0).
        start: first blacked-out step.
        steps: blackout length [steps], >= 1.

    Returns:
        ``before``: ratio at ``start - 1`` (1.0 if start is 0); ``min_after``: lowest ratio from
        ``start`` to the end; ``recovery_steps``: steps after the blackout's end until the ratio is back
        at ``before`` and stays there for ``RECOVERY_HOLD_STEPS`` steps (0 if it never dropped below; None if
        it never recovers within the run).
    """
    if steps < 1:
        raise ValueError(f"blackout steps must be >= 1, got {steps}")
    r = np.asarray(ratio, dtype=float)
    end = start + steps
    if not 0 <= start < end <= r.size:
        raise ValueError(f"blackout {start}..{end - 1} is outside the run of {r.size} steps")
    before = float(r[start - 1]) if start > 0 else FULL_RATIO
    after = r[start:]
    recovered: int | None = None
    if np.all(after >= before):
        recovered = 0
    else:
        for k in range(end, r.size):
            if np.all(r[k: k + RECOVERY_HOLD_STEPS] >= before) and k + RECOVERY_HOLD_STEPS <= r.size:
                recovered = k - end
                break
    return {"before": before, "min_after": float(after.min()), "recovery_steps": recovered}


TURN_RATE_MIN_DEG_S = 5.0
"""A target turning faster than this [deg/s] (4 s moving mean of its heading rate) is in a turn."""
TURN_SMOOTH_STEPS = 100
"""Moving-mean window [steps] of the heading rate (4 s at dk = 0.04 s: wiggles average out)."""
TURN_MIN_STEPS = 50
"""A turn lasts at least this many steps (2 s); shorter runs of fast heading change are wiggles."""


def turn_steps(target_velocity: FloatArray, control_period: float,
               rate_min_deg_s: float = TURN_RATE_MIN_DEG_S) -> NDArray[np.bool_]:
    """(K,) mask of the steps at which the target turns (Fig. 4's "turns").

    The heading is ``atan2(v_y, v_x)`` of the target velocity [m/s, world] (unwrapped); its rate
    [deg/s] is smoothed by a centred moving mean over :data:`TURN_SMOOTH_STEPS` steps and
    compared with ``rate_min_deg_s``; runs shorter than :data:`TURN_MIN_STEPS` are dropped. A
    target slower than 1 cm/s has no heading (not turning).
    """
    v = np.asarray(target_velocity, dtype=float)
    if v.ndim != 2 or v.shape[1] < 2:
        raise ValueError(f"target_velocity must be (K, 2 or 3) [m/s], got shape {v.shape}")
    moving = np.hypot(v[:, 0], v[:, 1]) > 0.01
    if v.shape[0] < 2:
        return np.zeros(v.shape[0], dtype=bool)
    heading = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    rate = np.degrees(np.gradient(heading, control_period))
    kernel = np.ones(TURN_SMOOTH_STEPS)
    first = (TURN_SMOOTH_STEPS - 1) // 2  # centred window, shorter at the ends (any K)
    total = np.convolve(rate, kernel)[first: first + rate.size]
    count = np.convolve(np.ones_like(rate), kernel)[first: first + rate.size]
    smooth = total / count
    mask = (np.abs(smooth) > rate_min_deg_s) & moving
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        if end - start < TURN_MIN_STEPS:
            mask[start:end] = False
    return np.asarray(mask)


def turn_response(ratio: Sequence[float], turning: NDArray[np.bool_]) -> dict[str, float | int | None]:
    """How the view ratio behaves in and out of the target's turns (paper Fig. 4: "dips at the turns").

    Returns the mean ratio over the turn steps and over the others (None when there are none), the
    number of turns (runs of consecutive turn steps), how many of them the ratio dipped in (fell
    below its value at the turn's start), and the steps after each such dip until the ratio is back
    at that value (the longest; None if some dip never recovers by the end of the run).
    """
    r = np.asarray(ratio, dtype=float)
    mask = np.asarray(turning, dtype=bool)
    if r.shape != mask.shape:
        raise ValueError(f"ratio and turn mask differ in length: {r.shape} vs {mask.shape}")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    turns = list(zip(edges[::2], edges[1::2], strict=True))
    dips = 0
    recovery: int | None = 0
    for start, end in turns:
        before = r[start]
        if np.all(r[start:end] >= before):
            continue
        dips += 1
        low = start + int(np.argmin(r[start:end]))
        back = np.flatnonzero(r[low:] >= before)
        if back.size == 0:
            recovery = None
        elif recovery is not None:
            recovery = max(recovery, int(low + back[0] - end) if low + back[0] > end else 0)
    return {
        "ratio_in_turns": float(r[mask].mean()) if mask.any() else None,
        "ratio_outside_turns": float(r[~mask].mean()) if (~mask).any() else None,
        "turns": len(turns),
        "turns_with_dip": dips,
        "recovery_steps_max": recovery if dips else 0,
    }


def _scalar(value: float | np.floating[Any]) -> float | None:
    """Plain float, NaN -> None (JSON null)."""
    out = float(value)
    return None if math.isnan(out) else out


def _stat(series: FloatArray | None, how: str) -> float | None:
    if series is None or series.size == 0 or np.all(np.isnan(series)):
        return None
    if how == "mean":
        return _scalar(np.nanmean(series))
    if how == "min":
        return _scalar(np.nanmin(series))
    if how == "max":
        return _scalar(np.nanmax(series))
    raise ValueError(f"unknown statistic {how!r}; expected 'mean', 'min' or 'max'")


def _listed(series: FloatArray | None, k: int) -> list[float | None]:
    if series is None:
        return [None] * k
    return [_scalar(x) for x in series]


def summarise(
    gt: GroundTruthSeries | None,
    det: DetectionSeries | None,
    *,
    neighbour_pairs: Sequence[tuple[int, int]] | None = None,
) -> dict[str, Any]:
    """Summary of a run: the :data:`SUMMARY_KEYS` scalars plus ``"series"`` (the :data:`SERIES_COLUMNS` lists).

    Either input may be None (a run without ground truth still has the detection-based
    measures, and vice versa); the measures it would give are then None. When both are
    given they must cover the same steps and agents. The result holds only ints, floats,
    None and lists, so it goes straight into JSON; NaN becomes None.

    Keys: ``view_ratio_mean/min`` (SPEC 7), ``steps`` (K), ``n_cameras`` (N),
    ``detection_ratio_mean/min``, ``formation_error_mean/max`` [m],
    ``centre_distance_mean/max`` [m], ``formation_speed_mean``, ``target_speed_mean`` [m/s],
    ``first_step_below_one`` (first step number with view ratio < 1, else None).
    """
    if gt is None and det is None:
        raise ValueError("summarise needs ground truth, detections or both; got neither")
    if gt is not None and det is not None:
        if not np.array_equal(gt.steps, det.steps):
            raise ValueError(f"ground truth and detections cover different steps ({gt.n_steps} vs {det.n_steps} rows)")
        if not np.array_equal(gt.agent_ids, det.agent_ids):
            raise ValueError(
                f"ground truth agents {gt.agent_ids.tolist()} differ from detection agents {det.agent_ids.tolist()}"
            )
    ref = gt if gt is not None else det
    assert ref is not None
    steps = ref.steps
    k = int(steps.size)

    view = view_ratio(gt) if gt is not None else None
    detected = detection_ratio(det) if det is not None else None
    form_err = formation_error(gt, neighbour_pairs) if gt is not None else None
    centre = centre_distance(gt) if gt is not None else None
    speeds = formation_speed(gt) if gt is not None else None
    time = gt.time if gt is not None else (det.time if det is not None else None)

    summary: dict[str, Any] = {
        "view_ratio_mean": _stat(view, "mean"),
        "view_ratio_min": _stat(view, "min"),
        "steps": k,
        "n_cameras": int(ref.agent_ids.size),
        "detection_ratio_mean": _stat(detected, "mean"),
        "detection_ratio_min": _stat(detected, "min"),
        "formation_error_mean": _stat(form_err, "mean"),
        "formation_error_max": _stat(form_err, "max"),
        "centre_distance_mean": _stat(centre, "mean"),
        "centre_distance_max": _stat(centre, "max"),
        "formation_speed_mean": _stat(speeds[0] if speeds else None, "mean"),
        "target_speed_mean": _stat(speeds[1] if speeds else None, "mean"),
        "first_step_below_one": first_step_below(steps, view) if view is not None else None,
    }
    summary["series"] = {
        "step": [int(s) for s in steps],
        "time": _listed(time, k),
        "view_ratio": _listed(view, k),
        "detection_ratio": _listed(detected, k),
        "formation_error": _listed(form_err, k),
        "centre_distance": _listed(centre, k),
        "formation_speed": _listed(speeds[0] if speeds else None, k),
        "target_speed": _listed(speeds[1] if speeds else None, k),
    }
    return summary
