"""Vision-based thrust control (SPEC 3, paper Sec. IV, Eq. 1-4), for one agent.

Per step k, from the target position x~ = (u, v) [px] (centred image coordinates, u right,
v down) of the noise model:

1. m = 1 - exp(-1/2 x~^T Sigma_m^-1 x~), Sigma_m = diag(sigma_m, sigma_m) [px^2]        (Eq. 1)
2. a_x = sgn(u) m, a_y = sgn(v) m (sgn(0) = 0)                                            (Eq. 2)
3. da_x = |a_x(k)| - |a_x(k - tau_a)|, same for y                                        (Eq. 3)
4. v'(k) = v(k-1) + alpha (a_x [da_x > 0] h_x + a_y [da_y > 0] h_y), v'_z = 0              (Eq. 4)

with h_x, h_y the normalised horizontal projections of the image axes R_i(k) R_c e1 and
R_i(k) R_c e2 in the world (ENU). So a target right of the image centre pushes along +h_x, a
target below the centre (nearer the camera when it looks down) pushes along +h_y, i.e. back
towards the camera side.

Choices:
- The |a| history holds the last tau_a steps. Before tau_a steps have passed, the missing past
  values count as 0 (the drone starts with the target centred), so an off-centre target at the
  first steps does push.
- No detection (NOT_VISIBLE or DROPPED): a_x = a_y = 0, |a| = 0 goes into the history and
  v'(k) = v(k-1) (horizontal part; the vertical part is always 0).
- An image axis that is (nearly) vertical in the world (horizontal norm < 1e-9) has no ground
  direction: its h is the zero vector.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray, quat_to_matrix
from flycam_agent.core.checks import as_quaternion, as_rotation, as_vector3
from flycam_agent.core.noise import NoisyDetection

__all__ = [
    "HORIZONTAL_DEGENERATE_NORM",
    "ThrustResult",
    "VisionThrust",
    "ground_axes",
    "horizontal_unit",
    "thrust_direction",
    "thrust_gain",
]

HORIZONTAL_DEGENERATE_NORM = 1e-9
"""Below this horizontal norm a direction counts as vertical and has no ground direction."""


def thrust_gain(u: float, v: float, sigma_m: float) -> float:
    """Eq. 1: thrust gain m in [0, 1) of the target at (u, v) [px] with Sigma_m = diag(sigma_m, sigma_m) [px^2]."""
    if not (math.isfinite(sigma_m) and sigma_m > 0.0):
        raise ValueError(f"sigma_m must be a positive finite variance [px^2], got {sigma_m}")
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ValueError(f"target position must be finite, got ({u}, {v}) px")
    return 1.0 - math.exp(-0.5 * (u * u + v * v) / sigma_m)


def thrust_direction(u: float, v: float, sigma_m: float) -> tuple[float, float]:
    """Eq. 1-2: (a_x, a_y) = (sgn(u) m, sgn(v) m) for the target at (u, v) [px]; sgn(0) = 0."""
    m = thrust_gain(u, v, sigma_m)
    return float(np.sign(u)) * m, float(np.sign(v)) * m


def horizontal_unit(vector: FloatArray) -> FloatArray:
    """Unit vector along the xy part of ``vector`` (z set to 0); zero vector when that part is < 1e-9 long."""
    out = np.array([float(vector[0]), float(vector[1]), 0.0])
    norm = float(np.linalg.norm(out))
    if norm < HORIZONTAL_DEGENERATE_NORM:
        return np.zeros(3)
    return out / norm


def ground_axes(
    attitude_xyzw: FloatArray | Sequence[float], camera_mounting: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Ground directions (h_x, h_y) of the image axes (SPEC 3.4).

    Args:
        attitude_xyzw: body attitude, quaternion (x, y, z, w), body to world (ENU).
        camera_mounting: R_c (3x3), optical to body (the camera mount's report at this step).

    Returns:
        h_x, h_y: unit horizontal vectors (ENU, z = 0) along the world projections of the image
        right axis R_i R_c e1 and the image down axis R_i R_c e2; the zero vector for an axis that
        is vertical (horizontal norm < 1e-9).
    """
    q = as_quaternion(attitude_xyzw, "attitude_xyzw")
    r_c = as_rotation(camera_mounting, "camera_mounting")
    r_wc = quat_to_matrix(q) @ r_c
    return horizontal_unit(r_wc[:, 0]), horizontal_unit(r_wc[:, 1])


