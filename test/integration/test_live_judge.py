"""flycam-live-judge during a (replayed) run: its per-step ratios are the offline judge's, exactly.

A bag with known ground truth and detections is played by flycam-replay at max speed into a
live-judge process; the test listens to /flycam/view_ratio, then stops the judge by its PID
(SIGINT) and reads its summary line and CSV. Every child is stopped by PID at the end.
"""

from __future__ import annotations

import csv
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from flycam_agent.common.scenario import Scenario, scenario_to_yaml  # noqa: E402
from flycam_tools.bag import open_run_writer, write_detections, write_ground_truth  # noqa: E402
from flycam_tools.metrics import (  # noqa: E402
    DETECTED,
    DROPPED,
    MISSING,
    NOT_VISIBLE,
    DetectionSeries,
    GroundTruthSeries,
    detection_ratio,
    view_ratio,
)

K, N = 40, 4
TIMEOUT_S = 40.0
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
KEEP_ALL = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def run_series(seed: int) -> tuple[GroundTruthSeries, DetectionSeries]:
    """Cameras 2 m above a static target, looking down, shifted east by U(-1.5, 1.5) m (in view iff |shift| <= 1)."""
    rng = np.random.default_rng(seed)
    position = np.zeros((K, N, 3))
    position[..., 0] = rng.uniform(-1.5, 1.5, size=(K, N))
    position[..., 2] = 2.0
    rotation = np.tile(DOWN, (K, N, 1, 1))
    rotation[rng.random((K, N)) < 0.1] = np.eye(3)  # some look up: the target is behind them
    steps = np.arange(K)
    gt = GroundTruthSeries(
        steps=steps, time=steps * 0.04, target_position=np.zeros((K, 3)), target_velocity=np.zeros((K, 3)),
        agent_ids=np.arange(N) + 1, drone_position=position, drone_velocity=np.zeros((K, N, 3)),
        camera_rotation=rotation, focal_px=100.0, width=100, height=100,
    )
    status = rng.choice([DETECTED, NOT_VISIBLE, DROPPED, MISSING], p=[0.6, 0.2, 0.1, 0.1], size=(K, N))
    uv = np.where((status == DETECTED)[..., None], rng.uniform(-50, 50, size=(K, N, 2)), np.nan)
    return gt, DetectionSeries(steps=steps, agent_ids=gt.agent_ids, status=status, uv=uv, time=gt.time)


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_live_ratios_equal_the_offline_judge(tmp_path: Path, ros_env: dict[str, str]) -> None:
    gt, det = run_series(5)
    expected_view, expected_det = view_ratio(gt), detection_ratio(det)
    # the live judge knows the detection ratio once it has heard from every camera (NaN before)
    heard = np.maximum.accumulate(det.status != MISSING, axis=0).all(axis=1)
    expected_det = np.where(heard, expected_det, np.nan)
    assert 0 < np.argmax(heard) < 5
    assert len(set(expected_view.tolist())) == N + 1  # every ratio 0, 1/4, ..., 1 occurs
    bag = tmp_path / "bag"
    with open_run_writer(bag, scenario_yaml=scenario_to_yaml(Scenario(n_cameras=N)), version="test") as writer:
        write_ground_truth(writer, gt)
        write_detections(writer, det)
    params = tmp_path / "scenario.yaml"
    params.write_text(scenario_to_yaml(Scenario(n_cameras=N)), encoding="utf-8")
    table = tmp_path / "live.csv"

    rclpy.init()
    node = rclpy.create_node("live_judge_listener")
    got: list[list[float]] = []
    sub = node.create_subscription(Float64MultiArray, "/flycam/view_ratio", lambda m: got.append(list(m.data)),
                                   KEEP_ALL)
    judge = subprocess.Popen(
        [sys.executable, "-m", "flycam_tools.live_judge", "--csv", str(table), "--ros-args", "--params-file",
         str(params)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    replay: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while sub.get_publisher_count() < 1 and time.monotonic() < deadline:  # the judge's publisher is matched
            rclpy.spin_once(node, timeout_sec=0.05)
        assert sub.get_publisher_count() == 1, "live judge did not come up"
        topics = ["/flycam/ground_truth", *(f"/fc{i}/detection" for i in range(1, N + 1))]
        replay = subprocess.Popen(
            [sys.executable, "-m", "flycam_tools.replay", str(bag), "--max-speed", "--wait-for", "1",
             "--wait-timeout", "30", "--topics", *topics], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # K - lag steps come out while the run goes on; the last ones only at the judge's shutdown
        while len(got) < K - 2 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        _, replay_err = replay.communicate(timeout=30)
        assert replay.returncode == 0, replay_err
        while len(got) < K and time.monotonic() < deadline:  # complete steps keep coming
            rclpy.spin_once(node, timeout_sec=0.05)
        judge.send_signal(signal.SIGINT)
        out, err = judge.communicate(timeout=30)
    finally:
        _stop(judge)
        if replay is not None:
            _stop(replay)
        node.destroy_node()
        rclpy.try_shutdown()

    assert judge.returncode == 0, err
    published = {int(step): (view, detected) for step, view, detected in got}
    assert [int(step) for step, _, _ in got] == sorted(published)  # in step order, each once
    assert len(published) >= K - 2
    for step, (view, detected) in published.items():
        assert view == expected_view[step], step
        assert detected == expected_det[step] or (np.isnan(detected) and np.isnan(expected_det[step])), step
    # every step, published or completed at shutdown, is in the CSV
    with table.open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert [int(r["step"]) for r in rows] == list(range(K))
    assert [float(r["view_ratio"]) for r in rows] == expected_view.tolist()
    assert np.array_equal([float(r["detection_ratio"]) for r in rows], expected_det, equal_nan=True)
    match = re.search(r"(\d+) steps: view ratio mean ([\d.]+) min ([\d.]+), detection ratio mean ([\d.]+) "
                      r"min ([\d.]+)", out)
    assert match, out + err
    assert int(match.group(1)) == K
    assert float(match.group(2)) == pytest.approx(expected_view.mean(), abs=5e-5)
    assert float(match.group(3)) == pytest.approx(expected_view.min(), abs=5e-5)
    assert float(match.group(4)) == pytest.approx(np.nanmean(expected_det), abs=5e-5)
    assert float(match.group(5)) == pytest.approx(np.nanmin(expected_det), abs=5e-5)
    assert f"over {int(heard.sum())} steps" in out


def test_bad_scenario_is_a_one_line_error(tmp_path: Path, ros_env: dict[str, str]) -> None:
    params = tmp_path / "bad.yaml"
    params.write_text("/**:\n  ros__parameters:\n    n_cameras: 2\n", encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "flycam_tools.live_judge", "--ros-args", "--params-file", str(params)],
        capture_output=True, text=True, timeout=30, check=False)
    assert result.returncode == 2
    assert "flycam-live-judge: error: " in result.stderr and "n_cameras=2" in result.stderr
