"""A stall of the whole machine (every process of the run stopped at once, as when a virtual machine is paused
by its host or a machine is too busy to schedule anything) changes nothing in a lockstep run.

The run is frozen three times with SIGSTOP for longer than ``step_timeout`` (and than the agents'
``share_timeout`` and the recorder's 2 x ``share_timeout``), then continued with SIGCONT. Every timeout is
measured on a WaitClock (flycam_agent/common/wait_clock.py), which does not count a gap it did not see: no
step timeout, no neighbour or drone taken for silent, every message of every step in the bag, and the
agents' outputs equal to the reference loop bit for bit. On the plain monotonic clock the world times out
after the first freeze (found under a CPU hog: a T1 run diverged from the reference with 0 step timeouts,
an agent having taken a neighbour for silent).
"""

from __future__ import annotations

import contextlib
import json
import pathlib
import signal
import subprocess
import time

import numpy as np
import psutil
import pytest

from flycam_agent.common.scenario import load_scenario
from flycam_tools.reference import run_reference

from .load import scaled
from .runs import RUN_FORMATION, agent_outputs, stop_script

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N = 6
STEPS = 160
STEP_TIMEOUT_S = 2.0
FREEZE_S = 2.5 * STEP_TIMEOUT_S  # [s] each freeze: over step_timeout, share_timeout (1 s) and 2 x share_timeout
FREEZES = 3
POLL_S = 0.1


def _steps_written(out: pathlib.Path) -> int:
    try:
        return int(json.loads((out / "logs" / "progress.json").read_text()).get("step", 0))
    except (OSError, ValueError):
        return 0


def _wait_for_step(out: pathlib.Path, step: int, script: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while _steps_written(out) < step:
        if script.poll() is not None:
            raise AssertionError(f"the launch script exited ({script.returncode}) before step {step}")
        if time.monotonic() > deadline:
            raise AssertionError(f"step {step} not reached in {timeout_s:.0f} s (at {_steps_written(out)})")
        time.sleep(POLL_S)


def _freeze(script: subprocess.Popen[str], seconds: float) -> int:
    """SIGSTOP every process the launch script started (by PID), wait ``seconds``, SIGCONT them; how many."""
    children = psutil.Process(script.pid).children(recursive=True)
    try:
        for child in children:
            child.send_signal(signal.SIGSTOP)
        time.sleep(seconds)  # the fault itself: nothing of the run is running now
    finally:
        for child in children:
            with contextlib.suppress(psutil.NoSuchProcess):
                child.send_signal(signal.SIGCONT)
    return len(children)


def test_a_stall_of_every_process_changes_nothing_in_a_lockstep_run(tmp_path: pathlib.Path,
                                                                   fresh_ros_env: dict[str, str],
                                                                   machine: float) -> None:
    out = tmp_path / "run"
    script = subprocess.Popen(
        ["bash", str(RUN_FORMATION), "--out", str(out), "--world", "kinematic", "--scenario", "t1", "--n", str(N),
         "--camera", "projection", "--heading", "goal", "--seed", "3", "--set", f"steps={STEPS}",
         "--set", f"step_timeout={STEP_TIMEOUT_S}"],
        env=fresh_ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        for index in range(FREEZES):
            _wait_for_step(out, 20 + 40 * index, script, scaled(120, machine))
            assert _freeze(script, FREEZE_S) >= N + 2  # agents, world, recorder (and their wrappers)
        stdout, stderr = script.communicate(timeout=scaled(240, machine))
    finally:
        stop_script(script)
    assert script.returncode == 0, stdout + stderr
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    assert f"run complete: {STEPS} steps" in logs["world"] and "0 step timeouts" in logs["world"], logs["world"]
    for name, text in logs.items():
        assert "going on without them" not in text and "recording without them" not in text, (name, text[-2000:])
    # the freezes were seen (as stalls, not counted against the timeouts)
    assert sum("no time passed here for" in text for text in logs.values()) >= 1

    bag = agent_outputs(out / "bag", N)  # one of each agent output per drone and step
    expected = run_reference(load_scenario(out / "scenario.yaml"), backend="kinematic")
    for name, values in bag.items():
        np.testing.assert_array_equal(values, getattr(expected, name), err_msg=name)
