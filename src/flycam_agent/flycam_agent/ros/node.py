"""The flying camera node: one process per drone, a thin adapter over :class:`FlyingCamera`.

Start one per drone, identity from the namespace::

    ros2-less:  python -m flycam_agent.ros.node --ros-args -r __ns:=/fc3 --params-file scenario.yaml \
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

When the rounds run (join, silence, stale and future steps, free-running catch-up, fault
injection) is decided by the pure :class:`~flycam_agent.core.scheduler.AgentScheduler`, the same one
the single-process reference loop drives; this node converts messages and publishes its outputs.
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
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from flycam_agent.common import contract
from flycam_agent.common.contract import (
    STABILISED_MOUNTS,
    DetectionStatus,
    ShareKind,
    drone_topic,
    ns_of_step,
    ring_neighbours,
    step_of_ns,
)
from flycam_agent.common.geometry import quat_to_matrix
from flycam_agent.common.wait_clock import logged_wait_clock
from flycam_agent.core.agent import GoalResult, PredictResult
from flycam_agent.core.config import agent_config, message_loss
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.scheduler import AgentScheduler, ShareOut
from flycam_agent.ros import cdr, ros_io
from flycam_agent.ros.ros_io import InputError
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, VelocityShare

__all__ = ["AgentNode", "image_to_array", "main"]

_SHARE_KINDS = frozenset(int(kind) for kind in ShareKind)
READY_POLL_S = 0.02
WAIT_LOG_PERIOD_S = 5.0
SILENCE_POLL_S = 0.05


def image_to_array(msg: Image | cdr.ImageFields, expected_size: int) -> np.ndarray:
    """RGB uint8 (H, W, 3) view of a ``sensor_msgs/Image`` (message or decoded fields); :class:`InputError` unless
    rgb8 of the expected size."""
    if msg.encoding != "rgb8":
        raise InputError(f"image encoding {msg.encoding!r} is not supported, expected 'rgb8'")
    if msg.height != expected_size or msg.width != expected_size:
        raise InputError(f"image is {msg.width}x{msg.height} px, expected {expected_size}x{expected_size}")
    if msg.step != msg.width * 3 or len(msg.data) != msg.height * msg.step:
        raise InputError(f"image data is {len(msg.data)} bytes with row step {msg.step}, expected "
                         f"{msg.height * msg.width * 3} bytes with row step {msg.width * 3}")
    # a read-only view of the bytes the decoder (or rclpy's array) already holds: no second copy
    return np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.width, 3)


class AgentNode(Node):
    """ROS adapter of one :class:`AgentScheduler` (and so of one :class:`FlyingCamera`)."""

    def __init__(self) -> None:
        super().__init__(contract.AGENT_NODE)
        self.agent_id = contract.agent_id_from_namespace(self.get_namespace())
        self.scenario = ros_io.declare_scenario(self)
        self.config = agent_config(self.scenario)
        if self.agent_id > self.scenario.n_cameras:
            raise ValueError(f"agent id {self.agent_id} is outside 1..n_cameras={self.scenario.n_cameras}")
        self.neighbour_ids = ring_neighbours(self.scenario.n_cameras, self.agent_id, self.scenario.neighbours)
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        self.scheduler = AgentScheduler(
            self.config, self.agent_id, self.neighbour_ids, self.scenario.seed, stabilised=self.stabilised,
            lockstep=self.scenario.lockstep, share_timeout=self.scenario.share_timeout,
            loss=message_loss(self.scenario, self.agent_id), log=self._log,
            clock=logged_wait_clock(self._log),  # a stall of this process or the machine is not silence
        )
        self.ready_sent = False
        self.last_wait_log = time.monotonic()
        wait_for_recorder = bool(self.declare_parameter(
            "wait_for_recorder", True,
            ParameterDescriptor(description="ready only once the recorder reads every output too (false: a run "
                                            "without a recorder)"),
        ).value)
        self.output_readers = contract.agent_output_readers(len(self.neighbour_ids), recorder=wait_for_recorder)

        self.period = self.config.control_period
        self.optical_frame = contract.camera_optical_frame(self.agent_id)
        self.odom_frame = contract.odom_frame(self.agent_id)
        # every per-step input is taken as CDR bytes (raw=True) and decoded by hand (flycam_agent.ros.cdr):
        # no message objects on the way in or out (docs/PERFORMANCE.md, section 8)
        stream = ros_io.STREAM_QOS
        # the per-step inputs, whose publishers the ready handshake waits for (matched by the reader itself)
        self.step_inputs: list[Any] = []
        if self.scenario.camera_mode == "rendered":
            self.step_inputs.append(self.create_subscription(Image, contract.IMAGE, self._on_image, stream, raw=True))
        else:
            self.step_inputs.append(self.create_subscription(Detection, contract.PROJECTION, self._on_projection,
                                                             stream, raw=True))
        self.create_subscription(CameraInfo, contract.CAMERA_INFO, self._on_camera_info, ros_io.CAMERA_INFO_QOS)
        mounting = self.create_subscription(TransformStamped, contract.MOUNTING, self._on_mounting, ros_io.LATCHED_QOS,
                                            raw=True)
        self.step_inputs += [mounting] if self.stabilised else []
        self.step_inputs.append(self.create_subscription(Odometry, contract.ODOM, self._on_odom, stream, raw=True))
        self.step_inputs.append(self.create_subscription(NeighbourReadings, contract.NEIGHBOURS, self._on_neighbours,
                                                         stream, raw=True))
        for j in self.neighbour_ids:
            for suffix in (contract.PREDICTED, contract.CONSENSUS):
                self.step_inputs.append(self.create_subscription(VelocityShare, drone_topic(j, suffix),
                                                                 self._share_handler(j), stream, raw=True))
        self.pub_predicted = self.create_publisher(VelocityShare, contract.PREDICTED, stream)
        self.pub_consensus = self.create_publisher(VelocityShare, contract.CONSENSUS, stream)
        self.pub_detection = self.create_publisher(Detection, contract.DETECTION, stream)
        self.pub_goal = self.create_publisher(Goal, contract.GOAL, stream)
        self.pub_ready = self.create_publisher(StepAck, contract.READY_TOPIC, ros_io.LATCHED_QOS)
        self.ready_timer = ros_io.wall_timer(self, READY_POLL_S, self._check_ready)
        self.silence_timer = ros_io.wall_timer(self, SILENCE_POLL_S, self._check_silence)
        self.get_logger().info(
            f"flying camera {self.agent_id} of {self.scenario.n_cameras}, neighbours {self.neighbour_ids}, "
            f"camera {self.scenario.camera_mode}, mount {self.scenario.camera_mount}, heading "
            f"{self.scenario.heading_mode}, {'lockstep' if self.scenario.lockstep else 'free-running'}"
        )

    @property
    def rejected(self) -> int:
        """Inputs rejected so far (bad values, wrong sender, stale or future steps)."""
        return self.scheduler.rejected

    def _log(self, level: str, message: str) -> None:
        ros_io.log(self, level, message)

    # ------------------------------------------------------------------ readiness
    def _missing_for_ready(self) -> list[str]:
        """What the ready handshake still waits for (empty when ready)."""
        missing = [] if self.scheduler.mounting is not None or self.stabilised else ["camera mounting"]
        # each input's publisher matched by our reader (a reader drops what an unmatched writer sends)
        missing += [f"publisher of {sub.topic_name}" for sub in self.step_inputs if sub.get_publisher_count() < 1]
        # every reader the contract names (neighbours, world, recorder) and every one the graph lists, matched by
        # our own writer: a reader not matched yet, or not even listed yet, would miss this step's outputs
        for suffix, pub in ((contract.PREDICTED, self.pub_predicted), (contract.CONSENSUS, self.pub_consensus),
                            (contract.DETECTION, self.pub_detection), (contract.GOAL, self.pub_goal)):
            needed = max(self.output_readers[suffix], self.count_subscribers(pub.topic_name))
            if pub.get_subscription_count() < needed:
                missing.append(f"{needed} matched subscribers of {pub.topic_name}")
        return missing

    def _check_ready(self) -> None:
        """Send the ready handshake once every input has a publisher and every reader of our outputs listens."""
        if self.ready_sent:
            return
        missing = self._missing_for_ready()
        if missing:
            now = time.monotonic()
            if now - self.last_wait_log > WAIT_LOG_PERIOD_S:
                self.last_wait_log = now
                self.get_logger().info(f"waiting for {', '.join(missing)}")
            return
        self.pub_ready.publish(StepAck(node=contract.ready_name(self.agent_id), step=0, message_count=0))
        self.ready_sent = True
        self.ready_timer.cancel()
        self.get_logger().info("all inputs matched: ready")

    # ------------------------------------------------------------------ inputs: convert, hand over, publish
    def _flush(self) -> None:
        """Publish what the scheduler produced (shares, then detection and goal of each decided step)."""
        for output in self.scheduler.take_outputs():
            if isinstance(output, ShareOut):
                publisher = self.pub_predicted if output.kind == ShareKind.PREDICTED else self.pub_consensus
                self._publish_share(publisher, output)
            else:
                self._publish_detection(output.step, output.predicted)
                self._publish_goal(output.step, output.goal)

    def _on_mounting(self, data: bytes) -> None:
        what = "camera mounting"
        try:
            msg = cdr.decode_transform(data)
            step = step_of_ns(msg.stamp_ns, self.period)
            if self.stabilised:
                what = f"camera mounting of step {step}"
            mounting = quat_to_matrix(ros_io.finite_values(msg.rotation, what))
        except ValueError as err:  # CdrError, InputError
            self.scheduler.reject(what, str(err))
            return
        self.scheduler.on_mounting(step, mounting)
        self._flush()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        """Latched, once (and again on a change): the intrinsics must be those of the scenario."""
        if msg.width != self.config.image_size or msg.height != self.config.image_size:
            self.scheduler.reject("camera info", f"camera is {msg.width}x{msg.height} px, the scenario says "
                                                 f"image_size={self.config.image_size}")

    def _on_image(self, data: bytes) -> None:
        what = "image"
        try:
            msg = cdr.decode_image(data)
            step = step_of_ns(msg.stamp_ns, self.period)
            what = f"image of step {step}"
            image = image_to_array(msg, self.config.image_size)
        except ValueError as err:  # CdrError, InputError
            self.scheduler.reject(what, str(err))
            return
        self.scheduler.on_image(step, image)
        self._flush()

    def _on_projection(self, data: bytes) -> None:
        what = "projection"
        try:
            msg = cdr.decode_detection(data)
            what = f"projection of step {msg.step}"
            detection = TargetDetection.not_detected()
            if msg.status == DetectionStatus.DETECTED:
                u, v = ros_io.finite_values((msg.u, msg.v), "projection")
                detection = TargetDetection.from_projection(u, v, pixel_count=max(1, int(msg.pixel_count)),
                                                            image_size=self.config.image_size)
        except ValueError as err:  # CdrError, InputError
            self.scheduler.reject(what, str(err))
            return
        self.scheduler.on_image(int(msg.step), detection)
        self._flush()

    def _on_odom(self, data: bytes) -> None:
        what = "odometry"
        try:
            msg = cdr.decode_odometry(data)
            step = step_of_ns(msg.stamp_ns, self.period)
            what = f"odometry of step {step}"
            position = ros_io.finite_values(msg.position, "odometry position")
            attitude = ros_io.finite_values(msg.orientation, "odometry orientation")
            velocity_body = ros_io.finite_values(msg.linear, "odometry velocity")
            velocity = quat_to_matrix(attitude) @ velocity_body  # twist is in the body frame (REP-105)
        except ValueError as err:  # CdrError, InputError, a zero quaternion
            self.scheduler.reject(what, str(err))
            return
        self.scheduler.on_odometry(step, position, attitude, velocity)
        self._flush()

    def _on_neighbours(self, data: bytes) -> None:
        what = "neighbour readings"
        try:
            msg = cdr.decode_neighbours(data)
            what = f"neighbour readings of step {msg.step}"
            if msg.agent_id != self.agent_id:
                raise InputError(f"readings are of drone {msg.agent_id}, this is drone {self.agent_id}")
            if len(msg.neighbour_ids) != len(msg.relative_positions):
                raise InputError(f"{len(msg.neighbour_ids)} ids but {len(msg.relative_positions)} positions")
            readings = {}
            for j, vec in zip(msg.neighbour_ids, msg.relative_positions, strict=True):
                if j not in self.neighbour_ids:
                    raise InputError(f"drone {j} is not a neighbour of drone {self.agent_id}")
                readings[j] = ros_io.finite_values(vec, f"relative position of drone {j}")
        except ValueError as err:  # CdrError, InputError
            self.scheduler.reject(what, str(err))
            return
        self.scheduler.on_neighbours(msg.step, readings)
        self._flush()

    def _share_handler(self, neighbour: int) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            what = f"velocity share on drone {neighbour}'s topic"
            try:
                msg = cdr.decode_share(data)
                what = f"velocity share of drone {msg.agent_id} step {msg.step}"
                if msg.agent_id != neighbour:
                    raise InputError(f"sent on drone {neighbour}'s topic by drone {msg.agent_id}")
                if msg.kind not in _SHARE_KINDS:
                    raise InputError(f"unknown kind {msg.kind}")
                velocity = ros_io.finite_values(msg.velocity, what)
            except ValueError as err:  # CdrError, InputError
                self.scheduler.reject(what, str(err))
                return
            self.scheduler.on_share(ShareKind(msg.kind), neighbour, msg.step, velocity)
            self._flush()
        return handler

    def _check_silence(self) -> None:
        self.scheduler.check_silence()
        self._flush()

    # ------------------------------------------------------------------ outputs (CDR bytes, flycam_agent.ros.cdr)
    def _publish_share(self, publisher: Any, share: ShareOut) -> None:
        publisher.publish(cdr.encode_share(ns_of_step(share.step, self.period), contract.ENU_FRAME, self.agent_id,
                                           share.step, int(share.kind), share.velocity.tolist()))

    def _publish_detection(self, step: int, result: PredictResult) -> None:
        self.pub_detection.publish(cdr.encode_detection(
            ns_of_step(step, self.period), self.optical_frame, self.agent_id, step, int(result.status),
            float(result.u), float(result.v), int(result.pixel_count)))

    def _publish_goal(self, step: int, goal: GoalResult) -> None:
        self.pub_goal.publish(cdr.encode_goal(
            ns_of_step(step, self.period), self.odom_frame, self.agent_id, step, goal.position.tolist(),
            goal.heading.tolist(), goal.feedforward_velocity.tolist(), int(goal.branch)))


def main(args: list[str] | None = None) -> int:
    """Entry point ``agent`` (console script) and ``python -m flycam_agent.ros.node``."""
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
