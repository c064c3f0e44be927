"""``flycam-px4-scene``: cameras, target, proximity readings and ground truth around PX4 SITL vehicles.

PX4's SIH simulator flies the vehicles and renders nothing. This node is the world node
(:class:`flycam_world.ros.node.WorldNode`) hosting an :class:`~flycam_world.pybullet.external.ExternalWorld`:
the pybullet scene (ground, moving target), every drone's camera rendered from that drone's pose with
the project's own renderer (or the ideal detector in ``projection`` mode), the proximity readings
between neighbours, ``/clock`` (the mission clock, 25 Hz of wall time: a PX4 run is free-running) and
the ground truth. The drones' poses come from their vehicles' ``VehicleOdometry``
(``/px4_<i>/fmu/out/vehicle_odometry``, the latest sample at each step), placed in the world frame at
each vehicle's SIH home (:mod:`flycam_px4.core.homes`). Their odometry and camera mounting are the
bridges' (``flies_drones=False``); the start waits for every bridge's ready (vehicle at its take-off
point) besides the agents and the recorder; then step 0 comes :attr:`~flycam_px4.core.plan.RunIn.lead`
seconds later, announced on ``/flycam/start`` so that every vehicle passes its take-off point at step 0
at the start velocity (the rolling start of :class:`~flycam_px4.core.plan.RunIn`).

On a real drone the camera driver, the gimbal and the proximity sensor replace this node.

    python -m flycam_px4.ros.scene --ros-args --params-file scenario.yaml -p use_sim_time:=true \\
        [-p px4_namespace:=/px4_{i} -p start_timeout:=300.0]
"""

from __future__ import annotations

import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from flycam_agent.common.scenario import Scenario
from flycam_agent.ros import ros_io
from flycam_px4.core.frames import FrameError, state_from_px4
from flycam_px4.core.plan import DronePlan, drone_plans, run_in
from flycam_px4.core.px4_cdr import decode_vehicle_odometry
from flycam_px4.core.topics import DEFAULT_PX4_NAMESPACE, bridge_ready_name, find_topic, px4_namespace
from flycam_px4.ros import px4_io
from flycam_world.backends import make_external_world
from flycam_world.core.config import world_config
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.world import WorldModel
from flycam_world.ros.node import WorldNode, run_world_node

__all__ = ["SCENE_NODE", "Px4PoseFeed", "main"]

SCENE_NODE = "px4_scene"
DISCOVERY_POLL_S = 0.5


class Px4PoseFeed:
    """The latest ``VehicleOdometry`` of every vehicle, as world-frame states (the scene's pose source).

    Subscribes once each vehicle's odometry topic is in the graph; :meth:`poses` converts the samples that
    came since its last call (a drone without a new one keeps its last pose in the world).
    """

    def __init__(self, node: Node, plans: dict[int, DronePlan], namespace_pattern: str) -> None:
        from px4_msgs.msg import VehicleOdometry

        self._msg_type = VehicleOdometry
        self.node = node
        self.plans = plans
        self.namespaces = {i: px4_namespace(namespace_pattern, i) for i in plans}
        self.latest: dict[int, bytes] = {}
        self.subscribed: set[int] = set()
        self.samples = dict.fromkeys(plans, 0)
        self.bad = dict.fromkeys(plans, 0)
        self.timer = ros_io.wall_timer(node, DISCOVERY_POLL_S, self._discover)

    def _discover(self) -> None:
        names = [name for name, _types in self.node.get_topic_names_and_types()]
        for i, namespace in self.namespaces.items():
            if i in self.subscribed:
                continue
            topic = find_topic(names, namespace, "out/vehicle_odometry")
            if topic is not None:
                self.node.create_subscription(self._msg_type, topic, self._handler(i), px4_io.PX4_OUT_QOS, raw=True)
                self.subscribed.add(i)
        if len(self.subscribed) == len(self.namespaces):
            self.timer.cancel()

    def _handler(self, agent_id: int) -> Any:
        def handler(data: bytes) -> None:
            self.latest[agent_id] = data
            self.samples[agent_id] += 1
        return handler

    def poses(self) -> dict[int, RigidBodyState]:
        """World-frame states [m, m/s, ENU] of the vehicles that reported since the last call."""
        out: dict[int, RigidBodyState] = {}
        for i, data in self.latest.items():
            try:
                out[i] = state_from_px4(decode_vehicle_odometry(data), self.plans[i].home.world_position)
            except FrameError as err:
                self.bad[i] += 1
                if self.bad[i] in (1, 10, 100):
                    self.node.get_logger().warning(f"PX4 odometry of drone {i} not used ({self.bad[i]} so far): {err}")
        self.latest = {}
        return out


def main(args: list[str] | None = None) -> int:
    """Entry point ``flycam-px4-scene``: runs the trajectory to its end, then exits (0; 1 on a failed start)."""
    feed: list[Px4PoseFeed] = []
    started = [time.monotonic()]

    def make_world(host: Node, scenario: Scenario, render_workers: int) -> WorldModel:
        if scenario.lockstep:
            raise ValueError("PX4 SITL runs in real time: the scenario must have lockstep: false (--free-running)")
        pattern = str(host.declare_parameter(
            "px4_namespace", DEFAULT_PX4_NAMESPACE,
            ParameterDescriptor(description="PX4 namespace of drone {i} (SITL instance i)")).value)
        feed.append(Px4PoseFeed(host, drone_plans(scenario), pattern))
        return make_external_world(world_config(scenario), feed[0].poses, render_workers=render_workers)

    def make_node() -> WorldNode:
        node = WorldNode(node_name=SCENE_NODE, world_factory=make_world, flies_drones=False,
                         extra_ready=lambda scenario: [bridge_ready_name(i) for i in range(1, scenario.n_cameras + 1)],
                         start_lead=lambda scenario: run_in(scenario).lead)
        started[0] = time.monotonic()
        return node

    def report(node: WorldNode) -> None:
        wall = max(time.monotonic() - started[0], 1e-9)
        rates = ", ".join(f"{i}: {n / wall:.0f}" for i, n in feed[0].samples.items())
        node.get_logger().info(f"PX4 odometry samples received per second per drone (PX4 sends up to 100; best "
                               f"effort, only the latest counts): {rates}")

    return run_world_node(make_node, prog="flycam-px4-scene", args=args, on_finish=report)


if __name__ == "__main__":
    raise SystemExit(main())
