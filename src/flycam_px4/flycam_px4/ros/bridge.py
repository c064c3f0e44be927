"""``flycam-px4-bridge``: the drone side of the flycam contract on top of one PX4 vehicle (one process each).

Run on the drone's companion computer (in SITL: beside ``px4 -i <i>``), in the drone's namespace
``/fc<i>``. It touches nothing of the agent: the agent talks to it through the topic contract
(docs/INTERFACES.md) as it talks to the simulated world.

- ``fc<i>/odom`` (nav_msgs/Odometry, ENU/FLU, origin at the take-off point): the latest PX4
  ``VehicleOdometry`` (NED/FRD) converted (:mod:`flycam_px4.core.frames`), one per mission-clock step,
  stamped with that step's time.
- ``fc<i>/camera/mounting``: what a gimbal driver of an ideal gimbal in the scenario's mount mode would
  report (SIH has no gimbal), from the same odometry attitude: every step for a stabilised mount,
  once (latched) for a rigid camera.
- ``fc<i>/goal`` -> PX4 ``TrajectorySetpoint`` (position, velocity feed-forward, yaw; NED), with
  ``OffboardControlMode`` streamed at ``stream_rate`` whatever the agent does; a goal that is not
  renewed is moved on along its feed-forward velocity for 0.5 s, then held
  (:mod:`flycam_px4.core.setpoints`), within a geofence.
- the mission (:mod:`flycam_px4.core.mission`): arm, offboard, climb to the hover point (the take-off
  point of Eq. 11, less the rolling start's run-in), ``/flycam/ready`` (``fc<i>/px4_bridge``) only when
  there; on the world's ``/flycam/start`` the run-in, so as to pass the take-off point at step 0 at the
  start velocity; position hold when the agent is silent for
  the scenario's ``step_timeout``; land at the end of the run, on Ctrl-C / SIGTERM and on
  ``/flycam/land``; a vehicle that leaves offboard mode or reports a failsafe ends this drone's part.

The mission clock is ``/clock`` (the scene node's in SITL; a deployment's mission clock on real drones):
step k at ``t = k dk``, 0 at the start of the run.

    python -m flycam_px4.ros.bridge --ros-args --params-file scenario.yaml -r __ns:=/fc3 \\
        [-p px4_namespace:=/px4_{i} -p geofence_radius:=1000.0]
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from px4_msgs.msg import (
    OffboardControlMode,
    TrajectorySetpoint,
    VehicleCommand,
    VehicleCommandAck,
    VehicleLandDetected,
    VehicleOdometry,
    VehicleStatus,
)
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty

from flycam_agent.common import contract
from flycam_agent.common.contract import STABILISED_MOUNTS, agent_id_from_namespace, drone_topic, step_of_ns
from flycam_agent.common.geometry import quat_to_matrix
from flycam_agent.common.scenario import ScenarioError
from flycam_agent.ros import cdr, ros_io
from flycam_msgs.msg import Goal, StepAck
from flycam_px4.core.frames import FrameError, Px4Odometry, enu_to_ned, odometry_from_px4
from flycam_px4.core.mission import Mission, MissionConfig, Phase
from flycam_px4.core.plan import drone_plans, run_in
from flycam_px4.core.px4_cdr import decode_vehicle_odometry
from flycam_px4.core.topics import BRIDGE_NODE, DEFAULT_PX4_NAMESPACE, bridge_ready_name, find_topic, px4_namespace
from flycam_px4.ros import px4_io
from flycam_world.core.trajectories import run_length
from flycam_world.ros.node import START_TOPIC, decode_goal_message, encode_odometry

__all__ = ["LAND_TOPIC", "BridgeNode", "main"]

LAND_TOPIC = "/flycam/land"
"""std_msgs/Empty: every bridge that hears it lands its vehicle."""
DISCOVERY_POLL_S = 0.5
SAMPLE_TIMES_KEPT = 100
PLAUSIBLE_SAMPLE_AGE_S = 1.0
EXIT_LANDED = 0
EXIT_ENDED = 3
_NO_TRANSLATION = (0.0, 0.0, 0.0)
_PX4_OUT = ("vehicle_odometry", "vehicle_status", "vehicle_land_detected", "vehicle_command_ack")
_PX4_IN = ("trajectory_setpoint", "offboard_control_mode", "vehicle_command")


class BridgeNode(Node):
    """One vehicle's bridge (module docstring)."""

    def __init__(self) -> None:
        super().__init__(BRIDGE_NODE)
        self.scenario = ros_io.declare_scenario(self)
        self.agent_id = agent_id_from_namespace(self.get_namespace())
        i = self.agent_id

        def param(name: str, default: Any, description: str) -> Any:
            return self.declare_parameter(name, default, ParameterDescriptor(description=description)).value

        self.px4_ns = px4_namespace(str(param("px4_namespace", DEFAULT_PX4_NAMESPACE,
                                              "PX4 namespace of this drone ({i}: its id; SITL instance i)")), i)
        self.target_system = int(param("target_system", i + 1, "MAV_SYS_ID of the vehicle (PX4 SITL: instance + 1)"))
        stream_rate = float(param("stream_rate", 20.0, "[Hz] OffboardControlMode and setpoint stream (>= 10)"))
        if not 10.0 <= stream_rate <= 200.0:
            raise ValueError(f"stream_rate {stream_rate} Hz must be in [10, 200] (PX4 needs >= 2 Hz, offboard "
                             f"examples stream 10-50 Hz)")
        fence = float(param("geofence_radius", 1000.0, "[m] no setpoint further than this from the take-off point "
                                                       "horizontally (<= 0: no fence)"))
        acc_ff = bool(param("acceleration_feedforward", True, "send the goals' velocity rate of change as the "
                                                              "setpoints' acceleration"))
        plan = drone_plans(self.scenario)[i] if i <= self.scenario.n_cameras else None
        if plan is None:
            raise ValueError(f"drone {i} is not in a formation of n_cameras={self.scenario.n_cameras}")
        self.plan = plan
        rolling = run_in(self.scenario)
        self.mission = Mission(
            MissionConfig(altitude=self.scenario.altitude, takeoff_yaw=plan.takeoff_yaw_ned,
                          silence_timeout=self.scenario.step_timeout, geofence_radius=fence,
                          run_in_velocity=tuple(enu_to_ned(rolling.velocity_enu).tolist()),
                          run_in_acceleration=rolling.acceleration, acceleration_feedforward=acc_ff),
            control_period=self.scenario.control_period,
            last_step=run_length(self.scenario.trajectory, self.scenario.steps) - 1,
        )
        self.period_ns = contract.ns_of_step(1, self.scenario.control_period)
        self.stabilised = self.scenario.camera_mount in STABILISED_MOUNTS
        self.frames = (contract.odom_frame(i), contract.base_link_frame(i), contract.camera_optical_frame(i))

        # the contract side (flycam topics)
        self.pub_odom = self.create_publisher(Odometry, drone_topic(i, contract.ODOM), ros_io.STREAM_QOS)
        self.pub_mounting = self.create_publisher(TransformStamped, drone_topic(i, contract.MOUNTING),
                                                  ros_io.LATCHED_QOS)
        self.pub_ready = self.create_publisher(StepAck, contract.READY_TOPIC, ros_io.LATCHED_QOS)
        self.create_subscription(Goal, drone_topic(i, contract.GOAL), self._on_goal, ros_io.STREAM_QOS, raw=True)
        self.create_subscription(Clock, contract.CLOCK_TOPIC, self._on_clock, ros_io.STREAM_QOS, raw=True)
        self.create_subscription(Empty, LAND_TOPIC, self._on_land_topic, ros_io.STREAM_QOS)
        self.create_subscription(StepAck, START_TOPIC, self._on_start, ros_io.LATCHED_QOS, raw=True)

        # the PX4 side, once its topics are in the graph
        self.px4_pubs: dict[str, Any] = {}
        self.odometry_bytes: bytes | None = None
        self.odometry_arrival = 0.0
        self.odometry_sample: Px4Odometry | None = None
        self.sample_times: dict[int, float] = {}  # step -> when the odometry sent for it was valid [s, monotonic]
        self.warned_timesync = False
        self.bad_odometry = 0
        self.rejected = 0
        self.last_step_published = -1
        self.wait_started = time.monotonic()
        self.last_wait_log = 0.0
        self.discovery_timer = ros_io.wall_timer(self, DISCOVERY_POLL_S, self._discover)
        self.tick_timer = ros_io.wall_timer(self, 1.0 / stream_rate, self._tick)
        if not self.stabilised:
            self._publish_mounting(0, plan.mount.reading(np.eye(3)).mounting_quaternion)
        self.get_logger().info(
            f"bridge of drone {i} to PX4 {self.px4_ns or '(no namespace)'} (MAV_SYS_ID {self.target_system}): "
            f"take-off point {np.round(plan.start_world, 3).tolist()} m (world), yaw {plan.takeoff_yaw_ned:.3f} rad "
            f"(NED), mount {self.scenario.camera_mount}, geofence {fence:g} m")

    # ------------------------------------------------------------------ PX4 topics
    def _discover(self) -> None:
        names = [name for name, _types in self.get_topic_names_and_types()]
        found = {base: find_topic(names, self.px4_ns, f"out/{base}") for base in _PX4_OUT}
        found.update({base: find_topic(names, self.px4_ns, f"in/{base}") for base in _PX4_IN})
        missing = sorted(base for base, name in found.items() if name is None)
        if missing:
            now = time.monotonic()
            if now - self.last_wait_log > 10.0:
                self.last_wait_log = now
                self.get_logger().info(f"waiting for PX4 topics under {self.px4_ns}/fmu: {', '.join(missing)}")
            return
        self.discovery_timer.cancel()
        self._connect({base: name for base, name in found.items() if name is not None})

    def _connect(self, found: dict[str, str]) -> None:
        out_qos, in_qos = px4_io.PX4_OUT_QOS, px4_io.PX4_IN_QOS
        self.create_subscription(VehicleOdometry, found["vehicle_odometry"], self._on_odometry, out_qos, raw=True)
        self.create_subscription(VehicleStatus, found["vehicle_status"], self._on_status, out_qos)
        self.create_subscription(VehicleLandDetected, found["vehicle_land_detected"], self._on_land_detected, out_qos)
        self.create_subscription(VehicleCommandAck, found["vehicle_command_ack"], self._on_ack, out_qos)
        self.px4_pubs = {
            "setpoint": self.create_publisher(TrajectorySetpoint, found["trajectory_setpoint"], in_qos),
            "mode": self.create_publisher(OffboardControlMode, found["offboard_control_mode"], in_qos),
            "command": self.create_publisher(VehicleCommand, found["vehicle_command"], in_qos),
        }
        self.get_logger().info(f"PX4 topics found after {time.monotonic() - self.wait_started:.1f} s: "
                               f"{found['vehicle_status']}, {found['vehicle_odometry']}")

    def _on_odometry(self, data: bytes) -> None:
        """PX4 publishes odometry at up to 100 Hz: keep the bytes, decode the latest when it is needed."""
        self.odometry_bytes = data
        self.odometry_arrival = time.monotonic()

    def _fresh_odometry(self) -> None:
        """Hand the latest PX4 sample, if new, to the mission (and keep it for the next odometry message)."""
        data, self.odometry_bytes = self.odometry_bytes, None
        if data is None:
            return
        try:
            sample = decode_vehicle_odometry(data).checked()
        except FrameError as err:
            self.bad_odometry += 1
            if self.bad_odometry in (1, 10, 100) or self.bad_odometry % 1000 == 0:
                self.get_logger().warning(f"PX4 odometry not used ({self.bad_odometry} so far): {err}")
            return
        self.odometry_sample = sample
        rotation = sample.rotation_ned_frd()
        self.mission.on_odometry(sample.position_ned, sample.velocity_ned(),
                                 math.atan2(rotation[1, 0], rotation[0, 0]), self.odometry_arrival)

    def _on_status(self, msg: VehicleStatus) -> None:
        self.mission.on_status(px4_io.report_of_status(msg), time.monotonic())

    def _on_land_detected(self, msg: VehicleLandDetected) -> None:
        self.mission.on_land_detected(bool(msg.landed))

    def _on_ack(self, msg: VehicleCommandAck) -> None:
        if int(msg.result) != VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED and int(msg.result) != \
                VehicleCommandAck.VEHICLE_CMD_RESULT_IN_PROGRESS:
            self.get_logger().warning(f"PX4 did not accept command {int(msg.command)}: result {int(msg.result)}")

    # ------------------------------------------------------------------ the contract
    def _on_goal(self, data: bytes) -> None:
        try:
            sender, step, goal = decode_goal_message(data)
            if sender != self.agent_id:
                raise ros_io.InputError(f"sent by drone {sender} on drone {self.agent_id}'s goal topic")
        except ValueError as err:  # CdrError, InputError
            self.rejected += 1
            self.get_logger().error(f"rejected goal: {err}")
            return
        now = time.monotonic()
        sampled = self.sample_times.get(step)
        due = None if sampled is None else sampled + self.scenario.control_period
        if self.mission.on_goal(goal, step, now, due=due) and self.mission.phase is Phase.RUNNING:
            self._stream(self.mission.goal_setpoint(now))  # at once: the tick only refreshes it

    def _on_clock(self, data: bytes) -> None:
        try:
            stamp = cdr.stamp_ns(data, "clock")
        except cdr.CdrError as err:
            self.get_logger().error(f"rejected clock: {err}")
            return
        step = step_of_ns(stamp, self.scenario.control_period)
        self._fresh_odometry()
        self.mission.on_clock(step, time.monotonic())
        if self.mission.publishing and step > self.last_step_published and self.odometry_sample is not None:
            self._publish_step(step)

    def _publish_step(self, step: int) -> None:
        """Odometry (and a stabilised camera's mounting) of mission step ``step`` from the latest PX4 sample."""
        assert self.mission.origin_ned is not None and self.odometry_sample is not None
        stamp = step * self.period_ns
        odometry = odometry_from_px4(self.odometry_sample, self.mission.origin_ned)
        odom_frame, base_link, _optical = self.frames
        if self.stabilised:  # the gimbal's report of this step comes with (before) the odometry; from the attitude
            # rebuilt from the published quaternion, so that the agent's R_odom R_bc is the camera's R_wc exactly
            reading = self.plan.mount.reading(quat_to_matrix(odometry.orientation))
            self._publish_mounting(stamp, reading.mounting_quaternion)
        self.pub_odom.publish(encode_odometry(stamp, odom_frame, base_link, odometry))
        self.last_step_published = step
        self.sample_times[step] = self._sample_time(self.odometry_sample)
        for old in [k for k in self.sample_times if k < step - SAMPLE_TIMES_KEPT]:
            del self.sample_times[old]

    def _sample_time(self, sample: Px4Odometry) -> float:
        """When ``sample`` was valid, on this process's monotonic clock [s]: PX4's ``timestamp_sample`` (epoch
        us after the XRCE time sync); its arrival here when that is not plausible (no sync yet)."""
        now_mono, now_epoch = time.monotonic(), time.time()
        stamp = sample.timestamp_sample_us or sample.timestamp_us
        at = now_mono - (now_epoch - stamp / 1e6)
        if not now_mono - PLAUSIBLE_SAMPLE_AGE_S <= at <= now_mono + 0.01:
            if not self.warned_timesync:
                self.warned_timesync = True
                self.get_logger().warning(f"PX4 odometry stamps are {now_epoch - stamp / 1e6:+.3f} s off this "
                                          f"machine's clock (no time sync?): timing goals by arrival instead")
            return self.odometry_arrival
        return at

    def _publish_mounting(self, stamp: int, q_xyzw: np.ndarray) -> None:
        _odom, base_link, optical = self.frames
        self.pub_mounting.publish(cdr.encode_transform(stamp, base_link, optical, _NO_TRANSLATION, q_xyzw.tolist()))

    def _on_start(self, data: bytes) -> None:
        """The world's start announcement: step 0 at the wall time (epoch) of its stamp."""
        try:
            at_ns = cdr.stamp_ns(data, "start announcement")
        except cdr.CdrError as err:
            self.get_logger().error(f"rejected start announcement: {err}")
            return
        now = time.monotonic()
        self.mission.on_start(now + (at_ns / contract.NS_PER_S - time.time()), now)

    def _on_land_topic(self, _msg: Empty) -> None:
        self.mission.request_land(f"land requested on {LAND_TOPIC}", time.monotonic())

    # ------------------------------------------------------------------ the stream
    def _tick(self) -> None:
        if not self.px4_pubs:
            return
        self._fresh_odometry()
        out = self.mission.tick(time.monotonic())
        for level, line in out.logs:
            ros_io.log(self, level, line)
        for command in out.commands:
            self.px4_pubs["command"].publish(px4_io.command_msg(command, self.target_system))
        if out.setpoint is not None:
            self._stream(out.setpoint)
        if out.became_ready:
            self.pub_ready.publish(StepAck(node=bridge_ready_name(self.agent_id), step=0, message_count=0))

    def _stream(self, setpoint: Any) -> None:
        self.px4_pubs["mode"].publish(px4_io.offboard_mode_msg())
        self.px4_pubs["setpoint"].publish(px4_io.setpoint_msg(setpoint))

    def stop(self, reason: str) -> None:
        """Land and end (a signal): the node keeps spinning until the vehicle is down."""
        self.mission.request_land(reason, time.monotonic())

    def summary(self) -> str:
        return (f"bridge of drone {self.agent_id}: {self.mission.phase.value}"
                f"{' (' + self.mission.end_reason + ')' if self.mission.end_reason else ''}; "
                f"{self.mission.late_summary()}; {self.rejected} rejected goals, {self.bad_odometry} unusable PX4 "
                f"odometry samples")


def _install_signals(on_signal: Callable[[str], None]) -> None:
    def handler(signum: int, _frame: FrameType | None) -> None:
        on_signal(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def main(args: list[str] | None = None) -> int:
    """Entry point ``flycam-px4-bridge``: runs until the vehicle has landed (0) or its part ended (3).

    SIGINT / SIGTERM land the vehicle first (the process exits once it is down, or after the land
    timeout); a second signal exits at once.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: BridgeNode | None = None
    signals: list[str] = []
    code = EXIT_LANDED

    def on_signal(name: str) -> None:
        signals.append(name)
        if node is not None and len(signals) == 1:
            node.stop(f"{name}")
        elif len(signals) > 1:
            raise KeyboardInterrupt

    _install_signals(on_signal)
    try:
        node = BridgeNode()
        bridge = node
        ros_io.spin(node, until=lambda: bridge.mission.done or (bool(signals) and not bridge.px4_pubs))
        code = EXIT_ENDED if node.mission.phase is Phase.ENDED else EXIT_LANDED
        node.get_logger().info(node.summary())
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except (ScenarioError, ValueError) as err:
        print(f"flycam-px4-bridge: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
