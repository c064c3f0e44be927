"""The world node: a thin ROS adapter over :class:`flycam_world.core.scene.World`.

It owns time (publishes /clock; every node runs with use_sim_time), publishes each drone's
camera image (or the ideal detector's result), camera info, camera mounting (once, latched, for a
rigid camera; every step, before the image, for a stabilised mount), odometry and neighbour
readings, publishes the ground truth for the judge, and flies the agents' goals with the
on-board SE(3) controller. Lockstep (default): step k+1 starts only when every goal of step k and
the recorder's acknowledgement of step k are in (docs/INTERFACES.md). A goal missing for longer
than ``step_timeout`` seconds lets that drone keep its last goal (logged, and counted in the
final log line). Free-running (``lockstep: false``): a 25 Hz wall-clock timer, whatever has
arrived is used.

Speed (docs/PERFORMANCE.md): in "rendered" mode the images are drawn by ``render_workers``
processes (:class:`flycam_world.render_pool.RenderPool`; 0 renders here; -1, the default, picks
:func:`~flycam_world.render_pool.default_render_workers` or the ``FLYCAM_RENDER_WORKERS``
environment variable). The pool starts rendering step k+1 as soon as step k is flown; the node
publishes every small message of a step first and then each image the moment it is ready, so
the agents start while the other images are still being drawn. In lockstep the world flies step
k as soon as the N goals are in and waits for the recorder's acknowledgement of step k only
before it publishes step k+1, so the recorder's writing overlaps the physics and the rendering;
the recorder still holds every step before the next one is published. The end of a run logs the
wall-clock time per step of each phase (flying, sensing, waiting for images, publishing, waiting
for the agents, waiting for the recorder).

    python -m flycam_world.node --ros-args --params-file scenario.yaml -p use_sim_time:=true
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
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
from flycam_world.bridge import world_config
from flycam_world.core.scene import AgentObservation, DroneGoal, GroundTruth, World
from flycam_world.render_pool import AUTO_RENDER_WORKERS, default_render_workers

__all__ = ["RENDER_WORKERS_ENV", "StepProfile", "WorldNode", "main", "render_workers_setting"]

READY_POLL_S = 0.02
TIMEOUT_POLL_S = 0.05
#: environment variable read when the ``render_workers`` parameter is AUTO_RENDER_WORKERS (-1)
RENDER_WORKERS_ENV = "FLYCAM_RENDER_WORKERS"
_MS_PER_S = 1000.0


def render_workers_setting(parameter: int, n_cameras: int, environ: dict[str, str] | None = None) -> int:
    """Number of render workers for the ``render_workers`` parameter value.

    ``>= 0``: that many. ``-1`` (AUTO): ``$FLYCAM_RENDER_WORKERS`` if set (an integer >= 0; a way
    for launch scripts and benchmarks to choose without a params-file entry), else
    :func:`default_render_workers`. ValueError on anything else.
    """
    env = os.environ if environ is None else environ
    if parameter == AUTO_RENDER_WORKERS:
        text = env.get(RENDER_WORKERS_ENV, "").strip()
        if not text:
            return default_render_workers(n_cameras)
        try:
            value = int(text)
        except ValueError as err:
            raise ValueError(f"{RENDER_WORKERS_ENV}={text!r} is not an integer >= 0") from err
        if value < 0:
            raise ValueError(f"{RENDER_WORKERS_ENV}={text!r} is not an integer >= 0")
        return value
    if parameter < 0:
        raise ValueError(f"render_workers={parameter} must be >= 0, or {AUTO_RENDER_WORKERS} for the default")
    return parameter


class StepProfile:
    """Seconds per phase of the stepping, summed over a run: wall clock (``time.perf_counter``) and
    the CPU time of the node's own thread in it (``time.thread_time``; wall minus CPU is waiting
    or being preempted).

    Phases: ``fly`` (World.apply: controller and physics, then handing the next step to the
    render pool), ``sense`` (odometry, neighbours, ground truth), ``images`` (waiting for images:
    rendering in serial mode), ``publish`` (building and publishing messages), ``agents`` (from
    the end of publishing to the last goal), ``recorder`` (after flying, waiting for the
    recorder's acknowledgement).
    """

    PHASES = ("fly", "sense", "images", "publish", "agents", "recorder")

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(self.PHASES, 0.0)
        self.cpu_seconds = dict.fromkeys(self.PHASES, 0.0)
        self.steps = 0

    def add(self, phase: str, seconds: float, cpu_seconds: float = 0.0) -> None:
        """Add ``seconds`` [s] of wall clock, of which ``cpu_seconds`` [s] on the CPU, to ``phase``."""
        if phase not in self.seconds:
            raise ValueError(f"StepProfile: unknown phase {phase!r}, expected one of {self.PHASES}")
        self.seconds[phase] += max(0.0, seconds)
        self.cpu_seconds[phase] += max(0.0, cpu_seconds)

    def summary(self) -> str:
        """One line: mean milliseconds per step of each phase (and its CPU part) and the sums."""
        steps = max(self.steps, 1)
        parts = [f"{name} {_MS_PER_S * self.seconds[name] / steps:.2f}" for name in self.PHASES]
        cpu = [f"{name} {_MS_PER_S * self.cpu_seconds[name] / steps:.2f}" for name in self.PHASES]
        total = _MS_PER_S * sum(self.seconds.values()) / steps
        total_cpu = _MS_PER_S * sum(self.cpu_seconds.values()) / steps
        return (f"profile, ms per step over {self.steps} steps: {', '.join(parts)} (sum {total:.2f}); "
                f"node thread CPU: {', '.join(cpu)} (sum {total_cpu:.2f})")


class WorldNode(Node):
    """Publishes the world, takes goals, advances the simulation in lockstep or free-running."""

    def __init__(self, world_factory: Callable[[Any], Any] | None = None) -> None:
        super().__init__("world")
        self.scenario = ros_io.declare_scenario(self)
        self.start_timeout = float(self.declare_parameter(
            "start_timeout", 120.0,
            ParameterDescriptor(description="seconds to wait for every agent and the recorder to be ready"),
        ).value)
        self.need_recorder = bool(self.declare_parameter(
            "wait_for_recorder", True, ParameterDescriptor(description="lockstep waits for the recorder's acks"),
        ).value)
        requested = int(self.declare_parameter(
            "render_workers", AUTO_RENDER_WORKERS,
            ParameterDescriptor(description=f"rendered mode: render worker processes (0 = render in the world "
                                            f"process; {AUTO_RENDER_WORKERS} = ${RENDER_WORKERS_ENV} or the "
                                            f"default for this machine)"),
        ).value)
        rendered = self.scenario.camera_mode == "rendered"
        self.render_workers = render_workers_setting(requested, self.scenario.n_cameras) if rendered else 0
        workers = self.render_workers
        factory = world_factory if world_factory is not None else (
            lambda s: World(world_config(s), render_workers=workers))
        self.world = factory(self.scenario)
        self.ids: tuple[int, ...] = tuple(self.world.agent_ids)
        self.period = self.scenario.control_period
        self.goals: dict[int, dict[int, DroneGoal]] = {}
        self.acked: set[int] = set()
        self.ready: set[str] = set()
        self.running = False
        self.finished = False
        self.exit_code = 0
        self.step_started = 0.0
        self.timeouts = 0
        self.silent: set[int] = set()  # drones that missed step_timeout; not waited for until heard again
        self.rejected = 0
        self.started_wall = 0.0
        self.published = -1  # last step published; lockstep: world.step == published (waiting for goals)
        # or published + 1 (flown, waiting for the recorder's ack of `published`)
        self.profile = StepProfile()
        self.mark = time.perf_counter()  # end of the last profiled phase
        self.mark_cpu = time.thread_time()

        stream = ros_io.STREAM_QOS
        self.pub_clock = self.create_publisher(Clock, "/clock", stream)
        self.pub_truth = self.create_publisher(WorldState, ros_io.GROUND_TRUTH_TOPIC, stream)
        self.pubs: dict[int, dict[str, Any]] = {}
        for i in self.ids:
            self.pubs[i] = {
                "camera": self.create_publisher(Image if rendered else Detection,
                                                drone_topic(i, ros_io.IMAGE if rendered else ros_io.PROJECTION),
                                                stream),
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
            f"world: N={len(self.ids)}, trajectory {self.scenario.trajectory}, {self.world.total_steps} steps, "
            f"camera {self.scenario.camera_mode}, {'lockstep' if self.scenario.lockstep else 'free-running'}"
        )
        if rendered:
            pids = self.world.render_worker_pids
            self.get_logger().info(f"render workers: {len(pids)}" + (f" (pids {' '.join(map(str, pids))})"
                                                                      if pids else " (rendering in this process)"))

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
            names.add("recorder")
        return names

    def _check_start(self) -> None:
        if self.running:
            return
        missing = self._expected_ready() - self.ready
        if not self.world.render_pool_ready():
            missing.add("render workers")
        if self._refuse_duplicates():
            self.ready_timer.cancel()
            return
        if not missing:
            self.ready_timer.cancel()
            self.running = True
            self.started_wall = time.monotonic()
            self.get_logger().info(f"all {len(self.ready)} processes ready after "
                                   f"{self.started_wall - self.wait_started:.2f} s: starting")
            self.mark = time.perf_counter()
            self.mark_cpu = time.thread_time()
            self._publish_step()
            if not self.scenario.lockstep:
                self.free_timer = ros_io.wall_timer(self, self.period, self._free_tick)
        elif time.monotonic() - self.wait_started > self.start_timeout:
            self.get_logger().error(f"not ready after {self.start_timeout:.0f} s: missing {sorted(missing)}")
            self._finish(1)

    def _refuse_duplicates(self) -> bool:
        """Two processes publishing one drone's goal (duplicate agent id) at start: log it and exit 1."""
        duplicates = [i for i in self.ids if self.count_publishers(drone_topic(i, ros_io.GOAL)) > 1]
        if not duplicates:
            return False
        self.get_logger().error(
            f"duplicate agent ids {duplicates}: more than one process publishes "
            f"{', '.join(drone_topic(i, ros_io.GOAL) for i in duplicates)}; refusing to start")
        self._finish(1)
        return True

    # ------------------------------------------------------------------ inputs
    def _goal_handler(self, agent_id: int) -> Callable[[Goal], None]:
        def handler(msg: Goal) -> None:
            what = f"goal of drone {agent_id} step {msg.step}"
            try:
                if msg.agent_id != agent_id:
                    raise InputError(f"sent on drone {agent_id}'s topic by drone {msg.agent_id}")
                if msg.step < self.world.step or msg.step > self.world.step + 1:
                    raise InputError(f"step {msg.step} while the world is at step {self.world.step}")
                goal = DroneGoal(
                    position=ros_io.finite_vector(msg.position, "goal position"),
                    velocity=ros_io.finite_vector(msg.feedforward_velocity, "goal feed-forward velocity"),
                    heading=ros_io.finite_vector(msg.heading, "goal heading"),
                )
            except ValueError as err:
                self.rejected += 1
                self.get_logger().error(f"rejected {what}: {err}")
                return
            if agent_id in self.silent:
                self.silent.discard(agent_id)
                self.get_logger().info(f"drone {agent_id} is heard again (goal of step {msg.step}): waiting for it")
            self.goals.setdefault(msg.step, {})[agent_id] = goal
            self._maybe_advance()
        return handler

    def _on_ack(self, msg: StepAck) -> None:
        if msg.node == "recorder":
            self.acked.add(msg.step)
            self._maybe_advance()

    # ------------------------------------------------------------------ stepping
    def _goals_complete(self, k: int) -> bool:
        """Every drone that is not silent has sent its goal of step k."""
        got = self.goals.get(k, {})
        return all(i in got for i in self.ids if i not in self.silent)

    def _ack_in(self, k: int) -> bool:
        return not self.need_recorder or k in self.acked

    def _lap(self, phase: str) -> None:
        now = time.perf_counter()
        cpu = time.thread_time()
        self.profile.add(phase, now - self.mark, cpu - self.mark_cpu)
        self.mark = now
        self.mark_cpu = cpu

    def _maybe_advance(self) -> None:
        """Lockstep: fly step k once its N goals are in; publish step k+1 once the recorder holds step k."""
        if not (self.running and self.scenario.lockstep) or self.finished:
            return
        k = self.published
        if self.world.step == k:
            if not self._goals_complete(k):
                return
            self._lap("agents")
            self._fly()
        if self.world.step == k + 1 and self._ack_in(k):
            self._lap("recorder")
            self._next_step()

    def _check_step_timeout(self) -> None:
        """Lockstep: a drone silent for step_timeout keeps its last goal; a late recorder is not waited for.

        Duplicate agent ids are checked at start only: the endpoints of a killed agent stay in the DDS
        graph for its lease duration, so mid-run a restarted agent would look like a duplicate."""
        if not (self.running and self.scenario.lockstep) or self.finished:
            return
        waited = time.monotonic() - self.step_started
        if waited < self.scenario.step_timeout:
            return
        k = self.published
        got = self.goals.get(k, {})
        missing = sorted(i for i in self.ids if i not in got and i not in self.silent) if self.world.step == k else []
        recorder_late = not self._ack_in(k)
        self.timeouts += 1
        self.silent.update(missing)
        self.get_logger().warning(
            f"step {k}: waited {waited:.1f} s; no goal from drones {missing}"
            f"{' and no recorder ack' if recorder_late else ''}: they keep their last goals"
            f"{' and are not waited for until heard again' if missing else ''}"
        )
        if self.world.step == k:
            self._lap("agents")
            self._fly()
        self._lap("recorder")
        self._next_step()

    def _free_tick(self) -> None:
        if self.running and not self.finished:
            self._lap("agents")
            self._fly()
            self._next_step()

    def _fly(self) -> None:
        """Fly the current step with the goals that are in (the pool starts on the next step's images)."""
        k = self.world.step
        self.world.apply(self.goals.pop(k, {}))
        for old in [s for s in self.goals if s < k]:
            del self.goals[old]
        self.profile.steps += 1
        self._lap("fly")

    def _next_step(self) -> None:
        """After flying step k: publish step k+1, or end the run."""
        self.acked.discard(self.published)
        if self.world.done:
            wall = time.monotonic() - self.started_wall
            steps = self.world.total_steps
            self.get_logger().info(
                f"run complete: {steps} steps in {wall:.2f} s ({steps / max(wall, 1e-9):.1f} steps/s, "
                f"{steps * self.period / max(wall, 1e-9):.2f}x real time), {self.timeouts} step timeouts, "
                f"{self.rejected} rejected messages"
            )
            self.get_logger().info(f"{self.profile.summary()}; {self.render_workers} render workers")
            self._finish(0)
            return
        self._publish_step()

    def _finish(self, code: int) -> None:
        self.finished = True
        self.exit_code = code

    # ------------------------------------------------------------------ outputs
    def _publish_step(self) -> None:
        """Publish the current step: clock, every small message, ground truth, then each image as it is ready."""
        observation = self.world.sense(images=False)
        k = observation.step
        self.published = k
        self._lap("sense")
        stamp = ros_io.stamp_of_step(k, self.period)
        self.pub_clock.publish(Clock(clock=stamp))
        for i in self.ids:
            self._publish_agent(observation.agents[i], stamp)
        self.pub_truth.publish(self._truth_msg(observation.ground_truth, stamp))
        self._lap("publish")
        if self.scenario.camera_mode == "rendered":
            for i, image in self.world.images_as_ready():
                self._lap("images")
                self._publish_image(i, image, stamp)
                self._lap("publish")
        self.step_started = time.monotonic()

    def _publish_image(self, agent_id: int, pixels: np.ndarray, stamp: Any) -> None:
        size = self.scenario.image_size
        image = Image(header=Header(stamp=stamp, frame_id=f"fc{agent_id}/camera_optical"), height=size, width=size,
                      encoding="rgb8", is_bigendian=0, step=3 * size)
        image.data = np.ascontiguousarray(pixels, dtype=np.uint8).tobytes()
        self.pubs[agent_id]["camera"].publish(image)

    def _publish_agent(self, seen: AgentObservation, stamp: Any) -> None:
        i = seen.agent_id
        pubs = self.pubs[i]
        optical = f"fc{i}/camera_optical"
        if self.stabilised:  # the gimbal's report of this step comes before the image
            pubs["mounting"].publish(ros_io.mounting_msg(i, stamp, seen.mounting_quaternion))
        if seen.projection is not None:  # projection mode (the images follow in _publish_step)
            projection = seen.projection
            pubs["camera"].publish(Detection(
                header=Header(stamp=stamp, frame_id=optical), agent_id=i, step=seen.step,
                status=Detection.DETECTED if projection.detected else Detection.NOT_VISIBLE,
                u=float(projection.u), v=float(projection.v), pixel_count=projection.pixel_count))
        pubs["info"].publish(self._camera_info(stamp, optical))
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

    def _camera_info(self, stamp: Any, frame: str) -> CameraInfo:
        size = self.scenario.image_size
        f = self.world.camera.focal_px
        c = size / 2.0  # principal point at the image centre (pixel-edge coordinates)
        info = CameraInfo(header=Header(stamp=stamp, frame_id=frame), height=size, width=size,
                          distortion_model="plumb_bob")
        info.d = [0.0] * 5
        info.k = [f, 0.0, c, 0.0, f, c, 0.0, 0.0, 1.0]
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = [f, 0.0, c, 0.0, 0.0, f, c, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info

    def _truth_msg(self, truth: GroundTruth, stamp: Any) -> WorldState:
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
    except ValueError as err:  # ScenarioError, bad trajectory: one line, no traceback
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

