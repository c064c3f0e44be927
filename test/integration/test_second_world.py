"""Swap the world node: the unchanged agents and recorder fly in the kinematic world (no pybullet).

``run_formation.sh --world kinematic`` starts ``flycam_world.kinematic_node`` instead of the pybullet
world. The run must complete through the same handshake, the bag must hold every agent output of
every step, the agents' outputs must equal (bit for bit) an in-process loop of the same cores over
:class:`KinematicWorld`, and on LT with heading hold every camera sees the target at every step.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from flycam_agent.core.agent import FlyingCamera
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.noise import DetectionStatus
from flycam_agent.scenario import Scenario, agent_config, load_scenario
from flycam_world.kinematic import KinematicGoal, KinematicWorld, kinematic_config

from .runs import agent_outputs, run_formation

pytestmark = [pytest.mark.ros]

STEPS = 100
FORMATION_ERROR_MAX_M = 0.1  # epsilon of Eq. 8: the circle rule keeps every pair within it here


def kinematic_loop(scenario: Scenario) -> dict[str, np.ndarray]:
    """The agent cores over the kinematic world in one process, rounds in the order of docs/INTERFACES.md.

    Returns the per-step agent outputs as (K, N, ...) arrays, keyed like ``runs.agent_outputs``.
    """
    world = KinematicWorld(kinematic_config(scenario))
    config = agent_config(scenario)
    ids = world.agent_ids
    agents = {i: FlyingCamera(config, i, world.neighbour_map[i], world.camera_mountings[i], scenario.seed)
              for i in ids}
    rows: dict[str, list[list[object]]] = {name: [] for name in (
        "goal_position", "goal_heading", "goal_branch", "predicted_velocity", "consensus_velocity",
        "detection_status", "detection_uv")}
    while not world.done:
        k = world.step
        seen = world.sense().agents
        predicted, status, uv = {}, [], []
        for i in ids:
            attitude = seen[i].odometry.orientation
            mounting = seen[i].camera_mounting
            if seen[i].image is not None:
                result = agents[i].predict(k, attitude_xyzw=attitude, image=seen[i].image, camera_mounting=mounting)
            else:
                projection = seen[i].projection
                assert projection is not None
                detection = (TargetDetection.from_projection(projection.u, projection.v,
                                                             pixel_count=projection.pixel_count,
                                                             image_size=config.image_size)
                             if projection.detected else TargetDetection.not_detected())
                result = agents[i].predict(k, attitude_xyzw=attitude, detection=detection, camera_mounting=mounting)
            predicted[i] = result.predicted_velocity
            status.append(int(result.status))
            uv.append((result.u, result.v))
        consensus = {i: agents[i].consensus(k, {j: predicted[j] for j in world.neighbour_map[i]}) for i in ids}
        goals = {}
        position, heading, branch = [], [], []
        for i in ids:
            goal = agents[i].decide(
                k, position_odom=seen[i].odometry.position,
                relative_positions={j: seen[i].neighbours[j] for j in world.neighbour_map[i]},
                consensus={j: consensus[j] for j in world.neighbour_map[i]})
            goals[i] = KinematicGoal(position=goal.position, velocity=goal.feedforward_velocity, heading=goal.heading)
            position.append(goal.position)
            heading.append(goal.heading)
            branch.append(int(goal.branch))
        for name, values in (("goal_position", position), ("goal_heading", heading), ("goal_branch", branch),
                             ("predicted_velocity", [predicted[i] for i in ids]),
                             ("consensus_velocity", [consensus[i] for i in ids]),
                             ("detection_status", status), ("detection_uv", uv)):
            rows[name].append(values)
        world.apply(goals)
    return {name: np.array(values) for name, values in rows.items()}


def test_kinematic_node_imports_no_pybullet(ros_env: dict[str, str]) -> None:
    code = ("import sys, flycam_world.kinematic_node; "
            "sys.exit(1 if any(m.split('.')[0] == 'pybullet' for m in sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], env=ros_env, check=False).returncode == 0


@pytest.mark.parametrize(
    ("preset", "n", "camera", "heading"),
    [("lt", 6, "rendered", "hold"), ("st", 8, "projection", "velocity")],
)
def test_agents_fly_unchanged_in_the_kinematic_world(tmp_path: pathlib.Path, ros_env: dict[str, str], preset: str,
                                                     n: int, camera: str, heading: str) -> None:
    out = tmp_path / "run"
    args = ["--world", "kinematic", "--scenario", preset, "--n", str(n), "--camera", camera, "--heading", heading,
            "--seed", "5", "--set", f"steps={STEPS}"]
    run_formation(out, args, env=ros_env)
    world_log = (out / "logs" / "world.log").read_text()
    assert "kinematic world:" in world_log and f"run complete: {STEPS} steps" in world_log
    assert "0 step timeouts, 0 rejected messages" in world_log

    bag = agent_outputs(out / "bag", n)  # asserts one of each agent output per drone and step
    assert bag["goal_position"].shape == (STEPS, n, 3)
    assert np.all(bag["detection_status"][0] == DetectionStatus.DETECTED)
    for name in ("goal_position", "goal_heading", "predicted_velocity", "consensus_velocity"):
        assert np.all(np.isfinite(bag[name])), name

    # the distributed run equals the cores looped in one process over the same world core
    expected = kinematic_loop(load_scenario(out / "scenario.yaml"))
    for name, values in bag.items():
        np.testing.assert_array_equal(values, expected[name], err_msg=name)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["n_cameras"] == n
    assert summary["formation_error_max"] < FORMATION_ERROR_MAX_M
    if preset == "lt":  # SPEC 4: heading hold keeps every camera on the target on LT
        assert summary["view_ratio_mean"] == 1.0 and summary["view_ratio_min"] == 1.0
        assert summary["detection_ratio_min"] == 1.0
        assert np.all(bag["detection_status"] == DetectionStatus.DETECTED)
    print(f"{preset} N={n} {camera} {heading}: view ratio mean {summary['view_ratio_mean']:.3f} "
          f"min {summary['view_ratio_min']:.3f}, formation error max {summary['formation_error_max']:.4f} m")