@dataclass(frozen=True)
class ThrustResult:
    """Outcome of Eq. 1-4 at one step.

    Attributes:
        a_x: thrust along the image x axis, Eq. 2 (0 without detection).
        a_y: thrust along the image y axis, Eq. 2 (0 without detection).
        da_x: |a_x(k)| - |a_x(k - tau_a)|, Eq. 3.
        da_y: |a_y(k)| - |a_y(k - tau_a)|, Eq. 3.
        h_x: ground direction of the image x axis, unit (3,) ENU with z = 0 (or zero vector).
        h_y: ground direction of the image y axis, unit (3,) ENU with z = 0 (or zero vector).
        velocity: v'_i(k) [m/s], ENU, shape (3,), z = 0 (Eq. 4).
    """

    a_x: float
    a_y: float
    da_x: float
    da_y: float
    h_x: FloatArray
    h_y: FloatArray
    velocity: FloatArray


class VisionThrust:
    """Stateful Eq. 1-4 of one agent (holds the |a| history of the last tau_a steps).

    Args:
        alpha: thrust amplification [m/s per step], >= 0.
        tau_a: history length of Eq. 3 [steps], integer >= 1.
        sigma_m: Sigma_m diagonal [px^2], > 0.
    """

    def __init__(self, *, alpha: float, tau_a: int, sigma_m: float) -> None:
        if not (math.isfinite(alpha) and alpha >= 0.0):
            raise ValueError(f"alpha must be finite and >= 0, got {alpha}")
        if isinstance(tau_a, bool) or not isinstance(tau_a, int) or tau_a < 1:
            raise ValueError(f"tau_a must be an integer >= 1, got {tau_a!r}")
        if not (math.isfinite(sigma_m) and sigma_m > 0.0):
            raise ValueError(f"sigma_m must be finite and > 0, got {sigma_m}")
        self._alpha = float(alpha)
        self._sigma_m = float(sigma_m)
        # |a(k - tau_a)|, ..., |a(k - 1)|: missing past counts as 0.
        self._history_x: deque[float] = deque([0.0] * tau_a, maxlen=tau_a)
        self._history_y: deque[float] = deque([0.0] * tau_a, maxlen=tau_a)

    def step(
        self,
        detection: NoisyDetection,
        attitude_xyzw: FloatArray | Sequence[float],
        camera_mounting: FloatArray,
        previous_velocity: FloatArray | Sequence[float],
    ) -> ThrustResult:
        """Run Eq. 1-4 for one step and push |a_x|, |a_y| into the history.

        Args:
            detection: the detection after the noise model (only DETECTED ones push).
            attitude_xyzw: body attitude at step k, quaternion (x, y, z, w), body to world.
            camera_mounting: R_c (3x3), optical to body.
            previous_velocity: v_i(k-1) [m/s], ENU, shape (3,).

        Inputs are checked before the history changes, so a ``ValueError`` leaves the state as it was.
        """
        v_prev = as_vector3(previous_velocity, "previous_velocity")
        h_x, h_y = ground_axes(attitude_xyzw, camera_mounting)
        if detection.detected:
            a_x, a_y = thrust_direction(detection.u, detection.v, self._sigma_m)
        else:
            a_x, a_y = 0.0, 0.0
        da_x = abs(a_x) - self._history_x[0]
        da_y = abs(a_y) - self._history_y[0]
        push = np.zeros(3)
        if da_x > 0.0:
            push += a_x * h_x
        if da_y > 0.0:
            push += a_y * h_y
        velocity = v_prev + self._alpha * push
        velocity[2] = 0.0
        self._history_x.append(abs(a_x))
        self._history_y.append(abs(a_y))
        return ThrustResult(a_x=a_x, a_y=a_y, da_x=da_x, da_y=da_y, h_x=h_x, h_y=h_y, velocity=velocity)

    def skip(self) -> None:
        """A step without sensors (free-running): it counts as no detection, |a| = 0 goes into the history."""
        self._history_x.append(0.0)
        self._history_y.append(0.0)
