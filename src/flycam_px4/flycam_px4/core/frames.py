"""PX4's frames and flycam's, and the conversions between them (pure numpy).

PX4 (``px4_msgs/VehicleOdometry``, ``TrajectorySetpoint``):

- local frame **NED**: x north, y east, z down; origin where the estimator started (on the ground,
  at the vehicle's power-on position);
- body frame **FRD**: x forward, y right, z down;
- attitude ``q`` = (w, x, y, z), Hamilton, the rotation from FRD body to NED (a vector in body axes
  times R gives it in NED axes); yaw [rad] is the heading of the body x axis from north, positive
  towards east (clockwise seen from above);
- angular velocity [rad/s] in body FRD axes; velocity in NED (``VELOCITY_FRAME_NED``) or body FRD.

flycam (SPEC 1, docs/INTERFACES.md):

- ``fc<i>/odom``: **ENU** axes (x east, y north, z up), origin at the drone's take-off point;
- body ``fc<i>/base_link``: **FLU** (x forward, y left, z up);
- quaternions (x, y, z, w), body to world; twist in the body frame (REP-105).

``ned_to_enu`` swaps x and y and negates z (the matrix is its own inverse, so the same function
maps ENU to NED); ``FRD -> FLU`` negates y and z. An attitude converts as
``R_enu_flu = M R_ned_frd D`` with M = NED<->ENU and D = FRD<->FLU; a yaw as
``psi_enu = pi/2 - psi_ned``. The take-off point is an NED position in the vehicle's local frame
(:func:`odometry_from_px4` subtracts it), chosen by the mission (:mod:`flycam_px4.core.mission`):
``A`` metres above where the vehicle stood at arming.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray, matrix_to_quat, quat_to_matrix
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.sensors import Odometry

__all__ = [
    "FRD_FLU",
    "NED_ENU",
    "POSE_FRAME_NED",
    "VELOCITY_FRAME_BODY_FRD",
    "VELOCITY_FRAME_NED",
    "FrameError",
    "Px4Odometry",
    "attitude_enu_flu",
    "attitude_ned_frd",
    "enu_to_ned",
    "frd_to_flu",
    "heading_of_yaw_ned",
    "ned_to_enu",
    "odometry_from_px4",
    "state_from_px4",
    "wrap_angle",
    "yaw_ned_of_heading",
]

NED_ENU: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""NED <-> ENU axes (symmetric and its own inverse)."""
FRD_FLU: FloatArray = np.diag([1.0, -1.0, -1.0])
"""FRD <-> FLU body axes (its own inverse)."""

POSE_FRAME_NED = 1
"""``VehicleOdometry.POSE_FRAME_NED``: position and attitude in the north-aligned local frame."""
VELOCITY_FRAME_NED = 1
"""``VehicleOdometry.VELOCITY_FRAME_NED``."""
VELOCITY_FRAME_BODY_FRD = 3
"""``VehicleOdometry.VELOCITY_FRAME_BODY_FRD``."""

_MIN_HEADING_NORM = 1e-9


class FrameError(ValueError):
    """A PX4 sample cannot be converted (NaN, a frame flycam does not take); one line."""


