"""Swap the world: the unchanged agents and recorder fly in the kinematic world (no pybullet).

``run_formation.sh --world kinematic`` starts the world node with ``backend: kinematic``. The run
must complete through the same handshake, the bag must hold every agent output of every step, the
agents' outputs must equal (bit for bit) the reference loop over the same world
(``run_reference(..., backend="kinematic")``), and on LT with heading hold every camera sees the
target at every step.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from flycam_agent.common.contract import DetectionStatus
from flycam_agent.common.scenario import load_scenario
from flycam_tools.reference import run_reference

from .runs import agent_outputs, run_formation

pytestmark = [pytest.mark.ros]

STEPS = 100
FORMATION_ERROR_MAX_M = 0.1  # epsilon of Eq. 8: the circle rule keeps every pair within it here


def test_world_node_with_the_kinematic_backend_imports_no_pybullet(ros_env: dict[str, str]) -> None:
    code = ("import sys, flycam_world.ros.node, flycam_world.backends as b, flycam_world.core.world as w; "
            "b.make_world('kinematic', w.WorldConfig(camera_mode='projection')); "
            "sys.exit(1 if any(m.split('.')[0] == 'pybullet' for m in sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], env=ros_env, check=False).returncode == 0


@pytest.mark.parametrize(
    ("preset", "n", "camera", "heading", "extra"),
    [("lt", 6, "rendered", "hold", []), ("st", 8, "projection", "velocity", ["--mount", "rigid"]),
     # message loss by fault injection: the same shares and images are lost in the run and the reference
     ("t1", 6, "projection", "goal", ["--set", "share_loss=0.2", "--set", "image_loss=0.1"])],
)
def test_agents_fly_unchanged_in_the_kinematic_world(tmp_path: pathlib.Path, ros_env: dict[str, str], preset: str,
                                                     n: int, camera: str, heading: str, extra: list[str]) -> None:
    out = tmp_path / "run"
    args = ["--world", "kinematic", "--scenario", preset, "--n", str(n), "--camera", camera, "--heading", heading,
            "--seed", "5", "--set", f"steps={STEPS}", *extra]
    run_formation(out, args, env=ros_env)
    world_log = (out / "logs" / "world.log").read_text()
    assert "world (kinematic):" in world_log and f"run complete: {STEPS} steps" in world_log
    assert "0 step timeouts, 0 rejected messages" in world_log

    bag = agent_outputs(out / "bag", n)  # asserts one of each agent output per drone and step
    assert bag["goal_position"].shape == (STEPS, n, 3)
    lossy = "share_loss=0.2" in extra
    if not lossy:  # a lost image is "not detected", even at step 0
        assert np.all(bag["detection_status"][0] == DetectionStatus.DETECTED)
    for name in ("goal_position", "goal_heading", "predicted_velocity", "consensus_velocity"):
        assert np.all(np.isfinite(bag[name])), name

    # the distributed run equals the reference loop over the same world
    expected = run_reference(load_scenario(out / "scenario.yaml"), backend="kinematic")
    for name, values in bag.items():
        np.testing.assert_array_equal(values, getattr(expected, name), err_msg=name)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["n_cameras"] == n
    if not lossy:
        assert summary["formation_error_max"] < FORMATION_ERROR_MAX_M
    if preset == "lt":  # SPEC 4: heading hold keeps every camera on the target on LT
        assert summary["view_ratio_mean"] == 1.0 and summary["view_ratio_min"] == 1.0
        assert summary["detection_ratio_min"] == 1.0
        assert np.all(bag["detection_status"] == DetectionStatus.DETECTED)
    print(f"{preset} N={n} {camera} {heading}: view ratio mean {summary['view_ratio_mean']:.3f} "
          f"min {summary['view_ratio_min']:.3f}, formation error max {summary['formation_error_max']:.4f} m")
