"""The world node: the ROS edge of :class:`flycam_world.core.host.WorldHost` over any world implementation.

One node for every world (parameter ``backend``: ``pybullet``, the default, or ``kinematic``;
:mod:`flycam_world.backends`). It owns time (publishes /clock; every node runs with use_sim_time),
publishes each drone's camera image (or the ideal detector's result), camera info (once,
latched), camera mounting (once, latched, for a rigid camera; every step, before the image, for a stabilised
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

A node that hosts a world of drones flown elsewhere (``flycam_px4``'s scene node over PX4 SITL)
builds this node with its own world (``world_factory``) and ``flies_drones=False``: the vehicles'
own flight controllers and gimbal drivers publish odometry and the camera mounting, this node the
rest (clock, cameras, proximity readings, ground truth), and it counts their goals as usual.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from flycam_agent.common import contract
from flycam_agent.common.contract import STABILISED_MOUNTS, WORLD_BACKENDS, DetectionStatus, drone_topic, ns_of_step
from flycam_agent.common.geometry import quat_to_matrix
from flycam_agent.common.scenario import Scenario
from flycam_agent.common.wait_clock import logged_wait_clock
from flycam_agent.ros import cdr, ros_io
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, WorldState
from flycam_world.backends import make_world
from flycam_world.core.config import world_config
from flycam_world.core.host import WorldHost
from flycam_world.core.sensors import Odometry as OdometryReading
from flycam_world.core.world import AgentObservation, DroneGoal, GroundTruth, WorldModel, WorldObservation

__all__ = ["START_TOPIC", "WorldFactory", "WorldNode", "camera_info_msg", "decode_goal_message", "encode_odometry",
           "main", "run_world_node"]

START_TOPIC = "/flycam/start"
"""flycam_msgs/StepAck (latched), only with a start lead: header stamp = the wall time (epoch) of step 0."""
READY_POLL_S = 0.02
TIMEOUT_POLL_S = 0.05
DEFAULT_START_TIMEOUT_S = 120.0
AUTO_RENDER_WORKERS = -1
_NO_TRANSLATION = (0.0, 0.0, 0.0)  # the camera centre is the body origin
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


WorldFactory = Callable[[Node, Scenario, int], WorldModel]
"""Builds the hosted world from the node, the scenario and the ``render_workers`` parameter."""


class WorldNode(Node):
    """Publishes a world, takes goals, lets the :class:`WorldHost` step it (a :class:`WorldPort`).

    Args:
        node_name: the ROS node name.
        world_factory: builds the world (default: :func:`~flycam_world.backends.make_world` of the
            ``backend`` parameter).
        flies_drones: the world flies the drones and so also publishes their odometry and camera
            mounting (True); False when the vehicles' own drivers publish those (the world only counts
            and checks the goals).
        extra_ready: the names whose ready message the start also waits for (:class:`WorldHost`), from the
            scenario.
        start_lead: [s] from the scenario: step 0 comes this long after everybody is ready, and its wall
            time (epoch) is announced on :data:`START_TOPIC` at once (a rolling start; None or 0: at once).
    """

    def __init__(self, *, node_name: str = contract.WORLD_NODE, world_factory: WorldFactory | None = None,
                 flies_drones: bool = True, extra_ready: Callable[[Scenario], Iterable[str]] | None = None,
                 start_lead: Callable[[Scenario], float] | None = None) -> None:
        super().__init__(node_name)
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
        if world_factory is None:
            self.world: WorldModel = make_world(self.backend, world_config(self.scenario),
                                                render_workers=render_workers, lag_time_constant=lag)
        else:
            self.world = world_factory(self, self.scenario, render_workers)
            self.backend = type(self.world).__name__
        self.flies_drones = flies_drones
        self.ids: tuple[int, ...] = tuple(self.world.agent_ids)
        self.period = self.scenario.control_period
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        rendered = self.scenario.camera_mode == "rendered"

        # every per-step message is written as CDR bytes (flycam_agent.ros.cdr) and published raw: no message
        # objects per step (docs/PERFORMANCE.md, section 8)
        stream = ros_io.STREAM_QOS
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK_TOPIC, stream)
        self.pub_truth = self.create_publisher(WorldState, contract.GROUND_TRUTH_TOPIC, stream)
        self.pubs: dict[int, dict[str, Any]] = {}
        for i in self.ids:
            self.pubs[i] = {
                "camera": self.create_publisher(Image if rendered else Detection,
                                                drone_topic(i, contract.IMAGE if rendered else contract.PROJECTION),
                                                stream),
                "info": self.create_publisher(CameraInfo, drone_topic(i, contract.CAMERA_INFO),
                                              ros_io.CAMERA_INFO_QOS),
                "neighbours": self.create_publisher(NeighbourReadings, drone_topic(i, contract.NEIGHBOURS), stream),
            }
            if flies_drones:  # else the vehicle's flight controller and gimbal driver publish these
                self.pubs[i]["odom"] = self.create_publisher(Odometry, drone_topic(i, contract.ODOM), stream)
                self.pubs[i]["mounting"] = self.create_publisher(TransformStamped, drone_topic(i, contract.MOUNTING),
                                                                 ros_io.LATCHED_QOS)
            self.create_subscription(Goal, drone_topic(i, contract.GOAL), self._goal_handler(i), stream, raw=True)
        self.host = WorldHost(self.world, self, lockstep=self.scenario.lockstep, need_recorder=need_recorder,
                              step_timeout=self.scenario.step_timeout, start_timeout=start_timeout,
                              wait_clock=logged_wait_clock(self.log),
                              extra_ready=() if extra_ready is None else extra_ready(self.scenario),
                              start_lead=0.0 if start_lead is None else start_lead(self.scenario),
                              announce_start=self._announce_start,
                              on_step=None if flies_drones else self._publish_clock,
                              unmatched=self._unmatched_readers)
        self.pub_start = (self.create_publisher(StepAck, START_TOPIC, ros_io.LATCHED_QOS)
                          if self.host.start_lead > 0.0 else None)
        self.create_subscription(StepAck, contract.STEP_ACK_TOPIC, self._on_ack, stream, raw=True)
        self.create_subscription(StepAck, contract.READY_TOPIC, self._on_ready, ros_io.LATCHED_QOS)
        self.frames = {i: (contract.camera_optical_frame(i), contract.odom_frame(i), contract.base_link_frame(i),
                           contract.base_link_enu_frame(i)) for i in self.ids}
        self._publish_camera_infos()
        if not self.stabilised and flies_drones:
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
        stamp = ns_of_step(observation.step, self.period)
        if self.flies_drones:  # else the clock went out when the step began (_publish_clock)
            self.pub_clock.publish(cdr.encode_clock(stamp))
        for i in self.ids:
            self._publish_agent(observation.agents[i], stamp)
        self.pub_truth.publish(self._truth_msg(observation.ground_truth, stamp))

    def publish_image(self, step: int, agent_id: int, image: np.ndarray) -> None:
        size = self.scenario.image_size
        pixels = np.ascontiguousarray(image, dtype=np.uint8)
        self.pubs[agent_id]["camera"].publish(cdr.encode_image(
            ns_of_step(step, self.period), self.frames[agent_id][0], size, size, "rgb8", 3 * size, pixels.data))

    def _announce_start(self, lead: float) -> None:
        """Step 0 at wall time now + ``lead`` [s]: published once (latched), stamped with that epoch time."""
        if self.pub_start is not None:
            at = time.time_ns() + round(lead * contract.NS_PER_S)
            self.pub_start.publish(cdr.encode_step_ack(at, "", contract.WORLD_NODE, 0, 0))

    def _publish_clock(self, step: int) -> None:
        """/clock of ``step``, before the world senses it: drones flown elsewhere sample their odometry and
        camera mount on this clock, as the world samples their poses for its cameras."""
        self.pub_clock.publish(cdr.encode_clock(ns_of_step(step, self.period)))

    # ------------------------------------------------------------------ start-up
    def _publish_camera_infos(self) -> None:
        """Every camera's intrinsics, once (latched; they never change in a simulated run), stamped 0."""
        stamp = ros_io.stamp_of_step(0, self.period)
        for i in self.ids:
            self.pubs[i]["info"].publish(camera_info_msg(stamp, self.frames[i][0], self.scenario.image_size,
                                                         self.world.focal_px))

    def _publish_mountings(self) -> None:
        """A rigid camera's mounting R_c, once (latched), stamped 0."""
        for i in self.ids:
            self._publish_mounting(i, 0, self.world.camera_mounting_quaternions[i])

    def _publish_mounting(self, agent_id: int, stamp: int, q_xyzw: np.ndarray) -> None:
        """``camera/mounting``: base_link -> camera_optical, R_bc as (x, y, z, w), no translation (the camera
        centre is the body origin); ``stamp`` [ns] of the step."""
        optical, _odom, base_link, _enu = self.frames[agent_id]
        self.pubs[agent_id]["mounting"].publish(cdr.encode_transform(stamp, base_link, optical, _NO_TRANSLATION,
                                                                     q_xyzw.tolist()))

    def _step_writers(self) -> list[tuple[str, Any]]:
        """Every per-step writer of this node with the contract name of its topic (a suffix or a global topic)."""
        writers: list[tuple[str, Any]] = [(contract.CLOCK_TOPIC, self.pub_clock),
                                          (contract.GROUND_TRUTH_TOPIC, self.pub_truth)]
        camera = contract.IMAGE if self.scenario.camera_mode == "rendered" else contract.PROJECTION
        for pubs in self.pubs.values():
            writers += [(camera, pubs["camera"]), (contract.NEIGHBOURS, pubs["neighbours"])]
            if "odom" in pubs:
                writers.append((contract.ODOM, pubs["odom"]))
            if "mounting" in pubs and self.stabilised:  # per step; a rigid mounting is latched (late joiners get it)
                writers.append((contract.MOUNTING, pubs["mounting"]))
        return writers

    def _unmatched_readers(self) -> list[str]:
        """The per-step writers that have not yet matched every reader the contract names
        (:func:`~flycam_agent.common.contract.world_output_readers`) or the graph lists: a reader not matched yet,
        or not even listed yet, would miss step 0."""
        expected = contract.world_output_readers(len(self.ids), recorder=self.host.need_recorder,
                                                 own_clock_reader=bool(self.get_parameter("use_sim_time").value))
        missing = []
        for name, pub in self._step_writers():
            needed = max(expected[name], self.count_subscribers(pub.topic_name))
            if pub.get_subscription_count() < needed:
                missing.append(f"{needed} matched subscribers of {pub.topic_name}")
        return missing

    def _check_start(self) -> None:
        started = self.host.check_start()
        if started or self.host.finished:
            self.ready_timer.cancel()
        if started and not self.scenario.lockstep:
            self.free_timer = ros_io.wall_timer(self, self.period, self.host.free_tick)

    # ------------------------------------------------------------------ inputs
    def _on_ack(self, data: bytes) -> None:
        try:
            msg = cdr.decode_step_ack(data)
        except cdr.CdrError as err:
            self.host.reject("step acknowledgement", err)
            return
        self.host.on_ack(msg.node, msg.step)

    def _on_ready(self, msg: StepAck) -> None:
        self.host.on_ready(str(msg.node))

    def _goal_handler(self, agent_id: int) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            try:
                sender, step, goal = decode_goal_message(data)
            except ValueError as err:  # CdrError, InputError
                self.host.reject(f"goal of drone {agent_id}", err)
                return
            self.host.on_goal(agent_id, sender, step, goal.position, goal.velocity, goal.heading)
        return handler

    # ------------------------------------------------------------------ outputs
    def _publish_agent(self, seen: AgentObservation, stamp: int) -> None:
        i = seen.agent_id
        pubs = self.pubs[i]
        optical, odom_frame, base_link, enu_frame = self.frames[i]
        if self.stabilised and self.flies_drones:  # the gimbal's report of this step comes before the image
            self._publish_mounting(i, stamp, seen.mounting_quaternion)
        if seen.projection is not None:  # projection mode (images come later, through publish_image)
            projection = seen.projection
            pubs["camera"].publish(cdr.encode_detection(
                stamp, optical, i, seen.step,
                DetectionStatus.DETECTED if projection.detected else DetectionStatus.NOT_VISIBLE,
                float(projection.u), float(projection.v), int(projection.pixel_count)))
        if self.flies_drones:
            pubs["odom"].publish(encode_odometry(stamp, odom_frame, base_link, seen.odometry))
        ids = sorted(seen.neighbours)
        pubs["neighbours"].publish(cdr.encode_neighbours(stamp, enu_frame, i, seen.step, ids,
                                                         [seen.neighbours[j].tolist() for j in ids]))

    def _truth_msg(self, truth: GroundTruth, stamp: int) -> bytes:
        poses = [(*p.tolist(), *q.tolist()) for p, q in zip(truth.drone_positions, truth.drone_orientations,
                                                             strict=True)]
        return cdr.encode_world_state(
            stamp, contract.WORLD_FRAME, truth.step, truth.target_position.tolist(), truth.target_velocity.tolist(),
            list(truth.agent_ids), poses, truth.drone_velocities.tolist(), truth.camera_orientations.tolist(),
            truth.odom_origins.tolist(), float(truth.focal_length_px), int(truth.image_width),
            int(truth.image_height))


