"""Each agent listens only to its own sensors, its ring neighbours' velocity shares and /clock.

A run is started here process by process (N agents and the kinematic world, no recorder, the world
told not to wait for one), and a probe node in the test lists every agent node's subscriptions
(``Node.get_subscriber_names_and_types_by_node``) while the world steps, and again after the world
has finished (the agents are still alive then). Any subscription outside the allow-list fails,
and so does a missing one. In particular no agent may subscribe to /flycam/ground_truth.

``/parameter_events`` is allowed without being required: it is ROS 2's own parameter
infrastructure (rcl_interfaces/ParameterEvent, no world data). rclpy nodes only publish it, but
rclcpp nodes, or rclpy nodes with a ParameterEventHandler, subscribe to it; an agent built on
either would still respect the contract.
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node, NodeNameNonExistentError

from flycam_agent.core.formation import ring_neighbours
from flycam_agent.ros import ros_io

from .runs import Process
from .runs import start_process as _start
from .runs import stop_processes as _stop

pytestmark = [pytest.mark.ros]

STEPS = 150
DISCOVERY_TIMEOUT_S = 30.0
WORLD_TIMEOUT_S = 90.0
POLL_S = 0.05
AGENT_NODE = "agent"
PARAMETER_EVENTS = "/parameter_events"
PARAMETER_EVENTS_TYPE = "rcl_interfaces/msg/ParameterEvent"


def _wait_for_start(world: Process, log: pathlib.Path) -> None:
    """Wait until the world has had every ready handshake and published step 0 (its log says so)."""
    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
    while time.monotonic() < deadline:
        if "ready after" in log.read_text():
            return
        assert world.popen.poll() is None, f"the world exited early: {log.read_text()[-2000:]}"
        time.sleep(POLL_S)
    raise AssertionError(f"the world did not start within {DISCOVERY_TIMEOUT_S} s: {log.read_text()[-2000:]}")


def expected_subscriptions(agent_id: int, n: int, camera_mode: str) -> dict[str, str]:
    """Topic -> type of every subscription agent ``agent_id`` must have (docs/INTERFACES.md)."""
    camera = ((ros_io.IMAGE, "sensor_msgs/msg/Image") if camera_mode == "rendered"
              else (ros_io.PROJECTION, "flycam_msgs/msg/Detection"))
    own = [camera, (ros_io.CAMERA_INFO, "sensor_msgs/msg/CameraInfo"),
           (ros_io.MOUNTING, "geometry_msgs/msg/TransformStamped"), (ros_io.ODOM, "nav_msgs/msg/Odometry"),
           (ros_io.NEIGHBOURS, "flycam_msgs/msg/NeighbourReadings")]
    topics = {ros_io.drone_topic(agent_id, suffix): msgtype for suffix, msgtype in own}
    for j in ring_neighbours(n, agent_id, 2):
        for suffix in (ros_io.PREDICTED, ros_io.CONSENSUS):
            topics[ros_io.drone_topic(j, suffix)] = "flycam_msgs/msg/VelocityShare"
    topics["/clock"] = "rosgraph_msgs/msg/Clock"
    return topics


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Node]:
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("subscription_probe", context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _subscriptions(node: Node, namespace: str) -> dict[str, list[str]]:
    try:
        return dict(node.get_subscriber_names_and_types_by_node(AGENT_NODE, namespace))
    except NodeNameNonExistentError:
        return {}


def _check_agents(node: Node, n: int, camera_mode: str, when: str) -> None:
    """Wait until every agent's required subscriptions are discovered, then check there is nothing else."""
    pending = set(range(1, n + 1))
    seen: dict[int, dict[str, list[str]]] = {}
    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
    while pending and time.monotonic() < deadline:
        for i in sorted(pending):
            seen[i] = _subscriptions(node, ros_io.drone_namespace(i))
            if set(expected_subscriptions(i, n, camera_mode)) <= set(seen[i]):
                pending.discard(i)
        time.sleep(POLL_S)
    for i in range(1, n + 1):
        expected = expected_subscriptions(i, n, camera_mode)
        actual = seen.get(i, {})
        missing = sorted(set(expected) - set(actual))
        assert not missing, f"{when}: agent fc{i} lacks subscriptions {missing} (has {sorted(actual)})"
        assert ros_io.GROUND_TRUTH_TOPIC not in actual, f"{when}: agent fc{i} subscribes to the ground truth"
        allowed = {**expected, PARAMETER_EVENTS: PARAMETER_EVENTS_TYPE}
        extra = sorted(set(actual) - set(allowed))
        assert not extra, f"{when}: agent fc{i} subscribes to {extra}, outside its contract"
        for topic, types in actual.items():
            assert types == [allowed[topic]], f"{when}: agent fc{i} subscribes to {topic} as {types}"


@pytest.mark.parametrize(("n", "camera_mode"), [(6, "rendered"), (4, "projection")])
def test_agents_subscribe_only_to_their_contract(tmp_path: pathlib.Path, ros_env: dict[str, str], probe: Node,
                                                 n: int, camera_mode: str) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    params = tmp_path / "scenario.yaml"
    subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--scenario", "lt", "--n", str(n), "--camera",
                    camera_mode, "--set", f"steps={STEPS}", "--out", str(params)], env=ros_env, check=True)
    ros = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
    processes: list[Process] = []
    try:
        for i in range(1, n + 1):
            processes.append(_start(f"fc{i}", [sys.executable, "-m", "flycam_agent.ros.node", *ros,
                                               "-p", "wait_for_recorder:=false",
                                               "-r", f"__ns:={ros_io.drone_namespace(i)}"], logs, ros_env))
        world = _start("world", [sys.executable, "-m", "flycam_world.ros.node", *ros, "-p", "backend:=kinematic",
                                 "-p", "wait_for_recorder:=false"], logs, ros_env)
        processes.append(world)
        _wait_for_start(world, logs / "world.log")
        _check_agents(probe, n, camera_mode, "during the run")
        during = world.popen.poll() is None
        assert world.popen.wait(timeout=WORLD_TIMEOUT_S) == 0, (logs / "world.log").read_text()[-2000:]
        assert f"run complete: {STEPS} steps" in (logs / "world.log").read_text()
        for proc in processes[:-1]:
            assert proc.popen.poll() is None, f"{proc.name} died: {(logs / f'{proc.name}.log').read_text()[-2000:]}"
        _check_agents(probe, n, camera_mode, "after the run")
        print(f"N={n} {camera_mode}: world {'still stepping' if during else 'finished'} after the first check")
    finally:
        _stop(processes)
