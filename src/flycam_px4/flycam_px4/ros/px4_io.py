"""The PX4 edge: px4_msgs conversions and QoS (rclpy + px4_msgs).

Topic names: :mod:`flycam_px4.core.topics`. PX4's outputs are best-effort; its inputs are written best-effort and
transient-local, as PX4's own offboard example does. PX4 stamps are microseconds of the XRCE agent's
clock (epoch time after the client's time sync): :func:`px4_timestamp_us` stamps outgoing messages the
same way (never the mission clock, which starts at 0).
"""

from __future__ import annotations

import time

from px4_msgs.msg import OffboardControlMode, TrajectorySetpoint, VehicleCommand, VehicleStatus
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flycam_px4.core.mission import Command, VehicleReport
from flycam_px4.core.setpoints import Setpoint

__all__ = [
    "PX4_IN_QOS",
    "PX4_OUT_QOS",
    "command_msg",
    "offboard_mode_msg",
    "px4_timestamp_us",
    "report_of_status",
    "setpoint_msg",
]

PX4_OUT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)
"""Reading PX4's ``/fmu/out`` topics (best effort; volatile matches any writer durability)."""
PX4_IN_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
"""Writing PX4's ``/fmu/in`` topics (as PX4's offboard example does)."""


def px4_timestamp_us() -> int:
    """Now in PX4's time base for messages sent to it [us, epoch clock of this machine]."""
    return time.time_ns() // 1000


def report_of_status(msg: VehicleStatus) -> VehicleReport:
    """What the mission reads of a ``VehicleStatus``."""
    return VehicleReport(nav_state=int(msg.nav_state), arming_state=int(msg.arming_state),
                         failsafe=bool(msg.failsafe), preflight_checks_pass=bool(msg.pre_flight_checks_pass))


def offboard_mode_msg() -> OffboardControlMode:
    """``OffboardControlMode``: position control (the setpoint's velocity is the feed-forward)."""
    msg = OffboardControlMode()
    msg.timestamp = px4_timestamp_us()
    msg.position = True
    msg.velocity = False
    msg.acceleration = False
    msg.attitude = False
    msg.body_rate = False
    return msg


def setpoint_msg(setpoint: Setpoint) -> TrajectorySetpoint:
    """``TrajectorySetpoint`` of a setpoint (NED position, velocity and acceleration feed-forward, yaw; an
    acceleration of None is NaN: not given)."""
    msg = TrajectorySetpoint()
    msg.timestamp = px4_timestamp_us()
    msg.position = [float(v) for v in setpoint.position_ned]
    msg.velocity = [float(v) for v in setpoint.velocity_ned]
    nan = float("nan")
    msg.acceleration = [nan, nan, nan] if setpoint.acceleration_ned is None else \
        [float(v) for v in setpoint.acceleration_ned]
    msg.jerk = [nan, nan, nan]
    msg.yaw = float(setpoint.yaw)
    msg.yawspeed = nan
    return msg


def command_msg(command: Command, target_system: int) -> VehicleCommand:
    """``VehicleCommand`` for the vehicle whose ``MAV_SYS_ID`` is ``target_system`` (PX4 SITL: instance + 1)."""
    msg = VehicleCommand()
    msg.timestamp = px4_timestamp_us()
    msg.command = int(command.command)
    msg.param1 = float(command.param1)
    msg.param2 = float(command.param2)
    msg.target_system = int(target_system)
    msg.target_component = 1
    msg.source_system = 1
    msg.source_component = 1
    msg.from_external = True
    return msg
