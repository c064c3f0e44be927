"""flycam-director on small bags: schedule.csv, an MP4 with one frame per step, PNG frames, errors."""

from __future__ import annotations

import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from flycam_agent.common.geometry import look_at_optical, project_points
from flycam_tools import director
from flycam_tools.bag import agent_namespace, open_run_writer, stamp_message, write_detections, write_ground_truth
from flycam_tools.frames import frame_layout, synthetic_view
from flycam_tools.metrics import DETECTED, NOT_VISIBLE, DetectionSeries, GroundTruthSeries

K, N, W = 30, 6, 100
FOCAL = 153.884
DK = 0.04
RADIUS, ALTITUDE = 15.0, 10.0


def ring_run() -> tuple[GroundTruthSeries, DetectionSeries]:
    """Six cameras on a ring, all looking at the start point, while the target drives along +x at 3 m/s."""
    steps = np.arange(K)
    az = 2 * math.pi * np.arange(N) / N
    start = np.stack([RADIUS * np.cos(az), RADIUS * np.sin(az), np.full(N, ALTITUDE)], axis=1)
    position = np.tile(start, (K, 1, 1)) + (steps * DK * 1.0)[:, None, None] * np.array([1.0, 0.0, 0.0])
    target = np.stack([steps * DK * 3.0, np.zeros(K), np.full(K, 0.5)], axis=1)
    rotation = np.array([[look_at_optical(position[k, i], np.zeros(3)) for i in range(N)] for k in range(K)])
    gt = GroundTruthSeries(
        steps=steps, time=steps * DK, target_position=target,
        target_velocity=np.tile([3.0, 0.0, 0.0], (K, 1)), agent_ids=np.arange(N) + 1,
        drone_position=position, drone_velocity=np.tile([1.0, 0.0, 0.0], (K, N, 1)),
        camera_rotation=rotation, focal_px=FOCAL, width=W, height=W,
    )
    uv = np.array([[project_points(target[k], position[k, i], rotation[k, i], FOCAL)[0][0] for i in range(N)]
                   for k in range(K)])
    status = np.full((K, N), DETECTED)
    status[10:14, 0] = NOT_VISIBLE  # a gap in camera 1
    det = DetectionSeries(steps=steps, agent_ids=gt.agent_ids, status=status,
                          uv=np.where((status == DETECTED)[..., None], uv, np.nan), time=gt.time)
    return gt, det


def render(gt: GroundTruthSeries, k: int, i: int) -> np.ndarray:
    return synthetic_view(gt.drone_position[k, i], gt.camera_rotation[k, i], gt.target_position[k],
                          focal_px=gt.focal_px, width=gt.width, height=gt.height)


def write_ring_bag(path: Path, *, images: bool) -> tuple[Path, GroundTruthSeries, DetectionSeries]:
    gt, det = ring_run()
    with open_run_writer(path, scenario_yaml="/**:\n  ros__parameters:\n    target_size: 1.0\n",
                         version="test") as writer:
        write_ground_truth(writer, gt)
        write_detections(writer, det)
        if images:
            types = writer.typestore.types
            for k in range(K):
                for i in range(N):
                    rgb = render(gt, k, i)
                    if i == 1:
                        rgb = rgb.copy()
                        rgb[:, :, 2] = 255  # mark camera 2's images, to see whose image a frame shows
                    msg = types["sensor_msgs/msg/Image"](
                        header=types["std_msgs/msg/Header"](stamp=stamp_message(writer.typestore, k * DK),
                                                            frame_id=f"fc{i + 1}/camera_optical"),
                        height=W, width=W, encoding="rgb8", is_bigendian=0, step=W * 3,
                        data=rgb.reshape(-1),
                    )
                    writer.write(f"{agent_namespace(i + 1)}/camera/image_raw", msg)
    return path, gt, det


