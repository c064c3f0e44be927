"""Free-running mode (lockstep: false): the world steps at 25 Hz of wall time and never waits; the run
completes, the bag holds every world step, agents keep up with nearly every step, and the world's
closing line on late goals adds up."""

from __future__ import annotations

import collections
import pathlib
import re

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
    late = re.search(r"free-running: late goals at (\d+) of (\d+) steps, (\d+) of (\d+) drone-steps "
                     r"\((\d+) arrived after their step\); per drone (.*); steps (.*)$", world_log, re.M)
    assert late, "the world log has no line on late goals"
    steps_late, flown, drone_steps, all_drone_steps = (int(late.group(g)) for g in (1, 2, 3, 4))
    assert flown == STEPS and all_drone_steps == N * STEPS
    per_drone = dict(item.split(": ") for item in late.group(6).split(", "))
    assert sorted(int(i) for i in per_drone) == list(range(1, N + 1))
    assert sum(int(c) for c in per_drone.values()) == drone_steps
    assert steps_late <= drone_steps <= N * steps_late
    # a goal the bag holds was published by its agent; a drone late at a step has its goal of that
    # step in the bag only if it came after the step was flown (counted as arrived after its step)
    assert sum(STEPS - goals[i] for i in range(1, N + 1)) <= drone_steps
