"""Free-running mode (lockstep: false): the world steps at 25 Hz of wall time and never waits; the run
completes, the bag holds every world step, and agents keep up with nearly every step."""

from __future__ import annotations

import collections
import pathlib

import pytest

from flycam_tools.bag import iter_messages, read_run

from .runs import run_formation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N = 6
STEPS = 100


def test_free_running_run_completes(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / "run"
    run_formation(out, ["--free-running", "--camera", "projection", "--heading", "hold", "--set", f"steps={STEPS}"],
                  env=ros_env)
    world_log = (out / "logs" / "world.log").read_text()
    assert "free-running" in world_log and "run complete" in world_log
    record = read_run(out / "bag")
    assert record.ground_truth is not None
    assert list(record.ground_truth.steps) == list(range(STEPS))
    goals: collections.Counter[int] = collections.Counter()
    for topic, _type, _stamp, msg in iter_messages(out / "bag", topics=[f"/fc{i}/goal" for i in range(1, N + 1)]):
        goals[int(topic.split("/")[1][2:])] += 1
        assert 0 <= msg.step < STEPS
    # at 25 Hz the agents (about 4 ms of CPU per step each) answer nearly every step
    assert all(goals[i] >= 0.8 * STEPS for i in range(1, N + 1)), goals