def read_video(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_rendered_bag_gives_one_frame_per_step(tmp_path: Path) -> None:
    bag, gt, det = write_ring_bag(tmp_path / "run", images=True)
    out = tmp_path / "director"
    result = director.run(bag, out, tau_min=5, tau_max=9, seed=3, png_steps=(0, 12))
    expected = director.best_view_schedule(det, director.viewing_directions(gt), tau_min=5, tau_max=9, seed=3)
    assert result.shots == expected
    assert director.read_schedule_csv(out / "schedule.csv") == expected
    assert result.n_frames == K and result.synthetic_frames == 0
    frames = read_video(out / "best_view.mp4")
    layout = frame_layout(N, W, W)
    assert len(frames) == K
    assert frames[0].shape == (layout.height, layout.width, 3)
    capture = cv2.VideoCapture(str(out / "best_view.mp4"))
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(director.VIDEO_FPS)
    capture.release()
    # the PNG frames (lossless) show the chosen camera's recorded image, enlarged 4x (top-left block)
    shown = {int(s): shot.agent_id for shot in expected for s in range(shot.start_step, shot.end_step + 1)}
    x0, y0 = layout.big_origin
    for step in (0, 12):
        png = cv2.imread(str(out / f"frame_{step}.png"))
        agent = shown[step]
        image = render(gt, step, agent - 1)
        if agent == 2:
            image[:, :, 2] = 255
        assert np.array_equal(png[y0:y0 + 8, x0:x0 + 8], np.repeat(np.repeat(image[:2, :2, ::-1], 4, 0), 4, 1))
    # and the video frames are those frames, up to the MPEG-4 compression
    png0 = cv2.imread(str(out / "frame_0.png")).astype(float)
    assert np.abs(frames[0].astype(float) - png0).mean() < 8.0


def test_camera_two_marked_images_appear_when_it_is_chosen(tmp_path: Path) -> None:
    """The big view of every frame comes from the chosen camera: camera 2's images are tinted blue."""
    bag, gt, _det = write_ring_bag(tmp_path / "run", images=True)
    result = director.run(bag, tmp_path / "d", tau_min=3, tau_max=3, seed=0)
    frames = read_video(tmp_path / "d" / "best_view.mp4")
    layout = frame_layout(N, W, W)
    x0, y0 = layout.big_origin
    rows = director.shot_of_rows(result.shots, gt.steps)
    for k, frame in enumerate(frames):
        big = frame[y0:y0 + W * 4, x0:x0 + W * 4].astype(float)
        tinted = big[..., 0].mean() > 200  # BGR: blue channel saturated
        assert tinted == (result.shots[rows[k]].agent_id == 2), k


def test_projection_bag_gets_a_synthetic_view(tmp_path: Path) -> None:
    bag, gt, _ = write_ring_bag(tmp_path / "run", images=False)
    result = director.run(bag, tmp_path / "d", tau_min=4, tau_max=6, png_steps=(5,))
    assert result.n_frames == K and result.synthetic_frames == K
    assert len(read_video(tmp_path / "d" / "best_view.mp4")) == K
    png = cv2.imread(str(tmp_path / "d" / "frame_5.png"))
    layout = frame_layout(N, W, W)
    x0, y0 = layout.big_origin
    agent = next(s.agent_id for s in result.shots if s.start_step <= 5 <= s.end_step)
    image = render(gt, 5, agent - 1)
    assert np.array_equal(png[y0:y0 + 4, x0:x0 + 4], np.repeat(np.repeat(image[:1, :1, ::-1], 4, 0), 4, 1))


def test_no_video(tmp_path: Path) -> None:
    bag, _, _ = write_ring_bag(tmp_path / "run", images=False)
    result = director.run(bag, tmp_path / "d", video=False)
    assert result.video_path is None and result.n_frames == 0
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["schedule.csv"]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, _, _ = write_ring_bag(tmp_path / "run", images=False)
    assert director.main([str(bag), "--tau-min", "4", "--tau-max", "8", "--no-video"]) == 0
    out = capsys.readouterr().out
    assert "shots" in out and str(tmp_path / "run_director" / "schedule.csv") in out
    assert (tmp_path / "run_director" / "schedule.csv").is_file()


@pytest.mark.parametrize(
    ("make", "args", "match"),
    [
        ("missing", [], "no such file or directory"),
        ("no_detections", [], "no /fc<i>/detection messages"),
        ("ok", ["--tau-min", "0"], "tau_min must be >= 1"),
        ("ok", ["--png", "999"], r"--png steps \[999\] are not steps of the run"),
    ],
)
def test_cli_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make: str, args: list[str], match: str
) -> None:
    bag = tmp_path / "run"
    if make == "no_detections":
        with open_run_writer(bag, scenario_yaml="", version="test") as writer:
            write_ground_truth(writer, ring_run()[0])
    elif make == "ok":
        write_ring_bag(bag, images=False)
    assert director.main([str(bag), "--out", str(tmp_path / "d"), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flycam-director: error: ") and err.count("\n") == 1
    assert re.search(match, err), err


def test_video_is_h264_that_browsers_play_with_one_frame_per_step(tmp_path: Path) -> None:
    """H.264 (not mp4v), yuv420p, the index (moov) before the frames, and one frame per step, read back
    with the library that wrote it."""
    from flycam_tools.video import read_frames, video_info

    bag, _gt, _det = write_ring_bag(tmp_path / "run", images=True)
    result = director.run(bag, tmp_path / "d", tau_min=5, tau_max=9)
    info = video_info(result.video_path)  # type: ignore[arg-type]
    layout = frame_layout(N, W, W)
    assert (info.codec, info.pixel_format, info.frames) == ("h264", "yuv420p", K)
    assert (info.width, info.height) == (layout.width, layout.height) and info.width % 2 == 0 == info.height % 2
    assert info.fps == pytest.approx(director.VIDEO_FPS)
    data = (tmp_path / "d" / "best_view.mp4").read_bytes()
    assert data[4:8] == b"ftyp" and 0 < data.find(b"moov") < data.find(b"mdat")  # faststart
    assert b"avc1" in data[: data.find(b"mdat")]
    assert len(list(read_frames(result.video_path))) == K  # type: ignore[arg-type]


def test_odd_frame_sizes_are_padded_to_even(tmp_path: Path) -> None:
    from flycam_tools.video import H264Writer, read_frames, video_info

    path = tmp_path / "odd.mp4"
    frame = np.full((45, 61, 3), 200, dtype=np.uint8)
    with H264Writer(path, 61, 45, 25.0) as video:
        for _ in range(3):
            video.write(frame)
    info = video_info(path)
    assert (info.width, info.height, info.frames) == (62, 46, 3)
    decoded = next(iter(read_frames(path))).astype(int)
    assert np.abs(decoded[:44, :60] - 200).max() <= 6  # yuv420p: limited range, chroma of 2 x 2 pixels
    assert decoded[45:, :].max() <= 16  # the padding row is black
    with pytest.raises(ValueError, match=r"frame must be \(45, 61, 3\) uint8"), H264Writer(path, 61, 45, 25.0) as v:
        v.write(np.zeros((10, 10, 3), dtype=np.uint8))


def test_non_empty_output_is_refused_unless_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, _, _ = write_ring_bag(tmp_path / "run", images=False)
    out = tmp_path / "d"
    out.mkdir()
    (out / "frame_3.png").write_bytes(b"an old frame")
    assert director.main([str(bag), "--out", str(out), "--no-video"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty" in err and "--overwrite" in err
    assert [p.name for p in out.iterdir()] == ["frame_3.png"]
    assert director.main([str(bag), "--out", str(out), "--no-video", "--overwrite"]) == 0
    assert [p.name for p in out.iterdir()] == ["schedule.csv"]  # the old frame of an earlier run is gone
