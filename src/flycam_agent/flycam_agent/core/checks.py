"""Input checks shared by the agent core: each raises ``ValueError`` naming the bad value.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flycam_agent.common.geometry import FloatArray

__all__ = ["ROTATION_TOLERANCE", "as_finite_float", "as_quaternion", "as_rotation", "as_vector3"]

ROTATION_TOLERANCE = 1e-6
"""Largest accepted deviation of R^T R from I (max abs entry) and of det R from 1."""
_VECTOR_SIZE = 3
_QUATERNION_SIZE = 4
_QUATERNION_MIN_NORM = 1e-12


def as_finite_float(value: float, name: str) -> float:
    """``value`` as a finite float, or ``ValueError`` naming ``name``."""
    try:
        out = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a finite number, got {value!r}") from err
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def as_vector3(value: FloatArray | Sequence[float], name: str) -> FloatArray:
    """A finite float64 copy of shape (3,), or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}") from err
    if arr.shape != (_VECTOR_SIZE,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def as_quaternion(value: FloatArray | Sequence[float], name: str) -> FloatArray:
    """A finite non-zero quaternion (x, y, z, w) of shape (4,), or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a quaternion (x, y, z, w), got {value!r}") from err
    if arr.shape != (_QUATERNION_SIZE,):
        raise ValueError(f"{name} must be a quaternion (x, y, z, w) of shape (4,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if float(np.linalg.norm(arr)) < _QUATERNION_MIN_NORM:
        raise ValueError(f"{name} must be a non-zero quaternion, got {arr.tolist()}")
    return arr


def as_rotation(value: FloatArray | Sequence[Sequence[float]], name: str) -> FloatArray:
    """A finite proper rotation matrix (3, 3) copy, or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a 3x3 rotation matrix, got {value!r}") from err
    if arr.shape != (_VECTOR_SIZE, _VECTOR_SIZE):
        raise ValueError(f"{name} must have shape (3, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    orthogonality = float(np.max(np.abs(arr.T @ arr - np.eye(_VECTOR_SIZE))))
    determinant = float(np.linalg.det(arr))
    if orthogonality > ROTATION_TOLERANCE or abs(determinant - 1.0) > ROTATION_TOLERANCE:
        raise ValueError(
            f"{name} must be a proper rotation (R^T R = I, det R = 1), got max|R^T R - I| = {orthogonality:.3g}, "
            f"det = {determinant:.6g}"
        )
    return arr
