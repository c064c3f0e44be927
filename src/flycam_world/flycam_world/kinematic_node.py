"""The kinematic world node: the topic contract of the world, over :class:`~flycam_world.kinematic.KinematicWorld`.

A second world implementation with no pybullet import anywhere on its path: kinematic
point-mass drones, OpenCV-drawn projection cameras (docs/SECOND_WORLD.md). It honours
docs/INTERFACES.md exactly like the pybullet world node (``flycam_world.node``), so the unchanged
agents and recorder run against it:

- publishes ``camera/mounting`` for every drone (latched) at start-up;
- waits for ``/flycam/ready`` of every agent ``fc<i>`` and (``wait_for_recorder``) of the recorder,
  giving up with exit code 1 after ``start_timeout`` seconds;
- per step k: ``/clock = t_k``, then per drone its image (``rendered``) or projection, camera info,
  odometry and neighbour readings, then ``/flycam/ground_truth``;
- lockstep (default): goes to step k + 1 when all N goals of step k and the recorder's
  ``/flycam/step_ack`` of step k are in; a goal missing for ``step_timeout`` seconds lets that drone
  keep its last goal. Free-running (``lockstep: false``): a 25 Hz wall-clock timer;
- exits 0 at the end of the trajectory.

Parameters: the scenario (``ros_io.declare_scenario``), ``start_timeout`` (double, s),
``wait_for_recorder`` (bool) and ``lag_time_constant`` (double, s; 0 puts every drone on its goal
each step).

    python -m flycam_world.kinematic_node --ros-args --params-file scenario.yaml -p use_sim_time:=true
"""

from __future__ import annotations

import sys
import time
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

from flycam_agent import ros_io
from flycam_agent.geometry import quat_to_matrix
from flycam_agent.ros_io import InputError, drone_topic
from flycam_agent.scenario import STABILISED_MOUNTS
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, WorldState
from flycam_world.kinematic import DroneReading, KinematicGoal, KinematicTruth, KinematicWorld, kinematic_config

__all__ = ["KinematicWorldNode", "camera_info_msg", "main"]

READY_POLL_S = 0.02
TIMEOUT_POLL_S = 0.05
DEFAULT_START_TIMEOUT_S = 120.0
RECORDER_NODE = "recorder"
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


