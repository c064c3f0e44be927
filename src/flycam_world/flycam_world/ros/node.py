"""The world node: the ROS edge of :class:`flycam_world.core.host.WorldHost` over any world implementation.

One node for every world (parameter ``backend``: ``pybullet``, the default, or ``kinematic``;
:mod:`flycam_world.backends`). It owns time (publishes /clock; every node runs with use_sim_time),
publishes each drone's camera image (or the ideal detector's result), camera info, camera
mounting (once, latched, for a rigid camera; every step, before the image, for a stabilised
mount), odometry and neighbour readings, publishes the ground truth for the judge, and hands the
agents' goals to the world. The handshake, the lockstep and free-running stepping, silent drones
and duplicate ids are the host's (docs/INTERFACES.md); this node only converts messages.

Speed (docs/PERFORMANCE.md): with the pybullet backend in "rendered" mode the images are drawn by
``render_workers`` processes (0 renders here; -1, the default, picks the machine's default or
``$FLYCAM_RENDER_WORKERS``). The node publishes every small message of a step first and then each
image the moment it is ready, so the agents start while the other images are still being drawn. The
end of a run logs the wall-clock time per step of each phase.

    python -m flycam_world.ros.node --ros-args --params-file scenario.yaml -p use_sim_time:=true \\
        [-p backend:=kinematic -p lag_time_constant:=0.2]
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from flycam_agent.common import contract
from flycam_agent.common.contract import STABILISED_MOUNTS, WORLD_BACKENDS, drone_topic
from flycam_agent.common.geometry import quat_to_matrix
from flycam_agent.ros import ros_io
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, WorldState
from flycam_world.backends import make_world
from flycam_world.core.config import world_config
from flycam_world.core.host import WorldHost
from flycam_world.core.world import AgentObservation, GroundTruth, WorldObservation

__all__ = ["WorldNode", "camera_info_msg", "main"]

READY_POLL_S = 0.02
TIMEOUT_POLL_S = 0.05
DEFAULT_START_TIMEOUT_S = 120.0
AUTO_RENDER_WORKERS = -1
DISTORTION_COEFFICIENTS = 5  # plumb_bob: k1, k2, t1, t2, k3 (all zero: an ideal pinhole)


def camera_info_msg(stamp: Time, frame: str, image_size: int, focal_px: float) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` of the ideal square pinhole: focal ``focal_px`` [px], principal point at the
    image centre (``image_size / 2`` in pixel-edge coordinates), no distortion."""
    c = image_size / 2.0
    info = CameraInfo(header=Header(stamp=stamp, frame_id=frame), height=image_size, width=image_size,
                      distortion_model="plumb_bob")
    info.d = [0.0] * DISTORTION_COEFFICIENTS
    info.k = [focal_px, 0.0, c, 0.0, focal_px, c, 0.0, 0.0, 1.0]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [focal_px, 0.0, c, 0.0, 0.0, focal_px, c, 0.0, 0.0, 0.0, 1.0, 0.0]
    return info