def decode_goal_message(data: bytes) -> tuple[int, int, DroneGoal]:
    """``(sender id, step, goal)`` of a ``flycam_msgs/Goal``'s CDR bytes (odometry frame, ENU axes); ``ValueError``
    (one line: ``CdrError`` for bad bytes, ``InputError`` naming the field for NaN/inf) otherwise."""
    msg = cdr.decode_goal(data)
    try:
        goal = DroneGoal(position=ros_io.finite_values(msg.position, "goal position"),
                         velocity=ros_io.finite_values(msg.feedforward_velocity, "goal feed-forward velocity"),
                         heading=ros_io.finite_values(msg.heading, "goal heading"))
    except ValueError as err:
        raise ros_io.InputError(f"step {msg.step}: {err}") from err
    return int(msg.agent_id), int(msg.step), goal


def encode_odometry(stamp: int, odom_frame: str, base_link: str, odometry: OdometryReading) -> bytes:
    """``nav_msgs/Odometry`` CDR bytes of ``odometry`` at ``stamp`` [ns]: pose in ``odom_frame``, twist in the
    child (body) frame ``base_link`` (REP-105), no covariance."""
    body = quat_to_matrix(odometry.orientation).T
    return cdr.encode_odometry(stamp, odom_frame, base_link, odometry.position.tolist(), odometry.orientation.tolist(),
                               (body @ odometry.linear_velocity).tolist(), odometry.angular_velocity.tolist())


def run_world_node(make_node: Callable[[], WorldNode], *, prog: str, args: list[str] | None = None,
                   on_finish: Callable[[WorldNode], None] | None = None) -> int:
    """Init ROS, build a world node with ``make_node``, spin it until the run is over, shut down: the exit code
    (the node's: 0, or 1 on a failed start; 130 on a signal; 2 with one line on stderr, ``prog: error: ...``,
    for a bad scenario, trajectory or backend). ``on_finish`` runs after a run that ended by itself."""
    rclpy.init(args=args)
    node: WorldNode | None = None
    code = 0
    try:
        node = make_node()
        world_node = node
        ros_io.spin(node, until=lambda: world_node.finished)
        code = node.exit_code
        if on_finish is not None:
            on_finish(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except ValueError as err:  # ScenarioError, bad trajectory or backend: one line, no traceback
        print(f"{prog}: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.world.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main(args: list[str] | None = None) -> int:
    """Entry point ``world``: runs the trajectory to its end, then exits (0, or 1 on a failed start)."""
    return run_world_node(WorldNode, prog="flycam world", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
