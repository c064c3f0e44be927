"""A hand-written CDR decoder for ``px4_msgs/VehicleOdometry`` (version 0), the one PX4 message read at 100 Hz.

rclpy's ``deserialize_message`` builds a Python message object with numpy arrays for every sample
(38 us per sample here, against 11 us for this decoder, measured on this 2-core machine), and it
needs px4_msgs; the bridge and the scene node only need a sample's numbers, and the pure core can
then be tested without px4_msgs. The layout (little-endian CDR, the 4-byte
encapsulation header first, each field aligned to its size from the end of the header)::

    uint64 timestamp, uint64 timestamp_sample, uint8 pose_frame, float32[3] position,
    float32[4] q, uint8 velocity_frame, float32[3] velocity, float32[3] angular_velocity,
    float32[3] position_variance, float32[3] orientation_variance, float32[3] velocity_variance,
    uint8 reset_counter, int8 quality

A sample of another length (a later PX4 with a new VehicleOdometry version) or another encoding is
refused with one line (:class:`Px4CdrError`), never misread; the SITL tests compare this decoder with
rclpy's on PX4's own messages.

Pure Python (struct, numpy).
"""

from __future__ import annotations

import struct

import numpy as np

from flycam_px4.core.frames import FrameError, Px4Odometry

__all__ = ["VEHICLE_ODOMETRY_SIZE", "Px4CdrError", "decode_vehicle_odometry"]

_HEADER_LE = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE (XCDR1 little-endian)
_LAYOUT = struct.Struct("<QQB3x3f4fB3x3f3f3f3f3fBb")
VEHICLE_ODOMETRY_SIZE = 4 + _LAYOUT.size
"""Bytes of a serialised VehicleOdometry (version 0), header included (rclpy may add up to 3 of padding)."""


class Px4CdrError(FrameError):
    """Bytes that are not a VehicleOdometry of the version this decoder reads; one line."""


def decode_vehicle_odometry(data: bytes | bytearray | memoryview) -> Px4Odometry:
    """The numbers of a serialised ``px4_msgs/VehicleOdometry`` (not yet checked: :meth:`Px4Odometry.checked`)."""
    view = memoryview(data)
    if bytes(view[:2]) not in _HEADER_LE:
        raise Px4CdrError(f"VehicleOdometry: encapsulation {bytes(view[:2]).hex()} is not little-endian CDR")
    if not VEHICLE_ODOMETRY_SIZE <= len(view) <= VEHICLE_ODOMETRY_SIZE + 3:
        raise Px4CdrError(f"VehicleOdometry: {len(view)} bytes, expected {VEHICLE_ODOMETRY_SIZE} (version 0): "
                          f"another px4_msgs version?")
    f = _LAYOUT.unpack_from(view, 4)
    return Px4Odometry(
        timestamp_us=int(f[0]), pose_frame=int(f[2]), position_ned=np.array(f[3:6], dtype=float),
        q_wxyz=np.array(f[6:10], dtype=float), velocity_frame=int(f[10]), velocity=np.array(f[11:14], dtype=float),
        angular_velocity_frd=np.array(f[14:17], dtype=float), timestamp_sample_us=int(f[1]),
    )