class KinematicWorldNode(Node):
    """Publishes the kinematic world, takes goals, advances in lockstep or free-running."""

    def __init__(self) -> None:
        super().__init__("world")
        self.scenario = ros_io.declare_scenario(self)
        self.start_timeout = float(self.declare_parameter(
            "start_timeout", DEFAULT_START_TIMEOUT_S,
            ParameterDescriptor(description="seconds to wait for every agent and the recorder to be ready"),
        ).value)
        self.need_recorder = bool(self.declare_parameter(
            "wait_for_recorder", True, ParameterDescriptor(description="lockstep waits for the recorder's acks"),
        ).value)
        lag = float(self.declare_parameter(
            "lag_time_constant", 0.0,
            ParameterDescriptor(description="first-order lag [s] of the drones towards their goals (0: on the goal)"),
        ).value)
        self.world = KinematicWorld(kinematic_config(self.scenario, lag_time_constant=lag))
        self.ids: tuple[int, ...] = self.world.agent_ids
        self.period = self.scenario.control_period
        self.goals: dict[int, dict[int, KinematicGoal]] = {}
        self.acked: set[int] = set()
        self.ready: set[str] = set()
        self.running = False
        self.finished = False
        self.exit_code = 0
        self.step_started = 0.0
        self.timeouts = 0
        self.rejected = 0
        self.started_wall = 0.0

        stream = ros_io.STREAM_QOS
        self.rendered = self.scenario.camera_mode == "rendered"
        self.pub_clock = self.create_publisher(Clock, "/clock", stream)
        self.pub_truth = self.create_publisher(WorldState, ros_io.GROUND_TRUTH_TOPIC, stream)
        self.pubs: dict[int, dict[str, Any]] = {}
        for i in self.ids:
            camera_type, camera_suffix = (Image, ros_io.IMAGE) if self.rendered else (Detection, ros_io.PROJECTION)
            self.pubs[i] = {
                "camera": self.create_publisher(camera_type, drone_topic(i, camera_suffix), stream),
                "info": self.create_publisher(CameraInfo, drone_topic(i, ros_io.CAMERA_INFO), stream),
                "odom": self.create_publisher(Odometry, drone_topic(i, ros_io.ODOM), stream),
                "neighbours": self.create_publisher(NeighbourReadings, drone_topic(i, ros_io.NEIGHBOURS), stream),
                "mounting": self.create_publisher(TransformStamped, drone_topic(i, ros_io.MOUNTING),
                                                  ros_io.LATCHED_QOS),
            }
            self.create_subscription(Goal, drone_topic(i, ros_io.GOAL), self._goal_handler(i), stream)
        self.create_subscription(StepAck, ros_io.STEP_ACK_TOPIC, self._on_ack, stream)
        self.create_subscription(StepAck, ros_io.READY_TOPIC, self._on_ready, ros_io.LATCHED_QOS)
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        if not self.stabilised:
            self._publish_mountings()
        self.wait_started = time.monotonic()
        self.ready_timer = ros_io.wall_timer(self, READY_POLL_S, self._check_start)
        self.timeout_timer = ros_io.wall_timer(self, TIMEOUT_POLL_S, self._check_step_timeout)
        self.free_timer: Any = None
        self.get_logger().info(
            f"kinematic world: N={len(self.ids)}, trajectory {self.scenario.trajectory}, {self.world.total_steps} "
            f"steps, camera {self.scenario.camera_mode}, lag {lag:g} s, "
            f"{'lockstep' if self.scenario.lockstep else 'free-running'}"
        )

    # ------------------------------------------------------------------ start-up
    def _publish_mountings(self) -> None:
        """A rigid camera's mounting R_c, once (latched)."""
        stamp = ros_io.stamp_of_step(0, self.period)
        for i in self.ids:
            self.pubs[i]["mounting"].publish(ros_io.mounting_msg(i, stamp, self.world.camera_mounting_quaternions[i]))

    def _on_ready(self, msg: StepAck) -> None:
        self.ready.add(msg.node)

    def _expected_ready(self) -> set[str]:
        names = {f"fc{i}" for i in self.ids}
        if self.need_recorder:
            names.add(RECORDER_NODE)
        return names

    def _check_start(self) -> None:
        if self.running:
            return
        missing = self._expected_ready() - self.ready
        if not missing:
            self.ready_timer.cancel()
            self.running = True
            self.started_wall = time.monotonic()
            self.get_logger().info(f"all {len(self.ready)} processes ready after "
                                   f"{self.started_wall - self.wait_started:.2f} s: starting")
            self._publish_step()
            if not self.scenario.lockstep:
                self.free_timer = ros_io.wall_timer(self, self.period, self._free_tick)
        elif time.monotonic() - self.wait_started > self.start_timeout:
            self.get_logger().error(f"not ready after {self.start_timeout:.0f} s: missing {sorted(missing)}")
            self._finish(1)

    # ------------------------------------------------------------------ inputs
    def _goal_handler(self, agent_id: int) -> Callable[[Goal], None]:
        def handler(msg: Goal) -> None:
            what = f"goal of drone {agent_id} step {msg.step}"
            try:
                if msg.agent_id != agent_id:
                    raise InputError(f"sent on drone {agent_id}'s topic by drone {msg.agent_id}")
                if msg.step < self.world.step or msg.step > self.world.step + 1:
                    raise InputError(f"step {msg.step} while the world is at step {self.world.step}")
                goal = KinematicGoal(
                    position=ros_io.finite_vector(msg.position, "goal position"),
                    velocity=ros_io.finite_vector(msg.feedforward_velocity, "goal feed-forward velocity"),
                    heading=ros_io.finite_vector(msg.heading, "goal heading"),
                )
            except ValueError as err:
                self.rejected += 1
                self.get_logger().error(f"rejected {what}: {err}")
                return
            self.goals.setdefault(msg.step, {})[agent_id] = goal
            self._maybe_advance()
        return handler

    def _on_ack(self, msg: StepAck) -> None:
        if msg.node == RECORDER_NODE:
            self.acked.add(msg.step)
            self._maybe_advance()

    # ------------------------------------------------------------------ stepping
    def _step_complete(self, k: int) -> bool:
        have_goals = len(self.goals.get(k, {})) == len(self.ids)
        return have_goals and (not self.need_recorder or k in self.acked)

    def _maybe_advance(self) -> None:
        if self.running and self.scenario.lockstep and not self.finished and self._step_complete(self.world.step):
            self._advance()

    def _check_step_timeout(self) -> None:
        """Lockstep: a drone silent for step_timeout keeps its last goal; the world goes on."""
        if not (self.running and self.scenario.lockstep) or self.finished:
            return
        waited = time.monotonic() - self.step_started
        if waited < self.scenario.step_timeout:
            return
        k = self.world.step
        missing = sorted(set(self.ids) - set(self.goals.get(k, {})))
        recorder_late = self.need_recorder and k not in self.acked
        self.timeouts += 1
        self.get_logger().warning(
            f"step {k}: waited {waited:.1f} s; no goal from drones {missing}"
            f"{' and no recorder ack' if recorder_late else ''}: they keep their last goals"
        )
        self._advance()

    def _free_tick(self) -> None:
        if self.running and not self.finished:
            self._advance()

    def _advance(self) -> None:
        k = self.world.step
        self.world.apply(self.goals.pop(k, {}))
        for old in [s for s in self.goals if s < k]:
            del self.goals[old]
        self.acked.discard(k)
        if self.world.done:
            wall = time.monotonic() - self.started_wall
            steps = self.world.total_steps
            self.get_logger().info(
                f"run complete: {steps} steps in {wall:.2f} s ({steps / max(wall, 1e-9):.1f} steps/s), "
                f"{self.timeouts} step timeouts, {self.rejected} rejected messages"
            )
            self._finish(0)
            return
        self._publish_step()

    def _finish(self, code: int) -> None:
        self.finished = True
        self.exit_code = code

    # ------------------------------------------------------------------ outputs
    def _publish_step(self) -> None:
        observation = self.world.sense()
        stamp = ros_io.stamp_of_step(observation.step, self.period)
        self.pub_clock.publish(Clock(clock=stamp))
        for i in self.ids:
            self._publish_agent(observation.agents[i], stamp)
        self.pub_truth.publish(self._truth_msg(observation.ground_truth, stamp))
        self.step_started = time.monotonic()

    def _publish_agent(self, seen: DroneReading, stamp: Time) -> None:
        i = seen.agent_id
        pubs = self.pubs[i]
        size = self.scenario.image_size
        optical = f"fc{i}/camera_optical"
        if self.stabilised:  # the gimbal's report of this step comes before the image
            pubs["mounting"].publish(ros_io.mounting_msg(i, stamp, seen.mounting_quaternion))
        if seen.image is not None:
            image = Image(header=Header(stamp=stamp, frame_id=optical), height=size, width=size, encoding="rgb8",
                          is_bigendian=0, step=3 * size)
            image.data = np.ascontiguousarray(seen.image, dtype=np.uint8).tobytes()
            pubs["camera"].publish(image)
        else:
            projection = seen.projection
            assert projection is not None
            pubs["camera"].publish(Detection(
                header=Header(stamp=stamp, frame_id=optical), agent_id=i, step=seen.step,
                status=Detection.DETECTED if projection.detected else Detection.NOT_VISIBLE,
                u=float(projection.u), v=float(projection.v), pixel_count=projection.pixel_count))
        pubs["info"].publish(camera_info_msg(stamp, optical, size, self.world.focal_px))
        odom = Odometry(header=Header(stamp=stamp, frame_id=f"fc{i}/odom"), child_frame_id=f"fc{i}/base_link")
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

    def _truth_msg(self, truth: KinematicTruth, stamp: Time) -> WorldState:
        msg = WorldState(header=Header(stamp=stamp, frame_id="world"), step=truth.step,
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
    """Entry point ``python -m flycam_world.kinematic_node``: runs the trajectory to its end, then exits
    (0; 1 on a failed start; 2 on a bad scenario)."""
    rclpy.init(args=args)
    node: KinematicWorldNode | None = None
    code = 0
    try:
        node = KinematicWorldNode()
        world_node = node
        ros_io.spin(node, until=lambda: world_node.finished)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except ValueError as err:  # ScenarioError, bad trajectory: one line, no traceback
        print(f"flycam kinematic world: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
