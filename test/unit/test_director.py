"""Best-view schedule (SPEC 8) and frame composition, on synthetic arrays (no bag)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flycam_agent.common.geometry import look_at_optical, project_points
from flycam_tools.director import (
    RELAX_ADJACENT,
    RELAX_ANGLE,
    RELAX_DETECTION,
    RELAX_LEVELS,
    RELAX_NONE,
    RELAX_SAME,
    Shot,
    best_view_schedule,
    read_schedule_csv,
    shot_of_rows,
    write_schedule_csv,
)
from flycam_tools.frames import (
    CROSS_BGR,
    FRAME_ALIGN_PX,
    GROUND_DARK_RGB,
    GROUND_LIGHT_RGB,
    SKY_RGB,
    STRIP_COLUMNS_MAX,
    TARGET_RGB,
    TileInfo,
    compose_frame,
    frame_layout,
    synthetic_view,
)
from flycam_tools.metrics import DETECTED, NOT_VISIBLE, DetectionSeries

MAX_ANGLE = 135.0


def ring_directions(n: int, k: int, *, tilt: float = 0.3) -> np.ndarray:
    """Cameras on a ring looking at its centre and down: camera i at azimuth 2 pi i / n, shape (k, n, 3)."""
    az = 2 * math.pi * np.arange(n) / n
    d = np.stack([-np.cos(az), -np.sin(az), -tilt * np.ones(n)], axis=1)
    return np.tile(d, (k, 1, 1))


def detections(status: np.ndarray, uv: np.ndarray, *, first_step: int = 0) -> DetectionSeries:
    k, n = status.shape
    return DetectionSeries(steps=np.arange(k) + first_step, agent_ids=np.arange(n) + 1, status=status,
                           uv=np.where((status == DETECTED)[..., None], uv, np.nan))


def random_case(seed: int, *, k: int = 600, n: int = 6, p_detect: float = 0.7) -> tuple[DetectionSeries, np.ndarray]:
    rng = np.random.default_rng(seed)
    status = np.where(rng.random((k, n)) < p_detect, DETECTED, NOT_VISIBLE)
    uv = rng.uniform(-50, 50, size=(k, n, 2))
    dirs = ring_directions(n, k) + rng.normal(scale=0.5, size=(k, n, 3))  # wobbly, so the angle rule bites
    return detections(status, uv), dirs


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _allowed(level: str, n: int, prev: int, dirs_now: np.ndarray, dir_prev: np.ndarray) -> list[int]:
    """Second implementation of the rule levels: camera indices each level allows."""
    out = []
    for c in range(n):
        same = c == prev
        adjacent = not same and (c - prev) % n in (1, n - 1)
        within = _angle_deg(dirs_now[c], dir_prev) <= MAX_ANGLE + 1e-9
        ok = {
            RELAX_NONE: not same and not adjacent and within,
            RELAX_ANGLE: not same and not adjacent,
            RELAX_ADJACENT: not same,
            RELAX_SAME: True,
        }[level]
        if ok:
            out.append(c)
    return out


def check_schedule(shots: list[Shot], det: DetectionSeries, dirs: np.ndarray, tau_min: int, tau_max: int) -> None:
    """Coverage, lengths, and at every switch: the rules and the choice, by brute force."""
    steps = det.steps.tolist()
    assert shots[0].start_step == steps[0] and shots[-1].end_step == steps[-1]
    for a, b in itertools.pairwise(shots):
        assert steps.index(b.start_step) == steps.index(a.end_step) + 1  # no gap, no overlap
    for shot in shots[:-1]:
        assert tau_min <= shot.end_step - shot.start_step + 1 <= tau_max
    assert 1 <= shots[-1].end_step - shots[-1].start_step + 1 <= tau_max
    ids = det.agent_ids.tolist()
    levels = (RELAX_NONE, RELAX_ANGLE, RELAX_ADJACENT, RELAX_SAME)
    for index, shot in enumerate(shots):
        row = steps.index(shot.start_step)
        col = ids.index(shot.agent_id)
        detected = [c for c in range(det.n_agents) if det.status[row, c] == DETECTED]
        score = {c: math.hypot(*det.uv[row, c]) for c in detected}
        if not detected:
            assert shot.relaxed == RELAX_DETECTION
            if index > 0:
                assert shot.agent_id == shots[index - 1].agent_id
            continue
        if index == 0:
            assert shot.relaxed == RELAX_NONE
            assert score[col] == min(score.values())
            continue
        prev = ids.index(shots[index - 1].agent_id)
        # the level is the first one that leaves a detected camera, and the pick is the best it allows
        expected_level = next(
            lv for lv in levels if set(_allowed(lv, det.n_agents, prev, dirs[row], dirs[row - 1, prev])) & set(detected)
        )
        assert shot.relaxed == expected_level
        pool = set(_allowed(expected_level, det.n_agents, prev, dirs[row], dirs[row - 1, prev])) & set(detected)
        assert col in pool
        assert score[col] == min(score[c] for c in pool)
        if shot.relaxed == RELAX_NONE:  # the three rules of SPEC 8, stated directly
            assert col != prev
            assert (col - prev) % det.n_agents not in (1, det.n_agents - 1)
            assert _angle_deg(dirs[row, col], dirs[row - 1, prev]) <= MAX_ANGLE + 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("tau_min", "tau_max"), [(50, 150), (3, 9), (1, 1)])
def test_random_schedules_obey_the_rules(seed: int, tau_min: int, tau_max: int) -> None:
    det, dirs = random_case(seed)
    shots = best_view_schedule(det, dirs, tau_min=tau_min, tau_max=tau_max, seed=seed)
    check_schedule(shots, det, dirs, tau_min, tau_max)
    # every step in exactly one shot
    covered = np.concatenate([np.arange(s.start_step, s.end_step + 1) for s in shots])
    assert np.array_equal(covered, det.steps)


def test_random_schedules_exercise_every_level() -> None:
    """The random cases are not trivial: they contain plain switches and relaxed ones."""
    seen = set()
    for seed in range(6):
        det, dirs = random_case(seed, n=4, p_detect=0.4)
        seen |= {s.relaxed for s in best_view_schedule(det, dirs, tau_min=1, tau_max=3, seed=seed)}
    assert {RELAX_NONE, RELAX_ANGLE, RELAX_SAME, RELAX_DETECTION} <= seen


def test_shot_lengths_are_uniform_over_the_whole_range() -> None:
    det, dirs = random_case(3, k=4000)
    shots = best_view_schedule(det, dirs, tau_min=2, tau_max=5, seed=3)
    lengths = [s.end_step - s.start_step + 1 for s in shots[:-1]]
    counts = np.bincount(lengths, minlength=6)[2:6]
    assert set(lengths) == {2, 3, 4, 5}
    assert counts.min() > 0.6 * counts.mean()  # ~1140 shots: each length ~285 times


def test_seeded_reproducibility() -> None:
    det, dirs = random_case(7)
    a = best_view_schedule(det, dirs, tau_min=5, tau_max=40, seed=11)
    b = best_view_schedule(det, dirs, tau_min=5, tau_max=40, seed=11)
    c = best_view_schedule(det, dirs, tau_min=5, tau_max=40, seed=12)
    assert a == b
    assert [s.end_step for s in a] != [s.end_step for s in c]


def test_analytic_ring_of_six() -> None:
    """Six cameras on a ring, shots of 3 steps: the choice is known by hand.

    Ring directions (tilt 0.3): neighbours 60 deg apart in azimuth; cameras two apart ~112 deg
    apart in 3-D, opposite ones ~147 deg (beyond the 135 deg rule).
    """
    k, n = 9, 6
    status = np.full((k, n), DETECTED)
    uv = np.full((k, n, 2), 40.0)
    uv[0, 0] = (1.0, 0.0)  # step 0: camera 1 is best
    # step 3: camera 2 (adjacent) best, camera 4 (opposite, 180 deg) next, camera 5 after that
    uv[3, 1] = (0.5, 0.0)
    uv[3, 3] = (2.0, 0.0)
    uv[3, 4] = (3.0, 0.0)
    # step 6: the camera just shown is 5 (index 4); best is 5 itself, then 6 (adjacent), then 3
    uv[6, 4] = (0.0, 0.0)
    uv[6, 5] = (0.0, 1.0)
    uv[6, 2] = (0.0, 2.0)
    dirs = ring_directions(n, k)
    assert _angle_deg(dirs[0, 0], dirs[0, 3]) > MAX_ANGLE
    assert _angle_deg(dirs[0, 4], dirs[0, 2]) < MAX_ANGLE
    shots = best_view_schedule(detections(status, uv), dirs, tau_min=3, tau_max=3, seed=0)
    assert shots == [Shot(0, 2, 1), Shot(3, 5, 5), Shot(6, 8, 3)]


def test_angle_exactly_at_the_limit_is_within() -> None:
    k, n = 2, 5
    status = np.full((k, n), DETECTED)
    uv = np.full((k, n, 2), 40.0)
    uv[0, 0] = 0.0
    uv[1, 2] = 1.0  # index 2 is not adjacent to index 0 for N = 5
    uv[1, 3] = 2.0
    theta = math.radians(MAX_ANGLE)
    dirs = np.zeros((k, n, 3))
    dirs[:, :, 0] = 1.0
    dirs[1, 2] = (math.cos(theta), math.sin(theta), 0.0)  # exactly 135 deg from camera 1
    dirs[1, 3] = (math.cos(theta + 1e-3), math.sin(theta + 1e-3), 0.0)
    shots = best_view_schedule(detections(status, uv), dirs, tau_min=1, tau_max=1)
    assert shots[1] == Shot(1, 1, 3, RELAX_NONE)
    dirs[1, 2] = (math.cos(theta + 1e-3), math.sin(theta + 1e-3), 0.0)
    dirs[1, 0] = (-1.0, 0.0, 0.0)  # the rest fails the angle rule: relaxed, best by |x~| among the rest
    dirs[1, 1] = dirs[1, 4] = (-1.0, 0.0, 0.0)
    shots = best_view_schedule(detections(status, uv), dirs, tau_min=1, tau_max=1)
    assert shots[1] == Shot(1, 1, 3, RELAX_ANGLE)


def test_three_cameras_always_relax_adjacency() -> None:
    det, dirs = random_case(4, k=200, n=3, p_detect=1.0)
    shots = best_view_schedule(det, dirs, tau_min=4, tau_max=8)
    assert all(s.relaxed == RELAX_ADJACENT for s in shots[1:])
    assert all(a.agent_id != b.agent_id for a, b in itertools.pairwise(shots))


def test_single_camera_relaxes_to_same() -> None:
    det, dirs = random_case(5, k=50, n=1, p_detect=1.0)
    shots = best_view_schedule(det, dirs, tau_min=10, tau_max=10)
    assert [s.relaxed for s in shots] == [RELAX_NONE] + [RELAX_SAME] * 4
    assert {s.agent_id for s in shots} == {1}


def test_only_the_camera_just_shown_detects() -> None:
    k, n = 4, 6
    status = np.full((k, n), NOT_VISIBLE)
    status[:, 2] = DETECTED
    shots = best_view_schedule(detections(status, np.zeros((k, n, 2))), ring_directions(n, k), tau_min=2, tau_max=2)
    assert shots == [Shot(0, 1, 3), Shot(2, 3, 3, RELAX_SAME)]


def test_nothing_detected_keeps_the_camera() -> None:
    k, n = 6, 6
    status = np.full((k, n), NOT_VISIBLE)
    status[0, 4] = DETECTED
    shots = best_view_schedule(detections(status, np.zeros((k, n, 2))), ring_directions(n, k), tau_min=2, tau_max=2)
    assert shots == [Shot(0, 1, 5), Shot(2, 3, 5, RELAX_DETECTION), Shot(4, 5, 5, RELAX_DETECTION)]
    status[0, 4] = NOT_VISIBLE  # nothing at all: the first camera, flagged
    shots = best_view_schedule(detections(status, np.zeros((k, n, 2))), ring_directions(n, k), tau_min=6, tau_max=6)
    assert shots == [Shot(0, 5, 1, RELAX_DETECTION)]


def test_ties_go_to_the_first_camera() -> None:
    k, n = 1, 6
    status = np.full((k, n), DETECTED)
    uv = np.full((k, n, 2), 3.0)
    shots = best_view_schedule(detections(status, uv), ring_directions(n, k), tau_min=1, tau_max=1)
    assert shots == [Shot(0, 0, 1)]


def test_step_numbers_need_not_start_at_zero() -> None:
    det, dirs = random_case(8, k=30)
    shifted = DetectionSeries(steps=det.steps + 100, agent_ids=det.agent_ids + 10, status=det.status, uv=det.uv)
    a = best_view_schedule(det, dirs, tau_min=4, tau_max=9, seed=1)
    b = best_view_schedule(shifted, dirs, tau_min=4, tau_max=9, seed=1)
    assert [(s.start_step + 100, s.end_step + 100, s.agent_id + 10, s.relaxed) for s in a] == [
        (s.start_step, s.end_step, s.agent_id, s.relaxed) for s in b
    ]
    assert shot_of_rows(b, shifted.steps).tolist() == shot_of_rows(a, det.steps).tolist()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tau_min": 0}, "tau_min must be >= 1"),
        ({"tau_min": 10, "tau_max": 9}, r"tau_max must be >= tau_min \(10\), got 9"),
        ({"tau_min": 2.5}, "tau_min must be a whole number"),
        ({"max_angle_deg": 200.0}, r"max_angle_deg must be in \[0, 180\]"),
        ({"max_angle_deg": math.nan}, "max_angle_deg"),
    ],
)
def test_bad_options(kwargs: dict[str, float], match: str) -> None:
    det, dirs = random_case(0, k=5)
    with pytest.raises(ValueError, match=match):
        best_view_schedule(det, dirs, **kwargs)  # type: ignore[arg-type]


def test_bad_directions() -> None:
    det, dirs = random_case(0, k=5)
    with pytest.raises(ValueError, match=r"shape \(5, 6, 3\)"):
        best_view_schedule(det, dirs[:, :3])
    dirs[2, 4] = 0.0
    with pytest.raises(ValueError, match="camera 5 at step 2 is"):
        best_view_schedule(det, dirs)


def test_shot_validation_and_csv_round_trip(tmp_path: object) -> None:
    with pytest.raises(ValueError, match="before its start step"):
        Shot(5, 4, 1)
    with pytest.raises(ValueError, match="relaxed must be one of"):
        Shot(0, 4, 1, "sometimes")
    det, dirs = random_case(9, n=4, p_detect=0.4)
    shots = best_view_schedule(det, dirs, tau_min=1, tau_max=4, seed=9)
    path = write_schedule_csv(tmp_path / "schedule.csv", shots)  # type: ignore[operator]
    assert path.read_text().splitlines()[0] == "start_step,end_step,agent_id,relaxed"
    assert read_schedule_csv(path) == shots
    assert {s.relaxed for s in shots} <= set(RELAX_LEVELS)
    with pytest.raises(ValueError, match=r"steps \[[0-9, ]+\] are in no shot"):
        shot_of_rows(shots[1:], det.steps)


# --------------------------------------------------------------------------- frames


def test_compose_frame_shows_the_chosen_image_enlarged() -> None:
    rng = np.random.default_rng(0)
    w, h, n, scale = 10, 8, 4, 4
    images = [rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8) for _ in range(n)]
    tiles = [TileInfo(str(i + 1), images[i], None) for i in range(n)]
    tiles[2] = TileInfo("3", images[2], (0.0, 0.0))  # detected at the image centre
    layout = frame_layout(n, w, h, scale=scale)
    frame = compose_frame(tiles, 2, "step 7  camera 3", layout=layout)
    assert frame.shape == (layout.height, layout.width, 3)
    assert layout.width % FRAME_ALIGN_PX == 0 and layout.height % FRAME_ALIGN_PX == 0
    x0, y0 = layout.big_origin
    big = frame[y0:y0 + h * scale, x0:x0 + w * scale]
    expected = np.repeat(np.repeat(images[2][..., ::-1], scale, axis=0), scale, axis=1)
    # pixel blocks away from the cross at the centre are the enlarged image, exactly (BGR)
    assert np.array_equal(big[:scale * 2, :scale * 2], expected[:scale * 2, :scale * 2])
    assert np.array_equal(big[-scale:, -scale:], expected[-scale:, -scale:])
    # the cross is drawn on the detection: the centre (u, v) = (0, 0) is frame pixel (w/2, h/2) * scale
    assert tuple(big[h * scale // 2, w * scale // 2]) == CROSS_BGR
    # the strip: tiles without a detection are the images themselves, at native size
    for index in (0, 1, 3):
        tx, ty = layout.tile_origins[index]
        assert np.array_equal(frame[ty:ty + h, tx:tx + w], images[index][..., ::-1])


def test_frame_layout_wraps_the_strip() -> None:
    six = frame_layout(6, 100, 100)
    twelve = frame_layout(12, 100, 100)
    assert len({y for _, y in six.tile_origins}) == 1
    assert len({y for _, y in twelve.tile_origins}) == 12 // STRIP_COLUMNS_MAX
    assert twelve.width == six.width and twelve.height > six.height
    # tiles never overlap the enlarged view or each other
    big_bottom = six.big_origin[1] + 100 * six.scale
    assert min(y for _, y in six.tile_origins) > big_bottom
    xs = sorted(x for x, _ in six.tile_origins)
    assert all(b - a >= 100 for a, b in itertools.pairwise(xs))


def test_compose_frame_bad_input() -> None:
    img = np.zeros((8, 10, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="out of range"):
        compose_frame([TileInfo("1", img, None)], 1, "x")
    with pytest.raises(ValueError, match="must be 10x8 px"):
        compose_frame([TileInfo("1", img, None), TileInfo("2", np.zeros((9, 10, 3), np.uint8), None)], 0, "x")
    with pytest.raises(ValueError, match="RGB uint8"):
        compose_frame([TileInfo("1", img.astype(float), None)], 0, "x")  # type: ignore[arg-type]


def test_synthetic_view_looking_down_at_the_target() -> None:
    focal, size = 100.0, 100
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # image x east, image y south
    image = synthetic_view(np.array([0.0, 0.0, 10.0]), down, np.array([0.0, 0.0, 0.5]),
                           focal_px=focal, width=size, height=size, target_size=1.0)
    red = np.all(image == TARGET_RGB, axis=2)
    # the cube's top face (z = 1 m) is at 9 m depth: 100 px * 1 m / 9 m = 11.1 px wide, centred, so the
    # pixel centres at |u|, |v| <= 5.5 px are inside it: exactly 12 x 12 red pixels
    assert red.sum() == 144
    rows, cols = np.nonzero(red)
    assert abs(cols.mean() + 0.5 - size / 2) < 0.5 and abs(rows.mean() + 0.5 - size / 2) < 0.5
    # ground elsewhere, checkered: corner pixel (0, 0) looks at ground (-4.95, +4.95) m -> squares (-3, 2), odd
    assert tuple(image[0, 0]) == GROUND_DARK_RGB
    # pixel (col 60, row 40) looks at (+1.05, +0.95) m -> square (0, 0): even
    assert tuple(image[40, 60]) == GROUND_LIGHT_RGB


def test_synthetic_view_agrees_with_the_projection() -> None:
    eye = np.array([15.0, 4.0, 10.0])
    target = np.array([2.0, -1.0, 0.5])
    rotation = look_at_optical(eye, np.array([1.0, 0.5, 0.0]))
    focal = 153.884
    image = synthetic_view(eye, rotation, target, focal_px=focal, width=100, height=100, target_size=1.0)
    rows, cols = np.nonzero(np.all(image == TARGET_RGB, axis=2))
    uv, _ = project_points(target, eye, rotation, focal)
    assert rows.size > 20
    assert abs(cols.mean() + 0.5 - 50 - uv[0, 0]) < 1.0 and abs(rows.mean() + 0.5 - 50 - uv[0, 1]) < 1.0


def test_synthetic_view_sky_and_behind() -> None:
    up = np.eye(3)  # optical axis straight up: sky only, the target below is behind the camera
    image = synthetic_view(np.array([0.0, 0.0, 10.0]), up, np.zeros(3), focal_px=100.0, width=20, height=20)
    assert np.all(image == SKY_RGB)
    with pytest.raises(ValueError, match="focal_px"):
        synthetic_view(np.zeros(3), up, np.zeros(3), focal_px=0.0, width=20, height=20)
    with pytest.raises(ValueError, match="image size"):
        synthetic_view(np.zeros(3), up, np.zeros(3), focal_px=10.0, width=0, height=20)
