"""The live judge's core: per-step ratios equal the offline judge's, in any arrival order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_tools.bag import flycam_typestore, world_state_message
from flycam_tools.live_metrics import LiveJudge, ground_truth_row
from flycam_tools.metrics import (
    DETECTED,
    DROPPED,
    MISSING,
    NOT_VISIBLE,
    DetectionSeries,
    GroundTruthSeries,
    detection_ratio,
    view_ratio,
)

FOCAL, IMAGE, ALT = 100.0, 100, 2.0
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # optical axis down, image x east
UP = np.eye(3)
# east offset of each camera from the target [m] and its rotation; a DOWN camera 2 m up sees the target at
# u = -50 * offset px: offset -1 is exactly on the border (inside), -1.01 outside; UP has it behind
LAYOUT = (
    ((0.0, DOWN), (-1.0, DOWN), (0.5, DOWN), (-0.5, DOWN)),
    ((0.0, DOWN), (-1.0, DOWN), (0.5, UP), (-1.01, DOWN)),
    ((0.0, DOWN), (-1.01, DOWN), (0.5, UP), (1.01, DOWN)),
)
VIEW = (1.0, 0.5, 0.25)
STATUS = (
    (DETECTED, DETECTED, DETECTED, DETECTED),
    (DETECTED, NOT_VISIBLE, DROPPED, MISSING),
    (NOT_VISIBLE, NOT_VISIBLE, NOT_VISIBLE, NOT_VISIBLE),
)
DETECTION = (1.0, 0.25, 0.0)


def series() -> GroundTruthSeries:
    k, n = len(LAYOUT), len(LAYOUT[0])
    position = np.array([[(east, 0.0, ALT) for east, _ in row] for row in LAYOUT])
    rotation = np.array([[rot for _, rot in row] for row in LAYOUT])
    return GroundTruthSeries(
        steps=np.arange(k) + 10, time=(np.arange(k) + 10) * 0.04, target_position=np.zeros((k, 3)),
        target_velocity=np.zeros((k, 3)), agent_ids=np.arange(n) + 1, drone_position=position,
        drone_velocity=np.zeros((k, n, 3)), camera_rotation=rotation, focal_px=FOCAL, width=IMAGE, height=IMAGE,
    )


def row_of(gt: GroundTruthSeries, row: int) -> GroundTruthSeries:
    """Row ``row`` as it arrives live: through a WorldState message and back."""
    msg = world_state_message(flycam_typestore(), gt, row)
    return ground_truth_row(msg)


def feed(judge: LiveJudge, gt: GroundTruthSeries, row: int, agents: list[int]) -> list:  # type: ignore[type-arg]
    out = []
    for agent in agents:
        status = STATUS[row][agent - 1]
        if status != MISSING:
            out += judge.add_detection(int(gt.steps[row]), agent, status, 1.0, -2.0)
    return out


def test_ground_truth_row_round_trip() -> None:
    gt = series()
    one = row_of(gt, 1)
    assert one.steps.tolist() == [11] and one.time[0] == pytest.approx(0.44)
    assert np.allclose(one.camera_rotation[0], gt.camera_rotation[1], atol=1e-12)
    assert np.array_equal(one.drone_position[0], gt.drone_position[1])
    assert one.focal_px == FOCAL and (one.width, one.height) == (IMAGE, IMAGE)


def test_ratios_are_the_offline_judges() -> None:
    gt = series()
    judge = LiveJudge()
    done = []
    for row in range(gt.n_steps):
        done += judge.add_ground_truth(row_of(gt, row))
        done += feed(judge, gt, row, [1, 2, 3, 4])
    done += judge.flush()
    assert [r.step for r in done] == [10, 11, 12]
    assert [r.view_ratio for r in done] == list(VIEW) == view_ratio(gt).tolist()
    det = DetectionSeries(steps=gt.steps, agent_ids=gt.agent_ids, status=np.array(STATUS),
                          uv=np.full((3, 4, 2), 1.0))
    assert [r.detection_ratio for r in done] == list(DETECTION) == detection_ratio(det).tolist()
    assert [r.complete for r in done] == [True, False, True]  # camera 4 sent nothing at step 11
    summary = judge.summary()
    assert summary.steps == 3 and summary.view_ratio_mean == pytest.approx(1.75 / 3) and summary.view_ratio_min == 0.25
    assert summary.detection_ratio_mean == pytest.approx(1.25 / 3) and summary.detection_ratio_min == 0.0
    assert summary.incomplete_steps == 1
    assert "3 steps: view ratio mean 0.5833 min 0.2500" in summary.line()


def test_detections_before_ground_truth_and_late_completion() -> None:
    gt = series()
    judge = LiveJudge(lag_steps=2)
    assert feed(judge, gt, 0, [4, 3, 2, 1]) == []  # nothing before the ground truth
    first = judge.add_ground_truth(row_of(gt, 0))
    assert [r.step for r in first] == [10] and first[0].complete
    # step 11 lacks camera 4: completed only when the ground truth of step 13 (= 11 + lag) arrives
    assert judge.add_ground_truth(row_of(gt, 1)) == [] and feed(judge, gt, 1, [1, 2, 3, 4]) == []
    assert judge.add_ground_truth(row_of(gt, 2)) == []
    later = GroundTruthSeries(
        steps=np.array([13]), time=np.array([0.52]), target_position=np.zeros((1, 3)),
        target_velocity=np.zeros((1, 3)), agent_ids=gt.agent_ids, drone_position=gt.drone_position[:1],
        drone_velocity=gt.drone_velocity[:1], camera_rotation=gt.camera_rotation[:1], focal_px=FOCAL,
        width=IMAGE, height=IMAGE,
    )
    out = judge.add_ground_truth(later)
    assert [r.step for r in out] == [11]
    assert out[0].detections == 3 and out[0].detection_ratio == 0.25
    # step 12's detections then complete it; step 13 waits for its own
    assert [r.step for r in feed(judge, gt, 2, [1, 2, 3, 4])] == [12]
    assert [r.step for r in judge.flush()] == [13]
    assert judge.results[-1].detection_ratio == 0.0 and judge.results[-1].view_ratio == 1.0


def test_repeats_late_and_foreign_messages_are_ignored() -> None:
    gt = series()
    judge = LiveJudge()
    judge.add_ground_truth(row_of(gt, 0))
    assert judge.add_ground_truth(row_of(gt, 0)) == []  # the same step twice
    judge.add_detection(10, 1, DETECTED, 0.0, 0.0)
    assert judge.add_detection(10, 1, NOT_VISIBLE, math.nan, math.nan) == []  # a second detection of camera 1
    assert judge.add_detection(10, 9, DETECTED, 0.0, 0.0) == []  # no camera 9 in this run
    assert judge.add_detection(10, 2, 7, 0.0, 0.0) == []  # not a status
    done = feed(judge, gt, 0, [2, 3, 4])
    assert [r.step for r in done] == [10] and done[0].detection_ratio == 1.0
    assert judge.add_detection(10, 3, DETECTED, 0.0, 0.0) == []  # after completion
    assert judge.ignored == 5


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="lag_steps must be >= 0"):
        LiveJudge(lag_steps=-1)
    with pytest.raises(ValueError, match="one step at a time, got 3 rows"):
        LiveJudge().add_ground_truth(series())
    msg = world_state_message(flycam_typestore(), series(), 0)
    msg.drone_velocities = msg.drone_velocities[:2]
    with pytest.raises(ValueError, match=r"4 agent ids but arrays of lengths \[2, 4\]"):
        ground_truth_row(msg)


def test_detections_without_ground_truth_are_dropped_after_the_lag() -> None:
    gt = series()
    judge = LiveJudge(lag_steps=2)
    judge.add_detection(3, 1, DETECTED, 0.0, 0.0)  # a step from before the judge saw any ground truth
    judge.add_detection(3, 2, DETECTED, 0.0, 0.0)
    judge.add_ground_truth(row_of(gt, 0))  # step 10
    assert judge.ignored == 2
    assert judge.add_detection(3, 3, DETECTED, 0.0, 0.0) == [] and judge.ignored == 3
    assert [r.step for r in judge.flush()] == [10]


def test_detection_ratio_is_unknown_until_every_camera_was_heard() -> None:
    """A camera not heard from yet (late subscription) makes the detection ratio NaN, not 'not detecting'."""
    gt = series()
    judge = LiveJudge(lag_steps=2)
    done = judge.add_ground_truth(row_of(gt, 0))
    for agent in (1, 3, 4):  # camera 2 silent at step 10
        done += judge.add_detection(10, agent, DETECTED, 0.0, 0.0)
    done += judge.add_ground_truth(row_of(gt, 1))
    for agent in (1, 2, 3):  # camera 2 heard at step 11 (before step 10 is completed); camera 4 silent
        done += judge.add_detection(11, agent, DETECTED, 0.0, 0.0)
    done += judge.flush()
    assert [r.step for r in done] == [10, 11]
    assert math.isnan(done[0].detection_ratio) and done[0].view_ratio == 1.0
    assert done[1].detection_ratio == 0.75
    summary = judge.summary()
    assert summary.detection_steps == 1 and summary.detection_ratio_mean == 0.75
    assert "over 1 steps" in summary.line()
