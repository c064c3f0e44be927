"""The distributed system and the single-process reference loop give the same numbers.

Same scenario, same seed: every agent output of every step (predicted and consensus velocity,
goal, heading, Eq. 8 branch, detection) read back from the distributed run's bag equals the
reference loop's bit for bit, and so does the judge's view-ratio series. Exact equality is
expected because both call the same cores with the same float64 inputs in the same order:
messages carry float64, the neighbour shares are averaged in neighbour order, and rendering
is deterministic.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from flycam_agent.common.scenario import load_scenario
from flycam_tools.bag import read_run
from flycam_tools.metrics import summarise
from flycam_tools.reference import run_reference

from .runs import agent_outputs, run_formation

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# every camera mount: locked (the default: per-step mount reports), follow, rigid (one latched mounting)
CASES = [
    ("lt", 6, "rendered", []),
    ("st", 8, "projection", ["--mount", "follow", "--heading", "velocity"]),
    # fault injection: the same shares and images are lost in both (the draw depends on step and ids only)
    ("t1", 6, "projection", ["--mount", "rigid", "--set", "steps=150", "--set", "share_loss=0.2",
                             "--set", "image_loss=0.1"]),
    # tracking: robust (its Eq. 5 takes the agent's own share too), with detection noise
    ("t2", 6, "projection", ["--set", "steps=100", "--set", "tracking=robust", "--set", "noise_pn=0.05"]),
]


@pytest.mark.parametrize(("preset", "n", "camera", "extra"), CASES)
def test_distributed_equals_reference(tmp_path: pathlib.Path, ros_env: dict[str, str], preset: str, n: int,
                                      camera: str, extra: list[str]) -> None:
    args = ["--scenario", preset, "--n", str(n), "--camera", camera, "--seed", "3", *extra]
    run_formation(tmp_path / "run", args, env=ros_env)
    scenario = load_scenario(tmp_path / "run" / "scenario.yaml")
    assert scenario.camera_mount == (extra[extra.index("--mount") + 1] if "--mount" in extra else "locked")
    reference = run_reference(scenario)
    distributed = agent_outputs(tmp_path / "run" / "bag", n)
    assert distributed["goal_position"].shape[0] == len(reference.steps) == (scenario.steps or 200)
    for name, values in distributed.items():
        expected = getattr(reference, name)
        np.testing.assert_array_equal(values, expected, err_msg=name)  # exact, NaN == NaN
    record = read_run(tmp_path / "run" / "bag")
    judged = summarise(record.ground_truth, record.detections)
    referenced = summarise(reference.ground_truth_series(), reference.detection_series())
    assert judged["series"]["view_ratio"] == referenced["series"]["view_ratio"]
    assert judged["view_ratio_mean"] == referenced["view_ratio_mean"]