class WorldNode(Node):
    """Publishes a world, takes goals, lets the :class:`WorldHost` step it (a :class:`WorldPort`)."""

    def __init__(self) -> None:
        super().__init__(contract.WORLD_NODE)
        self.scenario = ros_io.declare_scenario(self)
        self.backend = str(self.declare_parameter(
            "backend", "pybullet",
            ParameterDescriptor(description=f"world implementation, one of {WORLD_BACKENDS}"),
        ).value)
        start_timeout = float(self.declare_parameter(
            "start_timeout", DEFAULT_START_TIMEOUT_S,
            ParameterDescriptor(description="seconds to wait for every agent and the recorder to be ready"),
        ).value)
        need_recorder = bool(self.declare_parameter(
            "wait_for_recorder", True, ParameterDescriptor(description="lockstep waits for the recorder's acks"),
        ).value)
        render_workers = int(self.declare_parameter(
            "render_workers", AUTO_RENDER_WORKERS,
            ParameterDescriptor(description=f"pybullet, rendered mode: render worker processes (0 = render in the "
                                            f"world process; {AUTO_RENDER_WORKERS} = $FLYCAM_RENDER_WORKERS or the "
                                            f"default for this machine)"),
        ).value)
        lag = float(self.declare_parameter(
            "lag_time_constant", 0.0,
            ParameterDescriptor(description="kinematic: first-order lag [s] of the drones towards their goals "
                                            "(0: on the goal)"),
        ).value)
        self.world = make_world(self.backend, world_config(self.scenario), render_workers=render_workers,
                                lag_time_constant=lag)
        self.ids: tuple[int, ...] = tuple(self.world.agent_ids)
        self.period = self.scenario.control_period
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        rendered = self.scenario.camera_mode == "rendered"

        stream = ros_io.STREAM_QOS
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK_TOPIC, stream)
        self.pub_truth = self.create_publisher(WorldState, contract.GROUND_TRUTH_TOPIC, stream)
        self.pubs: dict[int, dict[str, Any]] = {}
        for i in self.ids:
            self.pubs[i] = {
                "camera": self.create_publisher(Image if rendered else Detection,
                                                drone_topic(i, contract.IMAGE if rendered else contract.PROJECTION),
                                                stream),
                "info": self.create_publisher(CameraInfo, drone_topic(i, contract.CAMERA_INFO), stream),
                "odom": self.create_publisher(Odometry, drone_topic(i, contract.ODOM), stream),
                "neighbours": self.create_publisher(NeighbourReadings, drone_topic(i, contract.NEIGHBOURS), stream),
                "mounting": self.create_publisher(TransformStamped, drone_topic(i, contract.MOUNTING),
                                                  ros_io.LATCHED_QOS),
            }
            self.create_subscription(Goal, drone_topic(i, contract.GOAL), self._goal_handler(i), stream)
        self.host = WorldHost(self.world, self, lockstep=self.scenario.lockstep, need_recorder=need_recorder,
                              step_timeout=self.scenario.step_timeout, start_timeout=start_timeout)
        self.create_subscription(StepAck, contract.STEP_ACK_TOPIC, self._on_ack, stream)
        self.create_subscription(StepAck, contract.READY_TOPIC, self._on_ready, ros_io.LATCHED_QOS)
        if not self.stabilised:
            self._publish_mountings()
        self.ready_timer = ros_io.wall_timer(self, READY_POLL_S, self._check_start)
        self.timeout_timer = ros_io.wall_timer(self, TIMEOUT_POLL_S, self.host.check_timeout)
        self.free_timer: Any = None
        self.get_logger().info(
            f"world ({self.backend}): N={len(self.ids)}, trajectory {self.scenario.trajectory}, "
            f"{self.world.total_steps} steps, camera {self.scenario.camera_mode}, mount {self.scenario.camera_mount}, "
            f"{'lockstep' if self.scenario.lockstep else 'free-running'}"
        )
        pids = tuple(getattr(self.world, "render_worker_pids", ()))
        if rendered and self.backend == "pybullet":
            self.get_logger().info(f"render workers: {len(pids)}" + (f" (pids {' '.join(map(str, pids))})"
                                                                      if pids else " (rendering in this process)"))

    @property
    def finished(self) -> bool:
        """The run is over (complete or failed); :attr:`exit_code` says which."""
        return self.host.finished

    @property
    def exit_code(self) -> int:
        return self.host.exit_code

    # ------------------------------------------------------------------ WorldPort
    def log(self, level: str, message: str) -> None:
        ros_io.log(self, level, message)

    def goal_publishers(self, agent_id: int) -> int:
        return self.count_publishers(drone_topic(agent_id, contract.GOAL))

    def publish_observation(self, observation: WorldObservation) -> None:
        stamp = ros_io.stamp_of_step(observation.step, self.period)
        self.pub_clock.publish(Clock(clock=stamp))
        for i in self.ids:
            self._publish_agent(observation.agents[i], stamp)
        self.pub_truth.publish(self._truth_msg(observation.ground_truth, stamp))

    def publish_image(self, step: int, agent_id: int, image: np.ndarray) -> None:
        size = self.scenario.image_size
        msg = Image(header=Header(stamp=ros_io.stamp_of_step(step, self.period),
                                  frame_id=contract.camera_optical_frame(agent_id)),
                    height=size, width=size, encoding="rgb8", is_bigendian=0, step=3 * size)
        msg.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
        self.pubs[agent_id]["camera"].publish(msg)

    # ------------------------------------------------------------------ start-up
    def _publish_mountings(self) -> None:
        """A rigid camera's mounting R_c, once (latched)."""
        stamp = ros_io.stamp_of_step(0, self.period)
        for i in self.ids:
            self.pubs[i]["mounting"].publish(ros_io.mounting_msg(i, stamp, self.world.camera_mounting_quaternions[i]))

    def _check_start(self) -> None:
        started = self.host.check_start()
        if started or self.host.finished:
            self.ready_timer.cancel()
        if started and not self.scenario.lockstep:
            self.free_timer = ros_io.wall_timer(self, self.period, self.host.free_tick)

    # ------------------------------------------------------------------ inputs
    def _on_ack(self, msg: StepAck) -> None:
        self.host.on_ack(str(msg.node), int(msg.step))

    def _on_ready(self, msg: StepAck) -> None:
        self.host.on_ready(str(msg.node))

    def _goal_handler(self, agent_id: int) -> Callable[[Goal], None]:
        def handler(msg: Goal) -> None:
            try:
                position = ros_io.finite_vector(msg.position, "goal position")
                velocity = ros_io.finite_vector(msg.feedforward_velocity, "goal feed-forward velocity")
                heading = ros_io.finite_vector(msg.heading, "goal heading")
            except ValueError as err:
                self.host.reject(f"goal of drone {agent_id} step {msg.step}", err)
                return
            self.host.on_goal(agent_id, int(msg.agent_id), int(msg.step), position, velocity, heading)
        return handler

    # ------------------------------------------------------------------ outputs
    def _publish_agent(self, seen: AgentObservation, stamp: Time) -> None:
        i = seen.agent_id
        pubs = self.pubs[i]
        optical = contract.camera_optical_frame(i)
        if self.stabilised:  # the gimbal's report of this step comes before the image
            pubs["mounting"].publish(ros_io.mounting_msg(i, stamp, seen.mounting_quaternion))
        if seen.projection is not None:  # projection mode (images come later, through publish_image)
            projection = seen.projection
            pubs["camera"].publish(Detection(
                header=Header(stamp=stamp, frame_id=optical), agent_id=i, step=seen.step,
                status=Detection.DETECTED if projection.detected else Detection.NOT_VISIBLE,
                u=float(projection.u), v=float(projection.v), pixel_count=projection.pixel_count))
        pubs["info"].publish(camera_info_msg(stamp, optical, self.scenario.image_size, self.world.focal_px))
        odom = Odometry(header=Header(stamp=stamp, frame_id=contract.odom_frame(i)),
                        child_frame_id=contract.base_link_frame(i))
        odom.pose.pose.position = ros_io.point_msg(seen.odometry.position)
        odom.pose.pose.orientation = ros_io.quaternion_msg(seen.odometry.orientation)
        body = quat_to_matrix(seen.odometry.orientation).T  # twist is in the child (body) frame, REP-105
        odom.twist.twist.linear = ros_io.vector3_msg(body @ seen.odometry.linear_velocity)
        odom.twist.twist.angular = ros_io.vector3_msg(seen.odometry.angular_velocity)
        pubs["odom"].publish(odom)
        ids = sorted(seen.neighbours)
        pubs["neighbours"].publish(NeighbourReadings(
            header=Header(stamp=stamp, frame_id=f"fc{i}/base_link_enu"), agent_id=i, step=seen.step,
            neighbour_ids=ids, relative_positions=[ros_io.vector3_msg(seen.neighbours[j]) for j in ids]))

    def _truth_msg(self, truth: GroundTruth, stamp: Time) -> WorldState:
        msg = WorldState(header=Header(stamp=stamp, frame_id=contract.WORLD_FRAME), step=truth.step,
                         target_position=ros_io.point_msg(truth.target_position),
                         target_velocity=ros_io.vector3_msg(truth.target_velocity),
                         agent_ids=list(truth.agent_ids), focal_length_px=float(truth.focal_length_px),
                         image_width=int(truth.image_width), image_height=int(truth.image_height))
        msg.drone_poses = [Pose(position=ros_io.point_msg(p), orientation=ros_io.quaternion_msg(q))
                           for p, q in zip(truth.drone_positions, truth.drone_orientations, strict=True)]
        msg.drone_velocities = [ros_io.vector3_msg(v) for v in truth.drone_velocities]
        msg.camera_orientations = [ros_io.quaternion_msg(q) for q in truth.camera_orientations]
        msg.odom_origins = [ros_io.point_msg(o) for o in truth.odom_origins]
        return msg


def main(args: list[str] | None = None) -> int:
    """Entry point ``world``: runs the trajectory to its end, then exits (0, or 1 on a failed start)."""
    rclpy.init(args=args)
    node: WorldNode | None = None
    code = 0
    try:
        node = WorldNode()
        world_node = node
        ros_io.spin(node, until=lambda: world_node.finished)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except ValueError as err:  # ScenarioError, bad trajectory or backend: one line, no traceback
        print(f"flycam world: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.world.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
