"""flycam_tools.metrics: the judge's measures on arrays with exactly known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bagfixtures import (
    BORDER_CASE_DETECTION_RATIOS,
    BORDER_CASE_RATIOS,
    DOWN,
    FOCAL_PX,
    IMAGE_PX,
    border_case_detections,
    border_case_ground_truth,
)

from flycam_agent.geometry import focal_length_px, look_at_optical
from flycam_tools.metrics import (
    DETECTED,
    MISSING,
    NOT_VISIBLE,
    SERIES_COLUMNS,
    SUMMARY_KEYS,
    DetectionSeries,
    GroundTruthSeries,
    centre_distance,
    detection_ratio,
    first_step_below,
    formation_error,
    formation_speed,
    ring_pairs,
    summarise,
    target_visible,
    view_ratio,
)

SPEC_L_M = 15.0
SPEC_A_M = 10.0


def make_gt(
    positions: np.ndarray,
    *,
    target: np.ndarray | None = None,
    rotations: np.ndarray | None = None,
    velocities: np.ndarray | None = None,
    target_velocity: np.ndarray | None = None,
    focal_px: float = FOCAL_PX,
    look_at: bool = False,
) -> GroundTruthSeries:
    """Ground truth from drone positions (K, N, 3); cameras look down, or at the target with ``look_at``."""
    k, n, _ = positions.shape
    tgt = np.zeros((k, 3)) if target is None else target
    if rotations is None and look_at:
        rotations = np.array([[look_at_optical(positions[r, i], tgt[r]) for i in range(n)] for r in range(k)])
    elif rotations is None:
        rotations = np.tile(DOWN, (k, n, 1, 1))
    return GroundTruthSeries(
        steps=np.arange(k),
        time=np.arange(k) * 0.04,
        target_position=tgt,
        target_velocity=np.zeros((k, 3)) if target_velocity is None else target_velocity,
        agent_ids=np.arange(1, n + 1),
        drone_position=positions,
        drone_velocity=np.zeros((k, n, 3)) if velocities is None else velocities,
        camera_rotation=rotations,
        focal_px=focal_px,
        width=IMAGE_PX,
        height=IMAGE_PX,
    )


def spec_ring(n: int) -> np.ndarray:
    """SPEC 2 start formation x_i(0) [m], shape (n, 3)."""
    angles = 2 * np.pi * np.arange(n) / n
    return np.column_stack([SPEC_L_M * np.cos(angles), SPEC_L_M * np.sin(angles), np.full(n, SPEC_A_M)])


# ----------------------------------------------------------------------------- view ratio


def test_border_case_view_ratio_is_exact() -> None:
    gt = border_case_ground_truth()
    ratio = view_ratio(gt)
    assert ratio.tolist() == list(BORDER_CASE_RATIOS)  # exact, not approx
    assert ratio[1] == 0.5


def test_border_case_each_camera_decision() -> None:
    visible = target_visible(border_case_ground_truth())
    # step 1: straight at it, exactly on the border, behind the camera, 0.5 px outside
    assert visible[1].tolist() == [True, True, False, False]
    # camera 2 is on the border at steps 0-2 and half a pixel outside at step 3
    assert visible[:, 1].tolist() == [True, True, True, False]


def test_target_behind_camera_is_not_visible_although_x_over_z_is_inside() -> None:
    gt = border_case_ground_truth()
    cam = gt.drone_position[1, 2]
    in_cam = (gt.target_position[1] - cam) @ gt.camera_rotation[1, 2]
    assert in_cam[2] < 0  # behind
    assert abs(FOCAL_PX * in_cam[0] / in_cam[2]) <= IMAGE_PX / 2  # "in the image" if depth is ignored
    assert not target_visible(gt)[1, 2]


def test_v_border_counts_as_inside_and_just_beyond_does_not() -> None:
    # DOWN camera: image y points south, so a target 1 m north of the camera is at v = -50 px
    positions = np.array([[[0.0, -1.0, 2.0], [0.0, -1.01, 2.0]]])
    gt = make_gt(positions, rotations=np.array([[DOWN, DOWN]]))
    assert target_visible(gt)[0].tolist() == [True, False]


@pytest.mark.parametrize("n", [6, 8, 10, 12])
def test_spec_start_formation_sees_the_target_with_every_camera(n: int) -> None:
    positions = spec_ring(n)[None]
    gt = make_gt(positions, focal_px=focal_length_px(IMAGE_PX, math.pi / 5), look_at=True)
    assert view_ratio(gt).tolist() == [1.0]


def test_camera_turned_away_from_target_loses_it() -> None:
    ring = spec_ring(6)
    rotations = np.array([[look_at_optical(p, np.zeros(3)) for p in ring]])
    away = look_at_optical(ring[0], 2 * ring[0] * np.array([1.0, 1.0, 0.0]))  # looks outwards
    rotations[0, 0] = away
    gt = make_gt(ring[None], rotations=rotations, focal_px=focal_length_px(IMAGE_PX, math.pi / 5))
    assert view_ratio(gt)[0] == pytest.approx(5 / 6, abs=0)


# ----------------------------------------------------------------------------- detections


def test_detection_ratio_counts_only_detected() -> None:
    det = border_case_detections()
    assert detection_ratio(det).tolist() == list(BORDER_CASE_DETECTION_RATIOS)


def test_detection_series_rejects_unknown_status() -> None:
    with pytest.raises(ValueError, match=r"status must be .*got \[7\]"):
        DetectionSeries(steps=[0], agent_ids=[1, 2], status=[[DETECTED, 7]], uv=np.zeros((1, 2, 2)))


# ----------------------------------------------------------------------------- formation


def test_formation_error_zero_for_rigid_translation_exactly() -> None:
    # dyadic coordinates and shifts: every sum and difference is exact in binary floating point
    base = np.array([[0.0, 0.0, 10.0], [8.0, 0.5, 10.0], [4.25, 6.0, 10.0], [-2.5, 3.75, 10.0]])
    shifts = np.array([[0.0, 0.0, 0.0], [0.125, -0.25, 0.0], [1.5, 2.0, 0.0], [-3.0, 0.875, 0.0]])
    positions = base[None] + shifts[:, None, :]
    gt = make_gt(positions, target=shifts.copy())
    assert formation_error(gt).tolist() == [0.0, 0.0, 0.0, 0.0]


def test_formation_error_near_zero_for_translated_spec_ring() -> None:
    rng = np.random.default_rng(7)
    shifts = np.cumsum(rng.normal(size=(50, 3)) * np.array([0.1, 0.1, 0.0]), axis=0)
    positions = spec_ring(8)[None] + shifts[:, None, :]
    gt = make_gt(positions, target=shifts.copy())
    assert np.max(formation_error(gt)) < 1e-12
    assert np.max(centre_distance(gt)) < 1e-12


def test_formation_error_one_displaced_drone_known_value() -> None:
    square = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 10.0, 10.0], [0.0, 10.0, 10.0]])
    moved = square.copy()
    moved[0, 0] += 3.0  # drone 1 moves 3 m east: d_12 10 -> 7, d_41 10 -> sqrt(109)
    gt = make_gt(np.stack([square, moved]), target=np.array([[5.0, 5.0, 0.0]] * 2))
    err = formation_error(gt)
    assert err[0] == 0.0
    assert err[1] == pytest.approx((3.0 + (math.sqrt(109.0) - 10.0)) / 4.0, rel=1e-14)


def test_formation_error_is_three_dimensional() -> None:
    square = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 10.0, 10.0], [0.0, 10.0, 10.0]])
    moved = square.copy()
    moved[0, 2] += 2.0  # drone 1 climbs 2 m: horizontally nothing changed
    gt = make_gt(np.stack([square, moved]), target=np.array([[5.0, 5.0, 0.0]] * 2))
    assert formation_error(gt)[1] == pytest.approx(2.0 * (math.sqrt(104.0) - 10.0) / 4.0, rel=1e-14)


def test_formation_error_custom_pairs_and_bad_pairs() -> None:
    square = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [10.0, 10.0, 10.0], [0.0, 10.0, 10.0]])
    moved = square.copy()
    moved[0, 0] += 3.0
    gt = make_gt(np.stack([square, moved]), target=np.zeros((2, 3)))
    assert formation_error(gt, [(1, 2), (2, 3)]).tolist() == [0.0, 0.0]
    assert formation_error(gt, [(0, 1)])[1] == pytest.approx(3.0, rel=1e-15)
    with pytest.raises(ValueError, match=r"neighbour pairs .* below N = 4"):
        formation_error(gt, [(0, 4)])
    with pytest.raises(ValueError, match="distinct"):
        formation_error(gt, [(2, 2)])


def test_ring_pairs() -> None:
    assert ring_pairs(1) == []
    assert ring_pairs(2) == [(0, 1)]
    assert ring_pairs(4) == [(0, 1), (1, 2), (2, 3), (3, 0)]
    with pytest.raises(ValueError, match="-1"):
        ring_pairs(-1)


def test_single_drone_has_no_formation_error() -> None:
    gt = make_gt(np.array([[[1.0, 0.0, 10.0]]]))
    assert np.isnan(formation_error(gt)).all()
    assert summarise(gt, None)["formation_error_mean"] is None


def test_centre_distance_is_horizontal() -> None:
    ring = spec_ring(6)
    target = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 7.0]])
    gt = make_gt(np.stack([ring, ring]), target=target)
    dist = centre_distance(gt)
    assert dist[0] == pytest.approx(0.0, abs=1e-12)
    assert dist[1] == pytest.approx(5.0, rel=1e-12)


def test_formation_speed_horizontal_means() -> None:
    velocities = np.array([[[3.0, 4.0, 12.0], [0.0, 0.0, 0.0], [6.0, 8.0, 0.0]]])  # |v_xy| = 5, 0, 10
    gt = make_gt(
        np.array([[[0.0, 0.0, 10.0], [5.0, 0.0, 10.0], [0.0, 5.0, 10.0]]]),
        velocities=velocities,
        target_velocity=np.array([[6.0, 8.0, -1.0]]),
    )
    drones, target = formation_speed(gt)
    assert drones.tolist() == [5.0]
    assert target.tolist() == [10.0]


# ----------------------------------------------------------------------------- summary


def test_summary_of_border_case_is_exact() -> None:
    summary = summarise(border_case_ground_truth(), border_case_detections())
    assert set(SUMMARY_KEYS) | {"series"} == set(summary)
    assert summary["view_ratio_mean"] == 0.625
    assert summary["view_ratio_min"] == 0.25
    assert summary["first_step_below_one"] == 1
    assert summary["detection_ratio_mean"] == 0.4375
    assert summary["detection_ratio_min"] == 0.0
    assert summary["steps"] == 4
    assert summary["n_cameras"] == 4
    assert summary["formation_speed_mean"] == 5.0
    assert summary["target_speed_mean"] == 0.0
    assert summary["centre_distance_max"] is not None
    series = summary["series"]
    assert list(series) == list(SERIES_COLUMNS)
    assert series["view_ratio"] == list(BORDER_CASE_RATIOS)
    assert series["step"] == [0, 1, 2, 3]
    json.dumps(summary, allow_nan=False)  # plain JSON: no numpy scalars, no NaN


def test_summary_without_ground_truth_has_null_view_keys() -> None:
    summary = summarise(None, border_case_detections())
    for key in ("view_ratio_mean", "view_ratio_min", "formation_error_mean", "centre_distance_max"):
        assert summary[key] is None
    assert summary["first_step_below_one"] is None
    assert summary["detection_ratio_mean"] == 0.4375
    assert summary["series"]["view_ratio"] == [None] * 4
    assert summary["series"]["time"] == pytest.approx([0.0, 0.04, 0.08, 0.12])
    json.dumps(summary, allow_nan=False)


def test_summary_full_view_has_no_first_step_below_one() -> None:
    gt = make_gt(spec_ring(6)[None].repeat(3, axis=0), focal_px=focal_length_px(IMAGE_PX, math.pi / 5), look_at=True)
    summary = summarise(gt, None)
    assert summary["view_ratio_min"] == 1.0
    assert summary["first_step_below_one"] is None
    assert summary["detection_ratio_mean"] is None


def test_summary_input_checks() -> None:
    gt = border_case_ground_truth()
    with pytest.raises(ValueError, match="got neither"):
        summarise(None, None)
    short = DetectionSeries(
        steps=[0, 1], agent_ids=[1, 2, 3, 4], status=np.full((2, 4), MISSING), uv=np.zeros((2, 4, 2))
    )
    with pytest.raises(ValueError, match="different steps"):
        summarise(gt, short)
    others = DetectionSeries(
        steps=gt.steps, agent_ids=[1, 2, 3, 9], status=np.full((4, 4), NOT_VISIBLE), uv=np.zeros((4, 4, 2))
    )
    with pytest.raises(ValueError, match=r"agents \[1, 2, 3, 4\] differ"):
        summarise(gt, others)


def test_first_step_below_uses_step_numbers() -> None:
    assert first_step_below(np.array([10, 11, 12]), np.array([1.0, 1.0, 0.5])) == 12
    assert first_step_below(np.array([10, 11]), np.array([1.0, 1.0])) is None


def test_ground_truth_series_validation() -> None:
    gt = border_case_ground_truth()
    with pytest.raises(ValueError, match=r"drone_position must have shape \(4, 4, 3\)"):
        GroundTruthSeries(**{**vars(gt), "drone_position": np.zeros((4, 3, 3))})
    with pytest.raises(ValueError, match="strictly increasing"):
        GroundTruthSeries(**{**vars(gt), "steps": np.array([0, 2, 2, 3])})
    with pytest.raises(ValueError, match=r"focal_px .* got -1"):
        GroundTruthSeries(**{**vars(gt), "focal_px": -1.0})
    with pytest.raises(ValueError, match="agent_ids must be unique"):
        GroundTruthSeries(**{**vars(gt), "agent_ids": np.array([1, 1, 2, 3])})
    with pytest.raises(ValueError, match=r"width .* got 0"):
        GroundTruthSeries(**{**vars(gt), "width": 0})


def test_turn_steps_finds_a_constant_rate_turn_and_ignores_wiggles() -> None:
    from flycam_tools.metrics import turn_steps

    dk = 0.04
    k = np.arange(1000)
    heading = np.zeros(1000)
    heading[300:500] = np.radians(10.0) * (k[300:500] - 300) * dk  # 10 deg/s for 8 s, then straight
    heading[500:] = heading[499]
    wiggle = np.radians(3.0) * np.sin(2 * np.pi * k * dk / 0.8)  # +-3 deg at 1.25 Hz: never a turn
    velocity = np.column_stack([np.cos(heading + wiggle), np.sin(heading + wiggle), np.zeros(1000)]) * 3.0
    mask = turn_steps(velocity, dk)
    assert not mask[:250].any() and not mask[560:].any()
    assert mask[320:480].all()
    still = np.zeros((50, 3))
    assert not turn_steps(still, dk).any()  # no heading without motion
    with pytest.raises(ValueError, match="target_velocity"):
        turn_steps(np.zeros(5), dk)


def test_turn_response_counts_dips_and_their_recovery() -> None:
    from flycam_tools.metrics import turn_response

    ratio = np.ones(100)
    turning = np.zeros(100, dtype=bool)
    turning[20:40] = True  # a turn with a dip that recovers 5 steps after the turn ends
    ratio[30:45] = 0.5
    turning[60:70] = True  # a turn without a dip
    out = turn_response(ratio, turning)
    assert out["turns"] == 2 and out["turns_with_dip"] == 1
    assert out["recovery_steps_max"] == 5
    assert out["ratio_in_turns"] == pytest.approx((20 + 10 - 10 * 0.5) / 30)
    assert out["ratio_outside_turns"] == pytest.approx((70 - 5 * 0.5) / 70)
    never = ratio.copy()
    never[30:] = 0.5
    assert turn_response(never, turning)["recovery_steps_max"] is None
    assert turn_response(np.ones(10), np.zeros(10, dtype=bool))["ratio_in_turns"] is None
    with pytest.raises(ValueError, match="differ in length"):
        turn_response(np.ones(3), np.zeros(4, dtype=bool))
