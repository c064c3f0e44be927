"""The unchanged agents on PX4 SITL (SIH): a whole run, a vehicle lost mid-run, an agent killed mid-run.

Run by ``make test-px4`` (FLYCAM_PX4_TESTS=1) where PX4 is installed (launch_scripts/px4_env.sh);
skipped otherwise, with the reason. Each run starts PX4 SITL itself through launch_scripts/run_px4.sh
(XRCE agent, N PX4 instances, bridges, scene, recorder, agents) on this test run's ROS domain, and the
script stops everything it started, by PID. The PX4 codecs are also checked against px4_msgs here.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import signal
import subprocess
import time
from collections.abc import Callable

import numpy as np
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
RUN_PX4 = REPO_ROOT / "launch_scripts" / "run_px4.sh"
RUN_TIMEOUT_S = 400.0
STOP_GRACE_S = 120.0  # the script lands the vehicles before it stops them

pytestmark = [
    pytest.mark.skipif(os.environ.get("FLYCAM_PX4_TESTS") != "1", reason="PX4 SITL tests run with make test-px4"),
    pytest.mark.skipif(os.environ.get("FLYCAM_PX4_READY") != "1",
                       reason=f"PX4 is not installed: {os.environ.get('FLYCAM_PX4_MISSING', '')} (docs/PX4.md)"),
]


def _run(out: pathlib.Path, args: list[str], env: dict[str, str],
         during: Callable[[subprocess.Popen[str]], None] | None = None) -> subprocess.CompletedProcess[str]:
    """launch_scripts/run_px4.sh --out OUT ARGS (in a session of its own, so a hung run is stopped whole)."""
    proc = subprocess.Popen(["bash", str(RUN_PX4), "--out", str(out), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        if during is not None:
            during(proc)
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # the script lands and stops what it started
        try:
            stdout, stderr = proc.communicate(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            stdout, stderr = proc.communicate()
        pytest.fail(f"run_px4.sh did not finish in {RUN_TIMEOUT_S:.0f} s: {stderr[-2000:]}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _progress_step(out: pathlib.Path) -> int:
    try:
        return int(json.loads((out / "logs" / "progress.json").read_text())["step"])
    except (OSError, ValueError, KeyError):
        return -1


def _pid(out: pathlib.Path, name: str) -> int:
    for line in (out / "logs" / "pids").read_text().splitlines():
        who, pid = line.split()
        if who == name:
            return int(pid)
    raise AssertionError(f"no {name} in {out / 'logs' / 'pids'}")


def _kill_at_step(out: pathlib.Path, name: str, step: int, killed: dict[str, float]) -> Callable[..., None]:
    """Wait until the run has stored ``step`` steps, then SIGKILL process ``name`` of the run (by its PID)."""
    def during(proc: subprocess.Popen[str]) -> None:
        deadline = time.monotonic() + RUN_TIMEOUT_S / 2
        while _progress_step(out) < step:
            assert proc.poll() is None, "the run ended before the fault"
            assert time.monotonic() < deadline, "the run never reached the step of the fault"
            time.sleep(0.05)
        os.kill(_pid(out, name), signal.SIGKILL)
        killed[name] = time.time()
    return during


def _summary(out: pathlib.Path) -> dict[str, object]:
    return json.loads((out / "summary.json").read_text())  # type: ignore[no-any-return]


def _log(out: pathlib.Path, name: str) -> str:
    return (out / "logs" / f"{name}.log").read_text()


def _log_time(line: str) -> float:
    match = re.search(r"\[(\d+\.\d+)\]", line)
    assert match, line
    return float(match.group(1))


def test_a_formation_flies_px4_sitl_takes_off_runs_and_lands(tmp_path: pathlib.Path,
                                                               ros_env: dict[str, str]) -> None:
    out = tmp_path / "lt3"
    done = _run(out, ["--trajectory", "LT", "--n", "3", "--camera", "projection"], ros_env)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = _summary(out)
    assert summary["run_status"] == "complete" and summary["steps"] == 200
    assert float(summary["view_ratio_mean"]) >= 0.95  # type: ignore[arg-type]
    for i in (1, 2, 3):
        bridge = _log(out, f"bridge{i}")
        assert "at the take-off point after" in bridge and "landed (end of the run (step 199))" in bridge
        assert f"bridge of drone {i}: landed" in bridge
    assert "all 7 processes ready" in _log(out, "scene")  # 3 agents, the recorder and 3 bridges
    assert (out / "logs" / "cpu.json").is_file()


def test_a_vehicle_lost_mid_run_ends_its_part_and_the_run_goes_on(tmp_path: pathlib.Path,
                                                                   ros_env: dict[str, str]) -> None:
    out = tmp_path / "lost"
    killed: dict[str, float] = {}
    done = _run(out, ["--trajectory", "ST", "--n", "3"], ros_env, during=_kill_at_step(out, "px4_2", 60, killed))
    assert done.returncode == 0, done.stderr[-3000:]
    summary = _summary(out)
    assert summary["run_status"] == "complete"  # the judge reports the whole run
    lost = _log(out, "bridge2")
    assert "PX4 stopped reporting" in lost and "this drone's part of the run ends" in lost
    assert "bridge of drone 2: ended" in lost
    for i in (1, 3):
        assert f"bridge of drone {i}: landed" in _log(out, f"bridge{i}")
    assert "recording without them" in _log(out, "recorder")  # drone 2's messages stopped; the bag goes on


def test_a_killed_agent_makes_its_bridge_hold_position_within_a_second(tmp_path: pathlib.Path,
                                                                      ros_env: dict[str, str]) -> None:
    out = tmp_path / "agent"
    killed: dict[str, float] = {}
    done = _run(out, ["--trajectory", "LT", "--n", "3"], ros_env, during=_kill_at_step(out, "fc2", 60, killed))
    assert done.returncode == 0, done.stderr[-3000:]
    hold = [line for line in _log(out, "bridge2").splitlines() if "position hold" in line]
    assert hold, _log(out, "bridge2")[-2000:]
    waited = _log_time(hold[0]) - killed["fc2"]
    assert 0.0 < waited <= 1.0, f"position hold {waited:.2f} s after the agent was killed"
    assert "bridge of drone 2: landed" in _log(out, "bridge2")  # still landed at the end
    assert _summary(out)["run_status"] == "complete"


def test_the_px4_codecs_agree_with_px4_msgs() -> None:
    from px4_msgs.msg import VehicleCommand, VehicleOdometry, VehicleStatus
    from rclpy.serialization import serialize_message

    from flycam_px4.core import mission
    from flycam_px4.core.px4_cdr import decode_vehicle_odometry

    assert mission.NAV_STATE_OFFBOARD == VehicleStatus.NAVIGATION_STATE_OFFBOARD
    assert mission.NAV_STATE_AUTO_LAND == VehicleStatus.NAVIGATION_STATE_AUTO_LAND
    assert mission.ARMING_STATE_ARMED == VehicleStatus.ARMING_STATE_ARMED
    assert mission.ARMING_STATE_DISARMED == VehicleStatus.ARMING_STATE_DISARMED
    assert mission.VEHICLE_CMD_DO_SET_MODE == VehicleCommand.VEHICLE_CMD_DO_SET_MODE
    assert mission.VEHICLE_CMD_COMPONENT_ARM_DISARM == VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM
    assert mission.VEHICLE_CMD_NAV_LAND == VehicleCommand.VEHICLE_CMD_NAV_LAND
    rng = np.random.default_rng(11)
    for _ in range(50):
        msg = VehicleOdometry()
        msg.timestamp = int(rng.integers(0, 2**63))
        msg.pose_frame = int(rng.integers(0, 3))
        msg.position, msg.q = rng.normal(size=3).tolist(), rng.normal(size=4).tolist()
        msg.velocity_frame = int(rng.integers(0, 4))
        msg.velocity, msg.angular_velocity = rng.normal(size=3).tolist(), rng.normal(size=3).tolist()
        msg.position[0] = math.nan if rng.random() < 0.2 else msg.position[0]
        sample = decode_vehicle_odometry(serialize_message(msg))
        assert sample.timestamp_us == msg.timestamp and sample.pose_frame == msg.pose_frame
        assert sample.velocity_frame == msg.velocity_frame
        for mine, theirs in ((sample.position_ned, msg.position), (sample.q_wxyz, msg.q),
                             (sample.velocity, msg.velocity), (sample.angular_velocity_frd, msg.angular_velocity)):
            np.testing.assert_array_equal(mine, np.asarray(theirs, dtype=np.float32).astype(float))
