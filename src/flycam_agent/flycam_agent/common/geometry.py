"""Rotations, quaternions and the pinhole camera model shared by every flycam package.

Conventions (used everywhere in flycam):

- World frame: ENU, z up (REP-103). Each drone's odometry frame has its origin at the
  drone's take-off point and axes parallel to ENU.
- Quaternions are (x, y, z, w), as in pybullet and geometry_msgs. ``R = quat_to_matrix(q)``
  maps body coordinates into world coordinates: ``p_world = R @ p_body``.
- Camera (optical) frame: x to the image right (u), y to the image bottom (v), z along the
  optical axis. The camera mounting ``R_c`` maps optical coordinates into body coordinates,
  so ``R_wc = R_body @ R_c`` maps optical coordinates into world coordinates and
  ``R_c @ e1`` / ``R_c @ e2`` are the image axes e_x / e_y of SPEC 3.
- Image coordinates are centred: ``x~ = (u, v)`` in pixels, u right, v down,
  ``u in [-W/2, W/2]``, ``v in [-H/2, H/2]``. The centre of pixel (col, row) is at
  ``u = col + 0.5 - W/2``, ``v = row + 0.5 - H/2``.

Pure numpy: no rclpy, no pybullet, no message types.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FloatArray",
    "focal_length_px",
    "in_image",
    "look_at_optical",
    "matrix_to_quat",
    "pixel_to_centred",
    "project_points",
    "quat_to_matrix",
    "rot_z",
    "yaw_of",
]

FloatArray = NDArray[np.float64]


def quat_to_matrix(q_xyzw: FloatArray | tuple[float, float, float, float]) -> FloatArray:
    """Rotation matrix (3x3, body to world) of a unit quaternion (x, y, z, w).

    The quaternion is normalised first; a zero quaternion raises ``ValueError``.
    """
    x, y, z, w = (float(c) for c in q_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {tuple(q_xyzw)} is not a finite non-zero rotation")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rotation: FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w) with w >= 0 of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q, dtype=float)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def yaw_of(rotation: FloatArray) -> float:
    """Yaw [rad] of a body-to-world rotation: heading of the body x axis in the xy plane."""
    return math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))


def rot_z(yaw: float) -> FloatArray:
    """Rotation about the world z axis by ``yaw`` [rad]."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def focal_length_px(image_size_px: int, angle_of_view_rad: float) -> float:
    """Pinhole focal length [px] for an image side ``image_size_px`` and full angle of view.

    W = 100 px, phi = pi/5 gives ~153.9 px (SPEC 2).
    """
    if image_size_px <= 0:
        raise ValueError(f"image size must be positive, got {image_size_px}")
    if not 0.0 < angle_of_view_rad < math.pi:
        raise ValueError(f"angle of view must be in (0, pi) rad, got {angle_of_view_rad}")
    return (image_size_px / 2.0) / math.tan(angle_of_view_rad / 2.0)


def look_at_optical(eye: FloatArray, target: FloatArray, up: FloatArray | None = None) -> FloatArray:
    """Optical-to-world rotation of a camera at ``eye`` [m] whose optical axis passes through ``target`` [m].

    The image x axis is horizontal (perpendicular to ``up``, default world z) and the
    image y axis points down, so a camera looking at the ground has the horizon level.
    """
    up_vec = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    z_axis = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    norm = np.linalg.norm(z_axis)
    if norm < 1e-12:
        raise ValueError("look_at_optical: eye and target coincide")
    z_axis = z_axis / norm
    x_axis = np.cross(z_axis, up_vec)
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError("look_at_optical: viewing direction is parallel to up")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return np.column_stack([x_axis, y_axis, z_axis])


def project_points(
    points_world: FloatArray, camera_position: FloatArray, camera_rotation: FloatArray, focal_px: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Project world points [m] into a pinhole camera.

    ``camera_rotation`` is optical-to-world (``R_body @ R_c``). Returns centred image
    coordinates (u, v) [px] of shape (n, 2) and a mask of the points in front of the
    camera (depth > 0). Coordinates of points behind the camera are NaN.
    """
    pts = np.atleast_2d(np.asarray(points_world, dtype=float))
    in_cam = (pts - np.asarray(camera_position, dtype=float)) @ np.asarray(camera_rotation, dtype=float)
    depth = in_cam[:, 2]
    in_front = depth > 1e-9
    uv = np.full((pts.shape[0], 2), np.nan)
    uv[in_front, 0] = focal_px * in_cam[in_front, 0] / depth[in_front]
    uv[in_front, 1] = focal_px * in_cam[in_front, 1] / depth[in_front]
    return uv, in_front


def in_image(uv: FloatArray, width_px: int, height_px: int) -> NDArray[np.bool_]:
    """Mask of centred image points (u, v) [px] inside the image, borders included; NaN is outside."""
    pts = np.atleast_2d(np.asarray(uv, dtype=float))
    with np.errstate(invalid="ignore"):
        return (np.abs(pts[:, 0]) <= width_px / 2.0) & (np.abs(pts[:, 1]) <= height_px / 2.0)


def pixel_to_centred(col: FloatArray | float, row: FloatArray | float, width_px: int, height_px: int) -> FloatArray:
    """Centred coordinates (u, v) [px] of pixel centres given by column and row indices."""
    return np.stack(
        [np.asarray(col, dtype=float) + 0.5 - width_px / 2.0, np.asarray(row, dtype=float) + 0.5 - height_px / 2.0],
        axis=-1,
    )