def ned_to_enu(vector: Sequence[float] | FloatArray) -> FloatArray:
    """A vector in NED axes [any unit] as ENU axes: (y, x, -z)."""
    v = np.asarray(vector, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def enu_to_ned(vector: Sequence[float] | FloatArray) -> FloatArray:
    """A vector in ENU axes as NED axes: (y, x, -z) (the same swap)."""
    return ned_to_enu(vector)


def frd_to_flu(vector: Sequence[float] | FloatArray) -> FloatArray:
    """A vector in FRD body axes as FLU body axes: (x, -y, -z) (and back)."""
    v = np.asarray(vector, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


def _rotation_of_wxyz(q_wxyz: Sequence[float] | FloatArray) -> FloatArray:
    w, x, y, z = (float(c) for c in q_wxyz)
    return quat_to_matrix((x, y, z, w))


def attitude_enu_flu(q_wxyz: Sequence[float] | FloatArray) -> FloatArray:
    """PX4 attitude ``q`` (w, x, y, z; FRD body to NED) as flycam's: quaternion (x, y, z, w), FLU body to
    ENU, w >= 0. Raises :class:`FrameError` for a NaN or zero quaternion."""
    try:
        rotation = _rotation_of_wxyz(q_wxyz)
    except ValueError as err:
        raise FrameError(f"attitude quaternion {tuple(float(c) for c in q_wxyz)} is not a rotation") from err
    return matrix_to_quat(NED_ENU @ rotation @ FRD_FLU)


def attitude_ned_frd(q_xyzw: Sequence[float] | FloatArray) -> FloatArray:
    """flycam attitude (x, y, z, w; FLU body to ENU) as PX4's ``q``: (w, x, y, z), FRD body to NED, w >= 0."""
    rotation = NED_ENU @ quat_to_matrix(np.asarray(q_xyzw, dtype=float)) @ FRD_FLU
    x, y, z, w = matrix_to_quat(rotation)
    return np.array([w, x, y, z])


def wrap_angle(angle: float) -> float:
    """``angle`` [rad] wrapped into [-pi, pi)."""
    return (float(angle) + math.pi) % (2.0 * math.pi) - math.pi


def yaw_ned_of_heading(heading_enu: Sequence[float] | FloatArray, fallback: float) -> float:
    """PX4 yaw [rad, from north towards east, in [-pi, pi)] of a desired body x axis ``heading_enu`` (ENU
    axes; only its horizontal part counts). ``fallback`` [rad] when the heading has no horizontal part
    (a zero heading keeps the current one, docs/INTERFACES.md)."""
    h = np.asarray(heading_enu, dtype=float)
    if not np.all(np.isfinite(h)) or math.hypot(h[0], h[1]) < _MIN_HEADING_NORM:
        return wrap_angle(fallback)
    return wrap_angle(math.pi / 2.0 - math.atan2(h[1], h[0]))


def heading_of_yaw_ned(yaw_ned: float) -> FloatArray:
    """Unit body x axis in ENU axes of a PX4 yaw [rad]."""
    yaw_enu = math.pi / 2.0 - float(yaw_ned)
    return np.array([math.cos(yaw_enu), math.sin(yaw_enu), 0.0])


@dataclass(frozen=True)
class Px4Odometry:
    """One ``px4_msgs/VehicleOdometry`` sample, as numbers (what the ROS edge reads from the message).

    Attributes:
        timestamp_us: PX4's ``timestamp`` [us] (epoch time of the XRCE agent after its time sync).
        pose_frame: ``POSE_FRAME_*``; flycam takes only :data:`POSE_FRAME_NED`.
        position_ned: [m], local NED frame.
        q_wxyz: attitude, FRD body to NED, (w, x, y, z).
        velocity_frame: ``VELOCITY_FRAME_*``: NED or body FRD.
        velocity: [m/s] in ``velocity_frame`` axes.
        angular_velocity_frd: [rad/s], body FRD axes.
        timestamp_sample_us: PX4's ``timestamp_sample`` [us]: when the estimate is valid (same time base as
            ``timestamp``; 0: not given).
    """

    timestamp_us: int
    pose_frame: int
    position_ned: FloatArray
    q_wxyz: FloatArray
    velocity_frame: int
    velocity: FloatArray
    angular_velocity_frd: FloatArray
    timestamp_sample_us: int = 0

    def checked(self) -> Px4Odometry:
        """This sample if flycam can use it; :class:`FrameError` (one line naming the field) otherwise."""
        if self.pose_frame != POSE_FRAME_NED:
            raise FrameError(f"pose_frame {self.pose_frame} is not NED ({POSE_FRAME_NED}): a heading-free FRD "
                             f"frame has no compass heading, which the formation needs (SPEC 1)")
        if self.velocity_frame not in (VELOCITY_FRAME_NED, VELOCITY_FRAME_BODY_FRD):
            raise FrameError(f"velocity_frame {self.velocity_frame} is neither NED ({VELOCITY_FRAME_NED}) nor "
                             f"body FRD ({VELOCITY_FRAME_BODY_FRD})")
        for name in ("position_ned", "q_wxyz", "velocity", "angular_velocity_frd"):
            values = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(values)):
                raise FrameError(f"{name} holds a non-finite value {tuple(values.tolist())} (PX4: invalid)")
        return self

    def rotation_ned_frd(self) -> FloatArray:
        """R, FRD body to NED (3, 3)."""
        return _rotation_of_wxyz(self.q_wxyz)

    def velocity_ned(self) -> FloatArray:
        """Linear velocity [m/s] in NED axes, whichever frame it came in."""
        v = np.asarray(self.velocity, dtype=float)
        return self.rotation_ned_frd() @ v if self.velocity_frame == VELOCITY_FRAME_BODY_FRD else v.copy()


def odometry_from_px4(sample: Px4Odometry, origin_ned: FloatArray) -> Odometry:
    """flycam odometry of drone i (``fc<i>/odom``: ENU axes, origin at the take-off point ``origin_ned``
    [m, PX4 local NED]; FLU body; twist velocity in ENU axes as :class:`~flycam_world.core.sensors.Odometry`
    holds it, angular velocity in FLU body axes). Raises :class:`FrameError` for an unusable sample."""
    sample.checked()
    return Odometry(
        position=ned_to_enu(np.asarray(sample.position_ned, dtype=float) - np.asarray(origin_ned, dtype=float)),
        orientation=attitude_enu_flu(sample.q_wxyz),
        linear_velocity=ned_to_enu(sample.velocity_ned()),
        angular_velocity=frd_to_flu(sample.angular_velocity_frd),
    )


def state_from_px4(sample: Px4Odometry, home_world: FloatArray) -> RigidBodyState:
    """The rigid-body state in a world frame (ENU) of a vehicle whose PX4 local origin is at ``home_world``
    [m, world ENU] (where its estimator started). Raises :class:`FrameError` for an unusable sample."""
    sample.checked()
    rotation = NED_ENU @ sample.rotation_ned_frd() @ FRD_FLU
    return RigidBodyState(
        position=np.asarray(home_world, dtype=float) + ned_to_enu(sample.position_ned),
        velocity=ned_to_enu(sample.velocity_ned()),
        rotation=rotation,
        angular_velocity=frd_to_flu(sample.angular_velocity_frd),
    )
