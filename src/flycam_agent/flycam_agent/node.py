"""The flying camera node: one process per drone, a thin adapter over :class:`FlyingCamera`.

Start one per drone, identity from the namespace::

    ros2-less:  python -m flycam_agent.node --ros-args -r __ns:=/fc3 --params-file scenario.yaml \
                    -p use_sim_time:=true

Subscribes only to its own sensors (image or projection, camera info, camera mounting, odometry,
neighbour readings), to its ring neighbours' velocity shares and to /clock. The camera mounting
(base_link -> camera_optical) comes once for a rigid camera and every step for a stabilised one
(``camera_mount`` locked or follow, a gimbal's report); the image axes of Eq. 2-4 are those of the
odometry attitude times that mounting, never ground truth. Publishes its
predicted velocity v'_i(k), its consensus velocity v_i(k), its detection and its goal, each with
agent id and step. The three rounds of a step (docs/INTERFACES.md) advance as soon as their inputs
are in; nothing waits on time in lockstep mode. In free-running mode (``lockstep: false``) a round
whose neighbour shares are late goes on with what it has when the next step's sensors arrive.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from flycam_agent import ros_io
from flycam_agent.core.agent import FlyingCamera, GoalResult, PredictResult
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.formation import ring_neighbours
from flycam_agent.core.noise import DetectionStatus
from flycam_agent.geometry import quat_to_matrix
from flycam_agent.ros_io import InputError, drone_topic
from flycam_agent.scenario import STABILISED_MOUNTS, agent_config, message_loss
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, VelocityShare

__all__ = ["AgentNode", "image_to_array", "main"]

MAX_STEPS_AHEAD = 2
"""A message more than this many steps ahead of the step in progress is rejected as 'from the future'."""

READY_POLL_S = 0.02
WAIT_LOG_PERIOD_S = 5.0
SILENCE_POLL_S = 0.05


def image_to_array(msg: Image, expected_size: int) -> np.ndarray:
    """RGB uint8 (H, W, 3) view of a ``sensor_msgs/Image``; :class:`InputError` unless rgb8 of the expected size."""
    if msg.encoding != "rgb8":
        raise InputError(f"image encoding {msg.encoding!r} is not supported, expected 'rgb8'")
    if msg.height != expected_size or msg.width != expected_size:
        raise InputError(f"image is {msg.width}x{msg.height} px, expected {expected_size}x{expected_size}")
    if msg.step != msg.width * 3 or len(msg.data) != msg.height * msg.step:
        raise InputError(f"image data is {len(msg.data)} bytes with row step {msg.step}, expected "
                         f"{msg.height * msg.width * 3} bytes with row step {msg.width * 3}")
    return np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.width, 3)


class AgentNode(Node):
    """ROS adapter of one :class:`FlyingCamera`."""

    def __init__(self) -> None:
        super().__init__("agent")
        self.agent_id = ros_io.agent_id_from_namespace(self.get_namespace())
        self.scenario = ros_io.declare_scenario(self)
        self.config = agent_config(self.scenario)
        self.loss = message_loss(self.scenario, self.agent_id)
        if self.agent_id > self.scenario.n_cameras:
            raise ValueError(f"agent id {self.agent_id} is outside 1..n_cameras={self.scenario.n_cameras}")
        self.neighbour_ids = ring_neighbours(self.scenario.n_cameras, self.agent_id, self.scenario.neighbours)
        self.mounting: np.ndarray | None = None  # R_c, from camera/mounting (rigid mount: once)
        # a stabilised mount reports R_bc(k) every step: one more per-step sensor
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        self.sensor_kinds: tuple[str, ...] = ("image", "odom", "neighbours") + (("mount",) if self.stabilised else ())
        self.camera: FlyingCamera | None = None  # built at the first step with all sensors (join)
        self.step = 0  # the step in progress
        self.predicted_result: PredictResult | None = None
        self.consensus_velocity: np.ndarray | None = None
        self.sensors: dict[str, dict[int, Any]] = {kind: {} for kind in self.sensor_kinds}
        # shares[kind][step][j]: v_j, or None when fault injection lost it (counts as not received)
        self.shares: dict[int, dict[int, dict[int, np.ndarray | None]]] = {
            VelocityShare.PREDICTED: {}, VelocityShare.CONSENSUS: {},
        }
        self.rejected = 0
        self.silent: set[int] = set()  # neighbours that missed share_timeout; not waited for until heard again
        self.waiting_since = time.monotonic()
        self.ready_sent = False
        self.last_wait_log = time.monotonic()

        stream = ros_io.STREAM_QOS
        if self.scenario.camera_mode == "rendered":
            self.create_subscription(Image, ros_io.IMAGE, self._on_image, stream)
        else:
            self.create_subscription(Detection, ros_io.PROJECTION, self._on_projection, stream)
        self.create_subscription(CameraInfo, ros_io.CAMERA_INFO, self._on_camera_info, stream)
        self.create_subscription(TransformStamped, ros_io.MOUNTING, self._on_mounting, ros_io.LATCHED_QOS)
        self.create_subscription(Odometry, ros_io.ODOM, self._on_odom, stream)
        self.create_subscription(NeighbourReadings, ros_io.NEIGHBOURS, self._on_neighbours, stream)
        for j in self.neighbour_ids:
            self.create_subscription(VelocityShare, drone_topic(j, ros_io.PREDICTED), self._share_handler(j), stream)
            self.create_subscription(VelocityShare, drone_topic(j, ros_io.CONSENSUS), self._share_handler(j), stream)
        self.pub_predicted = self.create_publisher(VelocityShare, ros_io.PREDICTED, stream)
        self.pub_consensus = self.create_publisher(VelocityShare, ros_io.CONSENSUS, stream)
        self.pub_detection = self.create_publisher(Detection, ros_io.DETECTION, stream)
        self.pub_goal = self.create_publisher(Goal, ros_io.GOAL, stream)
        self.pub_ready = self.create_publisher(StepAck, ros_io.READY_TOPIC, ros_io.LATCHED_QOS)
        self.ready_timer = ros_io.wall_timer(self, READY_POLL_S, self._check_ready)
        self.silence_timer = ros_io.wall_timer(self, SILENCE_POLL_S, self._check_silence)
        self.get_logger().info(
            f"flying camera {self.agent_id} of {self.scenario.n_cameras}, neighbours {self.neighbour_ids}, "
            f"camera {self.scenario.camera_mode}, heading {self.scenario.heading_mode}, "
            f"{'lockstep' if self.scenario.lockstep else 'free-running'}"
        )

    # ------------------------------------------------------------------ readiness
    def _missing_for_ready(self) -> list[str]:
        """What the ready handshake still waits for (empty when ready)."""
        missing = [] if self.mounting is not None or self.stabilised else ["camera mounting"]
        own_inputs = [ros_io.IMAGE if self.scenario.camera_mode == "rendered" else ros_io.PROJECTION,
                      ros_io.ODOM, ros_io.NEIGHBOURS] + ([ros_io.MOUNTING] if self.stabilised else [])
        namespace = self.get_namespace()
        missing += [f"publisher of {namespace}/{t}" for t in own_inputs
                    if self.count_publishers(f"{namespace}/{t}") < 1]
        for j in self.neighbour_ids:
            for suffix in (ros_io.PREDICTED, ros_io.CONSENSUS):
                if self.count_publishers(drone_topic(j, suffix)) < 1:
                    missing.append(f"publisher of {drone_topic(j, suffix)}")
        needed = len(self.neighbour_ids)
        for pub in (self.pub_predicted, self.pub_consensus):
            if pub.get_subscription_count() < needed:
                missing.append(f"{needed} neighbour subscribers of {pub.topic_name}")
        return missing

    def _check_ready(self) -> None:
        """Send the ready handshake once every input has a publisher and both neighbours listen to us."""
        if self.ready_sent:
            return
        missing = self._missing_for_ready()
        if missing:
            now = time.monotonic()
            if now - self.last_wait_log > WAIT_LOG_PERIOD_S:
                self.last_wait_log = now
                self.get_logger().info(f"waiting for {', '.join(missing)}")
            return
        self.pub_ready.publish(StepAck(node=f"fc{self.agent_id}", step=0, message_count=0))
        self.ready_sent = True
        self.ready_timer.cancel()
        self.get_logger().info("all inputs matched: ready")

    # ------------------------------------------------------------------ inputs
    def _reject(self, what: str, err: Exception) -> None:
        self.rejected += 1
        self.get_logger().error(f"rejected {what}: {err}")

    def _check_step(self, step: int, what: str, *, sensor: bool = True) -> bool:
        """True when ``step`` may be buffered; logs and counts stale or future messages."""
        if self.camera is None:
            # not joined yet: the first complete sensor step will be the start; shares are judged
            # against the newest sensor step seen (the world publishes sensors before any share)
            if sensor:
                return True
            newest = max((s for buffer in self.sensors.values() for s in buffer), default=0)
            if step > newest + MAX_STEPS_AHEAD:
                self._reject(what, InputError(f"step {step} is from the future (newest sensor step {newest})"))
                return False
            return True
        if step < self.step:
            if self.scenario.lockstep:
                self._reject(what, InputError(f"stale step {step}, working on step {self.step}"))
            return False
        if step > self.step + MAX_STEPS_AHEAD:
            if sensor:
                # the world owns time: its sensors far ahead mean this agent fell behind (e.g. it was
                # restarted and missed shares while it was matched): join again at the world's step
                self.get_logger().warning(f"behind the world (sensors of step {step}, working on step "
                                          f"{self.step}): joining again")
                self.camera = None
                self.predicted_result = None
                self.consensus_velocity = None
                for buffer in self.sensors.values():
                    buffer.clear()
                return True
            self._reject(what, InputError(f"step {step} is from the future (working on step {self.step})"))
            return False
        return True

    def _on_mounting(self, msg: TransformStamped) -> None:
        if self.stabilised:
            step = ros_io.step_of_stamp(msg.header.stamp, self.config.control_period)
            what = f"camera mounting of step {step}"
            if not self._check_step(step, what):
                return
        elif self.mounting is not None:
            return
        else:
            what = "camera mounting"
        try:
            q = ros_io.finite_vector(msg.transform.rotation, what, "xyzw")
            mounting = quat_to_matrix(q)
        except ValueError as err:
            self._reject(what, err)
            return
        if self.stabilised:
            self._buffer("mount", step, mounting)
            return
        self.mounting = mounting
        self._advance()

    def _join(self) -> bool:
        """Build the agent core at the first step with every sensor: step 0, or later for an agent
        (re)started in a run in progress (it then starts from its odometry velocity)."""
        if self.mounting is None and not self.stabilised:
            return False
        complete = set.intersection(*(set(self.sensors[kind]) for kind in self.sensor_kinds))
        if not complete:
            return False
        first = min(complete)
        start_velocity = None if first == 0 else self.sensors["odom"][first][2]
        mounting = self.sensors["mount"][first] if self.stabilised else self.mounting
        assert mounting is not None
        self.camera = FlyingCamera(self.config, self.agent_id, self.neighbour_ids, mounting, self.scenario.seed,
                                   start_step=first, start_velocity=start_velocity)
        for buffer in self.sensors.values():
            for old in [s for s in buffer if s < first]:
                del buffer[old]
        self.step = first
        if first > 0:
            self.get_logger().info(f"joined the run at step {first}")
        return True

    def _on_camera_info(self, msg: CameraInfo) -> None:
        if msg.width != self.config.image_size or msg.height != self.config.image_size:
            self._reject("camera info", InputError(
                f"camera is {msg.width}x{msg.height} px, the scenario says image_size={self.config.image_size}"))

    def _on_image(self, msg: Image) -> None:
        step = ros_io.step_of_stamp(msg.header.stamp, self.config.control_period)
        if not self._check_step(step, f"image of step {step}"):
            return
        try:
            image = image_to_array(msg, self.config.image_size)
        except InputError as err:
            self._reject(f"image of step {step}", err)
            return
        self._buffer("image", step, TargetDetection.not_detected() if self.loss.drops_image(step) else image)

    def _on_projection(self, msg: Detection) -> None:
        if not self._check_step(msg.step, f"projection of step {msg.step}"):
            return
        if msg.status == Detection.DETECTED:
            try:
                u, v = ros_io.finite_vector(msg, "projection", "uv")
            except InputError as err:
                self._reject(f"projection of step {msg.step}", err)
                return
            detection = TargetDetection.from_projection(u, v, pixel_count=max(1, int(msg.pixel_count)),
                                                        image_size=self.config.image_size)
        else:
            detection = TargetDetection.not_detected()
        if self.loss.drops_image(msg.step):
            detection = TargetDetection.not_detected()
        self._buffer("image", msg.step, detection)

    def _on_odom(self, msg: Odometry) -> None:
        step = ros_io.step_of_stamp(msg.header.stamp, self.config.control_period)
        if not self._check_step(step, f"odometry of step {step}"):
            return
        try:
            position = ros_io.finite_vector(msg.pose.pose.position, "odometry position")
            attitude = ros_io.finite_vector(msg.pose.pose.orientation, "odometry orientation", "xyzw")
            velocity_body = ros_io.finite_vector(msg.twist.twist.linear, "odometry velocity")
            velocity = quat_to_matrix(attitude) @ velocity_body  # twist is in the body frame (REP-105)
        except ValueError as err:
            self._reject(f"odometry of step {step}", err)
            return
        self._buffer("odom", step, (position, attitude, velocity))

    def _on_neighbours(self, msg: NeighbourReadings) -> None:
        what = f"neighbour readings of step {msg.step}"
        if not self._check_step(msg.step, what):
            return
        try:
            if msg.agent_id != self.agent_id:
                raise InputError(f"readings are of drone {msg.agent_id}, this is drone {self.agent_id}")
            if len(msg.neighbour_ids) != len(msg.relative_positions):
                raise InputError(f"{len(msg.neighbour_ids)} ids but {len(msg.relative_positions)} positions")
            readings = {}
            for j, vec in zip(msg.neighbour_ids, msg.relative_positions, strict=True):
                if int(j) not in self.neighbour_ids:
                    raise InputError(f"drone {j} is not a neighbour of drone {self.agent_id}")
                readings[int(j)] = ros_io.finite_vector(vec, f"relative position of drone {j}")
        except InputError as err:
            self._reject(what, err)
            return
        self._buffer("neighbours", msg.step, readings)

    def _share_handler(self, neighbour: int) -> Callable[[VelocityShare], None]:
        def handler(msg: VelocityShare) -> None:
            what = f"velocity share of drone {msg.agent_id} step {msg.step}"
            if msg.agent_id != neighbour:
                self._reject(what, InputError(f"sent on drone {neighbour}'s topic by drone {msg.agent_id}"))
                return
            if msg.kind not in self.shares:
                self._reject(what, InputError(f"unknown kind {msg.kind}"))
                return
            if not self._check_step(msg.step, what, sensor=False):
                return
            try:
                velocity = ros_io.finite_vector(msg.velocity, what)
            except InputError as err:
                self._reject(what, err)
                return
            if neighbour in self.silent:
                self.silent.discard(neighbour)
                self.get_logger().info(f"drone {neighbour} is heard again (step {msg.step})")
            lost = self.loss.drops_share(msg.step, neighbour, msg.kind)
            self.shares[msg.kind].setdefault(msg.step, {})[neighbour] = None if lost else velocity
            self._advance()
        return handler

    def _buffer(self, kind: str, step: int, value: Any) -> None:
        if not self.scenario.lockstep and self.camera is not None and step > self.step:
            self._finish_late_step(step)
        self.sensors[kind][step] = value
        self._advance()

    # ------------------------------------------------------------------ the three rounds
    def _ordered(self, kind: int) -> dict[int, np.ndarray]:
        """Neighbour values of the step in progress, in neighbour order (fixes the float sum order)."""
        got = self.shares[kind].get(self.step, {})
        return {j: value for j in self.neighbour_ids if (value := got.get(j)) is not None}

    def _shares_complete(self, kind: int) -> bool:
        """Every neighbour that is not silent has sent its share of the step in progress (or it was lost)."""
        got = self.shares[kind].get(self.step, {})
        return all(j in got for j in self.neighbour_ids if j not in self.silent)

    def _advance(self) -> None:
        """Run every round whose inputs are complete (possibly several steps)."""
        if self.camera is None and not self._join():
            return
        while self.camera is not None:
            k = self.step
            if self.predicted_result is None:
                if not all(k in self.sensors[kind] for kind in self.sensor_kinds):
                    return
                self._round_predict()
                self.waiting_since = time.monotonic()
                continue
            if self.consensus_velocity is None:
                if not self._shares_complete(VelocityShare.PREDICTED):
                    return
                self._round_consensus()
                self.waiting_since = time.monotonic()
                continue
            if not self._shares_complete(VelocityShare.CONSENSUS):
                return
            self._round_decide()

    def _check_silence(self) -> None:
        """A neighbour whose share is late by share_timeout is silent: go on without it (it may come back)."""
        if self.camera is None or self.predicted_result is None:
            return
        if time.monotonic() - self.waiting_since < self.scenario.share_timeout:
            return
        kind = VelocityShare.PREDICTED if self.consensus_velocity is None else VelocityShare.CONSENSUS
        got = self.shares[kind].get(self.step, {})
        late = [j for j in self.neighbour_ids if j not in got and j not in self.silent]
        if not late:
            return
        self.silent.update(late)
        what = "predicted" if kind == VelocityShare.PREDICTED else "consensus"
        alone = self.silent >= set(self.neighbour_ids)
        self.get_logger().warning(
            f"step {self.step}: no {what} velocity from drones {late} for {self.scenario.share_timeout:.1f} s: "
            f"going on without them{' (no neighbour left: own prediction, candidate goal)' if alone else ''}"
        )
        self._advance()

    def _finish_late_step(self, newest: int) -> None:
        """Free-running: sensors of a newer step arrived; finish the current one with what we have."""
        while self.step < newest and self.camera is not None:
            if self.predicted_result is None:
                if not all(self.step in self.sensors[kind] for kind in self.sensor_kinds):
                    self._drop_step()  # never got this step's sensors: skip it
                    continue
                self._round_predict()
            if self.consensus_velocity is None:
                self._round_consensus()
            self._round_decide()

    def _drop_step(self) -> None:
        for buffer in self.sensors.values():
            buffer.pop(self.step, None)
        self.step += 1

    def _header(self, frame: str) -> Header:
        return Header(stamp=ros_io.stamp_of_step(self.step, self.config.control_period), frame_id=frame)

    def _round_predict(self) -> None:
        assert self.camera is not None
        k = self.step
        _, attitude, _ = self.sensors["odom"][k]
        observed = self.sensors["image"][k]
        mounting = self.sensors["mount"][k] if self.stabilised else None
        if isinstance(observed, TargetDetection):
            result = self.camera.predict(k, attitude_xyzw=attitude, detection=observed, camera_mounting=mounting)
        else:
            result = self.camera.predict(k, attitude_xyzw=attitude, image=observed, camera_mounting=mounting)
        self.predicted_result = result
        self._publish_share(self.pub_predicted, VelocityShare.PREDICTED, result.predicted_velocity)

    def _round_consensus(self) -> None:
        assert self.camera is not None
        self.consensus_velocity = self.camera.consensus(self.step, self._ordered(VelocityShare.PREDICTED))
        self._publish_share(self.pub_consensus, VelocityShare.CONSENSUS, self.consensus_velocity)

    def _round_decide(self) -> None:
        assert self.camera is not None and self.predicted_result is not None
        k = self.step
        position, _, _ = self.sensors["odom"][k]
        readings = self.sensors["neighbours"][k]
        goal = self.camera.decide(
            k, position_odom=position,
            relative_positions={j: readings[j] for j in self.neighbour_ids if j in readings},
            consensus=self._ordered(VelocityShare.CONSENSUS),
        )
        self._publish_detection(self.predicted_result)
        self._publish_goal(goal)
        for buffer in self.sensors.values():
            buffer.pop(k, None)
        for shares in self.shares.values():
            for old in [s for s in shares if s <= k]:
                del shares[old]
        self.predicted_result = None
        self.consensus_velocity = None
        self.step = k + 1

    # ------------------------------------------------------------------ outputs
    def _publish_share(self, publisher: Any, kind: int, velocity: np.ndarray) -> None:
        msg = VelocityShare(header=self._header("enu"), agent_id=self.agent_id, step=self.step, kind=kind,
                            velocity=ros_io.vector3_msg(velocity))
        publisher.publish(msg)

    def _publish_detection(self, result: PredictResult) -> None:
        status = {DetectionStatus.DETECTED: Detection.DETECTED, DetectionStatus.NOT_VISIBLE: Detection.NOT_VISIBLE,
                  DetectionStatus.DROPPED: Detection.DROPPED}[result.status]
        msg = Detection(header=self._header(f"fc{self.agent_id}/camera_optical"), agent_id=self.agent_id,
                        step=self.step, status=status, u=float(result.u), v=float(result.v),
                        pixel_count=int(result.pixel_count))
        self.pub_detection.publish(msg)

    def _publish_goal(self, goal: GoalResult) -> None:
        msg = Goal(header=self._header(f"fc{self.agent_id}/odom"), agent_id=self.agent_id, step=self.step,
                   position=ros_io.point_msg(goal.position), heading=ros_io.vector3_msg(goal.heading),
                   feedforward_velocity=ros_io.vector3_msg(goal.feedforward_velocity), branch=int(goal.branch))
        self.pub_goal.publish(msg)


def main(args: list[str] | None = None) -> int:
    """Entry point ``agent`` (console script) and ``python -m flycam_agent.node``."""
    rclpy.init(args=args)
    node: AgentNode | None = None
    try:
        node = AgentNode()
        ros_io.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as err:  # ScenarioError, bad namespace: one line, no traceback
        print(f"flycam agent: error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
