"""Geometric tracking control of a quadrotor on SE(3) (Lee, Leok, McClamroch 2010), pure numpy.

Frames and conventions (SPEC 5, flycam geometry.py):

- World frame ENU, z up. The body frame has b1 forward, b2 left, b3 up (the thrust axis).
  Lee et al. write their model with e3 pointing *down* (``m dv = m g e3 - f R e3``); here the
  same controller is written for z up (``m dv = f R e3 - m g e3``), which only flips the sign
  of the gravity term: the error definitions and the moment law are unchanged.
- ``rotation`` R maps body coordinates to world coordinates; ``angular_velocity`` Omega is in
  the body frame [rad/s].

Controller (Lee 2010, Eq. 11-18; the desired angular velocity Omega_d is computed
analytically, the desired angular acceleration is zero, see :func:`se3_control`):

    e_x = x - x_d,  e_v = v - v_d
    A   = m (-k_x e_x - k_v e_v + g e3 + a_d)                [N, world]
    f   = A . (R e3),  b3_d = A / |A|
    b2_d = (b3_d x b1_d) / |b3_d x b1_d|,  b1_c = b2_d x b3_d,  R_d = [b1_c, b2_d, b3_d]
    e_R = 1/2 vee(R_d^T R - R^T R_d),  e_Omega = Omega - R^T R_d Omega_d
    M   = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (Omega x R^T R_d Omega_d)   [N m, body]

Lee et al. give the translational gains as ``k_x = 16 m`` and ``k_v = 5.6 m`` with ``m`` the
*mass*; :class:`QuadrotorParams` stores the per-unit-mass numbers 16 [1/s^2] and 5.6 [1/s]
(natural frequency 4 rad/s, damping ratio 0.7) and multiplies by the mass.

The mixer turns (f, M) into four rotor thrusts with the arm length d and the torque/thrust
coefficient c_tf, keeps each in [0, f_max] and recombines them: this is the thrust limit of
SPEC 5 ("thrust is limited to what four rotors give"). Demands outside the limits are
desaturated by priority, thrust first, then roll/pitch, yaw last (:func:`limit_wrench`). With
Lee's c_tf = 8.004e-4 m the yaw authority is small (at most ~c_tf m g = 0.034 N m at hover,
a yaw acceleration of ~0.25 rad/s^2), so large heading changes take seconds.

Batch versions over N drones (:func:`se3_control_batch`, :func:`desired_rotation_and_rate_batch`,
:func:`limit_wrench_batch`; arrays (N, 3), (N, 3, 3), (N,)) give the same numbers as the
per-drone functions bit for bit, which stay the specification. Each row gets the same IEEE
operations in the same order: every ``@`` of the per-drone code is a stacked matmul over the
rows with the same per-row strides (numpy then makes the same BLAS call per row; an einsum or
an element-wise sum would round differently, the BLAS kernels use fused multiply-adds), every
``np.linalg.norm`` of a 3-vector is ``sqrt`` of such a dot product, ``x**3`` is Python's
``float.__pow__`` per row (numpy's array power may use a SIMD pow that differs in the last
bit), and every ``min``/``max`` keeps Python's tie and argument-order rules.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flycam_agent.geometry import FloatArray

__all__ = [
    "QUADROTOR_CONFIGURATIONS",
    "QuadrotorParams",
    "RigidBodyState",
    "allocation_matrix",
    "desired_rotation",
    "desired_rotation_and_rate",
    "desired_rotation_and_rate_batch",
    "limit_wrench",
    "limit_wrench_batch",
    "mix",
    "se3_control",
    "se3_control_batch",
    "wrench_from_rotor_thrusts",
]

#: Rotor layouts understood by the mixer: "+" (Lee 2010: rotors on the body axes) and "x".
QUADROTOR_CONFIGURATIONS = ("+", "x")

# Lee, Leok, McClamroch 2010, Sec. V (also SPEC 5).
LEE_MASS_KG = 4.34
LEE_INERTIA_KG_M2 = (0.0820, 0.0845, 0.1377)
LEE_ARM_LENGTH_M = 0.315
LEE_TORQUE_THRUST_COEFF_M = 8.004e-4
LEE_K_X_PER_MASS = 16.0
LEE_K_V_PER_MASS = 5.6
LEE_K_R = 8.81
LEE_K_OMEGA = 2.54
STANDARD_GRAVITY = 9.81
#: total thrust of the four rotors at full throttle, as a multiple of the weight m g
DEFAULT_MAX_THRUST_TO_WEIGHT = 2.5
#: below this norm a direction (thrust vector, projected heading) is treated as undefined
_DIRECTION_EPS = 1e-9
_E3: FloatArray = np.array([0.0, 0.0, 1.0])

# Rotor i sits at angle ROTOR_ANGLES[i] [rad] from b1 in the b1-b2 plane and spins so that its
# drag torque about b3 is SPIN[i] * c_tf * f_i (rotors 1 and 3 negative, 2 and 4 positive, as in
# Lee 2010 Eq. 2 rewritten for b3 up).
_ROTOR_ANGLES_RAD = {
    "+": (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi),
    "x": (0.25 * math.pi, 0.75 * math.pi, 1.25 * math.pi, 1.75 * math.pi),
}
_ROTOR_SPIN = (-1.0, 1.0, -1.0, 1.0)


def _positive_finite(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"QuadrotorParams.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters and gains of the quadrotor and its SE(3) controller (SPEC 5, Lee 2010).

    Attributes:
        mass: m [kg].
        inertia: diagonal of J [kg m^2], body frame (b1, b2, b3).
        arm_length: d [m], centre of mass to each rotor axis.
        c_tf: torque/thrust coefficient [m]: a rotor of thrust f_i [N] gives a drag torque
            c_tf * f_i [N m] about b3.
        k_x: position gain per unit mass [1/s^2]; the force gain is ``k_x * mass`` [N/m].
        k_v: velocity gain per unit mass [1/s]; the force gain is ``k_v * mass`` [N s/m].
        k_r: attitude gain k_R [N m / rad].
        k_omega: angular-rate gain k_Omega [N m s / rad].
        gravity: g [m/s^2], acting along -z of the world.
        max_thrust_to_weight: total thrust of the four rotors at full throttle divided by m g;
            each rotor gives at most ``rotor_max_thrust = max_thrust_to_weight m g / 4`` [N].
        configuration: rotor layout, "+" (Lee 2010) or "x".
        desired_rate_feedforward: compute the desired angular velocity Omega_d of the
            attitude loop analytically (True) or take it as zero (False); see
            :func:`se3_control`.
    """

    mass: float = LEE_MASS_KG
    inertia: tuple[float, float, float] = LEE_INERTIA_KG_M2
    arm_length: float = LEE_ARM_LENGTH_M
    c_tf: float = LEE_TORQUE_THRUST_COEFF_M
    k_x: float = LEE_K_X_PER_MASS
    k_v: float = LEE_K_V_PER_MASS
    k_r: float = LEE_K_R
    k_omega: float = LEE_K_OMEGA
    gravity: float = STANDARD_GRAVITY
    max_thrust_to_weight: float = DEFAULT_MAX_THRUST_TO_WEIGHT
    configuration: str = "+"
    desired_rate_feedforward: bool = True

    def __post_init__(self) -> None:
        for name in ("mass", "arm_length", "c_tf", "k_x", "k_v", "k_r", "k_omega", "gravity"):
            _positive_finite(name, float(getattr(self, name)))
        if len(self.inertia) != 3:
            raise ValueError(f"QuadrotorParams.inertia must have 3 entries, got {self.inertia!r}")
        for value in self.inertia:
            _positive_finite("inertia", float(value))
        if not (math.isfinite(self.max_thrust_to_weight) and self.max_thrust_to_weight > 1.0):
            raise ValueError(
                f"QuadrotorParams.max_thrust_to_weight must be finite and > 1 (able to hover), "
                f"got {self.max_thrust_to_weight!r}"
            )
        if self.configuration not in QUADROTOR_CONFIGURATIONS:
            raise ValueError(
                f"QuadrotorParams.configuration must be one of {QUADROTOR_CONFIGURATIONS}, got {self.configuration!r}"
            )

    @property
    def inertia_matrix(self) -> FloatArray:
        """J [kg m^2], 3x3, body frame."""
        return np.diag(np.asarray(self.inertia, dtype=float))

    @property
    def weight(self) -> float:
        """m g [N]."""
        return self.mass * self.gravity

    @property
    def rotor_max_thrust(self) -> float:
        """f_max [N] of one rotor: ``max_thrust_to_weight * m g / 4``."""
        return self.max_thrust_to_weight * self.weight / 4.0


@dataclass(frozen=True)
class RigidBodyState:
    """Kinematic state of one rigid body.

    Attributes:
        position: centre of mass [m], world frame (ENU), shape (3,).
        velocity: linear velocity of the centre of mass [m/s], world frame, shape (3,).
        rotation: R, body to world, shape (3, 3).
        angular_velocity: Omega [rad/s], body frame, shape (3,).
    """

    position: FloatArray
    velocity: FloatArray
    rotation: FloatArray
    angular_velocity: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name, shape in (("position", (3,)), ("velocity", (3,)), ("rotation", (3, 3)), ("angular_velocity", (3,))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"RigidBodyState.{name} must be a finite array of shape {shape}, got {value!r}")
            object.__setattr__(self, name, value)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b of two 3-vectors (np.cross is ~10x slower on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _vee(skew: FloatArray) -> FloatArray:
    """The vee map: the vector w of a skew-symmetric matrix hat(w)."""
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


def _as_vector(name: str, value: FloatArray | tuple[float, float, float]) -> FloatArray:
    vec = np.asarray(value, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{name} must be a finite 3-vector, got {value!r}")
    return vec


def desired_rotation(b3_desired: FloatArray, b1_desired: FloatArray, fallback_b1: FloatArray) -> FloatArray:
    """R_d = [b1_c, b2_d, b3_d] of Lee 2010: b1_desired projected orthogonally to b3_desired.

    ``b2_d = (b3_d x b1_d) / |b3_d x b1_d|``, ``b1_c = b2_d x b3_d``. When ``b1_desired`` is
    (nearly) parallel to ``b3_desired`` or zero, ``fallback_b1`` (usually the current body b1)
    is used instead; if that is degenerate too, world x, then world y.
    """
    rotation, _ = desired_rotation_and_rate(b3_desired, np.zeros(3), b1_desired, fallback_b1)
    return rotation


def desired_rotation_and_rate(
    b3_desired: FloatArray, b3_rate: FloatArray, b1_desired: FloatArray, fallback_b1: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """R_d (see :func:`desired_rotation`) and its time derivative dR_d/dt [1/s].

    ``b3_rate`` is d b3_d / dt [1/s] (world frame); the desired heading ``b1_desired`` is held
    constant over the control step, so its derivative is zero.
    """
    b3 = np.asarray(b3_desired, dtype=float)
    b3_dot = np.asarray(b3_rate, dtype=float)
    for candidate in (b1_desired, fallback_b1, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        heading = np.asarray(candidate, dtype=float)
        c = _cross(b3, heading)
        norm = float(np.linalg.norm(c))
        if norm > _DIRECTION_EPS:
            c_dot = _cross(b3_dot, heading)
            b2 = c / norm
            b2_dot = c_dot / norm - c * float(c @ c_dot) / norm**3
            b1c = _cross(b2, b3)
            b1c_dot = _cross(b2_dot, b3) + _cross(b2, b3_dot)
            return np.column_stack([b1c, b2, b3]), np.column_stack([b1c_dot, b2_dot, b3_dot])
    raise ValueError(f"desired_rotation: b3_desired {b3!r} is not a unit direction")


def se3_control(
    state: RigidBodyState,
    goal_position: FloatArray,
    goal_velocity: FloatArray,
    goal_accel: FloatArray,
    b1_desired: FloatArray,
    params: QuadrotorParams,
    *,
    acceleration: FloatArray | None = None,
) -> tuple[float, FloatArray]:
    """Total thrust f [N] and body moment M [N m, body frame, shape (3,)] of the SE(3) controller.

    Args:
        state: current state (world position/velocity, body-to-world rotation, body rates).
        goal_position: x_d [m], world frame.
        goal_velocity: v_d [m/s], world frame (feed-forward velocity).
        goal_accel: a_d [m/s^2], world frame (feed-forward acceleration; its derivative, the
            jerk, is taken as zero).
        b1_desired: desired heading b1_d (any length, world frame); only its direction
            orthogonal to b3_d matters. Zero or parallel to b3_d keeps the current heading.
        params: gains and physical parameters.
        acceleration: measured linear acceleration a [m/s^2], world frame, used for Omega_d;
            None uses the model's prediction ``f R e3 / m - g e3`` for the current thrust.

    Desired angular velocity: with ``params.desired_rate_feedforward`` (default) Omega_d is
    computed analytically, ``hat(Omega_d) = R_d^T dR_d/dt``, from the derivative of the
    commanded force ``dA/dt = m (-k_x e_v - k_v (a - a_d))`` (Lee et al., extended version
    arXiv:1003.2005, Sec. IV); b1_d is constant during a step. With the model's prediction
    for a, a constant unmodelled force (wind) leaves a wrong Omega_d in steady state and so a
    larger position offset (7.5 cm instead of F / (k_x m) = 2.9 cm for 2 N); the simulated
    drones therefore pass the measured acceleration. The desired angular acceleration is
    taken as zero. So
    ``M = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (Omega x R^T R_d Omega_d)`` with
    ``e_Omega = Omega - R^T R_d Omega_d``.
    Without Omega_d (``desired_rate_feedforward=False``, ``e_Omega = Omega``) Lee's gains
    with this inertia leave the linearised position loop marginally stable (a pole pair at
    +0.014 +- 4.4j rad/s): the attitude loop has a slow pole at ~4 rad/s, right at the
    position bandwidth. With Omega_d the poles are -3.5 +- 2.4j, -5.3 and -17.8 rad/s.
    The thrust f is not clipped here (it may even be negative); see :func:`limit_wrench`.
    """
    x_d = _as_vector("goal_position", goal_position)
    v_d = _as_vector("goal_velocity", goal_velocity)
    a_d = _as_vector("goal_accel", goal_accel)
    b1_d = _as_vector("b1_desired", b1_desired)
    m = params.mass
    R = state.rotation
    e_x = state.position - x_d
    e_v = state.velocity - v_d
    force = m * (-params.k_x * e_x - params.k_v * e_v + params.gravity * _E3 + a_d)
    thrust = float(force @ R[:, 2])
    force_norm = float(np.linalg.norm(force))
    if force_norm > _DIRECTION_EPS:
        b3_d = force / force_norm
        if params.desired_rate_feedforward:
            if acceleration is None:
                accel = thrust * R[:, 2] / m - params.gravity * _E3
            else:
                accel = _as_vector("acceleration", acceleration)
            force_rate = m * (-params.k_x * e_v - params.k_v * (accel - a_d))
            b3_rate = force_rate / force_norm - force * float(force @ force_rate) / force_norm**3
        else:
            b3_rate = np.zeros(3)
    else:
        b3_d, b3_rate = _E3.copy(), np.zeros(3)
    R_d, R_d_rate = desired_rotation_and_rate(b3_d, b3_rate, b1_d, R[:, 0])
    omega_d = _vee(R_d.T @ R_d_rate)
    omega_d_body = R.T @ R_d @ omega_d
    e_R = 0.5 * _vee(R_d.T @ R - R.T @ R_d)
    omega = state.angular_velocity
    e_omega = omega - omega_d_body
    inertia = np.asarray(params.inertia, dtype=float)
    moment = (
        -params.k_r * e_R
        - params.k_omega * e_omega
        + _cross(omega, inertia * omega)
        - inertia * _cross(omega, omega_d_body)
    )
    return thrust, moment


@functools.lru_cache(maxsize=16)
def _allocation_and_inverse(params: QuadrotorParams) -> tuple[FloatArray, FloatArray]:
    matrix = allocation_matrix(params)
    return matrix, np.asarray(np.linalg.inv(matrix), dtype=float)


def allocation_matrix(params: QuadrotorParams) -> FloatArray:
    """4x4 matrix mapping rotor thrusts (f_1..f_4) [N] to (f [N], M_1, M_2, M_3 [N m, body]).

    Rotor i at ``d (cos a_i, sin a_i, 0)`` in the body frame pushing along b3 gives the moment
    ``(d sin a_i f_i, -d cos a_i f_i, s_i c_tf f_i)``, spin signs s = (-1, +1, -1, +1). For the
    "+" layout this is ``M_1 = d (f_2 - f_4)``, ``M_2 = d (f_3 - f_1)``,
    ``M_3 = c_tf (-f_1 + f_2 - f_3 + f_4)``.
    """
    angles = _ROTOR_ANGLES_RAD[params.configuration]
    d = params.arm_length
    columns = [
        [1.0, d * math.sin(a), -d * math.cos(a), s * params.c_tf] for a, s in zip(angles, _ROTOR_SPIN, strict=True)
    ]
    matrix = np.array(columns, dtype=float).T
    # exact zeros where sin/cos of multiples of pi/2 leave round-off
    matrix[np.abs(matrix) < 1e-15] = 0.0
    return matrix


def mix(thrust: float, moment: FloatArray, params: QuadrotorParams) -> FloatArray:
    """Rotor thrusts (f_1..f_4) [N], unclipped, that produce total thrust f and body moment M."""
    wrench = np.concatenate([[float(thrust)], _as_vector("moment", moment)])
    return np.asarray(_allocation_and_inverse(params)[1] @ wrench, dtype=float)


def wrench_from_rotor_thrusts(rotor_thrusts: FloatArray, params: QuadrotorParams) -> tuple[float, FloatArray]:
    """(f [N], M [N m, body]) produced by four rotor thrusts [N]."""
    rotors = np.asarray(rotor_thrusts, dtype=float)
    if rotors.shape != (4,):
        raise ValueError(f"rotor_thrusts must have shape (4,), got {rotors.shape}")
    wrench = _allocation_and_inverse(params)[0] @ rotors
    return float(wrench[0]), wrench[1:]


def _largest_feasible_scale(base: FloatArray, direction: FloatArray, upper: float) -> float:
    """Largest s in [0, 1] with ``0 <= base + s * direction <= upper`` element-wise (base feasible)."""
    scale = 1.0
    for b, d in zip(base, direction, strict=True):
        if d > 0.0 and b + d > upper:
            scale = min(scale, (upper - b) / d)
        elif d < 0.0 and b + d < 0.0:
            scale = min(scale, -b / d)
    return max(0.0, scale)


def limit_wrench(
    thrust: float, moment: FloatArray, params: QuadrotorParams
) -> tuple[float, FloatArray, NDArray[np.float64]]:
    """Apply the rotor thrust limits: mix, keep every rotor in [0, f_max], recombine.

    Returns the achievable total thrust f [N], body moment M [N m] and the rotor thrusts
    (4,) [N], all within [0, f_max]. Inside the limits (f, M) come back unchanged (to
    round-off). Outside them the demand is desaturated by priority, as flight-controller
    mixers do (PX4's "yaw has the lowest priority"), before the final clip:

    1. the total thrust is clipped to [0, 4 f_max];
    2. the roll/pitch moment (M_1, M_2) is scaled down, keeping its direction, until every
       rotor fits;
    3. the yaw moment M_3 is clipped to the interval the remaining rotor margin allows.

    A plain per-rotor clip would turn any yaw demand into a thrust and tilt disturbance:
    with c_tf = 8e-4 m (Lee 2010) the yaw authority at hover is only ~c_tf m g = 0.03 N m,
    and one yaw error of a few degrees already saturates two rotors.
    """
    moment_vec = _as_vector("moment", moment)
    if not math.isfinite(thrust):
        raise ValueError(f"thrust must be finite, got {thrust!r}")
    f_max = params.rotor_max_thrust
    _, inverse = _allocation_and_inverse(params)
    f = min(max(float(thrust), 0.0), 4.0 * f_max)
    collective = inverse[:, 0] * f
    tilt = inverse[:, 1:3] @ moment_vec[:2]
    rotors = collective + _largest_feasible_scale(collective, tilt, f_max) * tilt
    yaw_column = inverse[:, 3]
    low, high = -math.inf, math.inf
    for base, c in zip(rotors, yaw_column, strict=True):
        if c > 0.0:
            low, high = max(low, -base / c), min(high, (f_max - base) / c)
        elif c < 0.0:
            low, high = max(low, (f_max - base) / c), min(high, -base / c)
    yaw = min(max(float(moment_vec[2]), low), high) if low <= high else 0.0
    rotors = np.clip(rotors + yaw_column * yaw, 0.0, f_max)
    f_out, m_out = wrench_from_rotor_thrusts(rotors, params)
    return f_out, m_out, rotors


# ------------------------------------------------------------------------------------------
# Batch versions: N drones as rows. See the module docstring for why they are bit-identical.


def _cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a x b of (N, 3) arrays, the same operations as :func:`_cross`."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _dot_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise dot products (N,) of (N, 3) arrays: one stacked matmul, i.e. per row the ``a @ b`` of the scalar code.

    The per-row strides must be those of the scalar code's operands (both 8 bytes, except
    where the caller passes a column of a rotation, stride 24 as ``R[:, 2]``).
    """
    return np.asarray((a[:, np.newaxis, :] @ b[:, :, np.newaxis])[:, 0, 0], dtype=float)


def _norm_rows(a: FloatArray) -> FloatArray:
    """Row-wise Euclidean norms (N,): ``np.linalg.norm`` of a 3-vector is ``sqrt(a . a)`` with a BLAS dot."""
    return np.asarray(np.sqrt(_dot_rows(a, a)), dtype=float)


def _cube_rows(a: FloatArray) -> FloatArray:
    """Row-wise ``a**3`` (N,) with Python's float power, as the scalar code computes it."""
    return np.array([value**3 for value in a.tolist()], dtype=float)


#: flat indices of the entries (2, 1), (0, 2), (1, 0) of a 3x3 matrix
_VEE_FLAT_INDEX = np.array([7, 2, 3])


def _vee_rows(skew: FloatArray) -> FloatArray:
    """Row-wise vee map (N, 3) of (N, 3, 3) skew-symmetric matrices."""
    return np.asarray(skew.reshape(skew.shape[0], 9)[:, _VEE_FLAT_INDEX], dtype=float)


def _columns_rows(first: FloatArray, second: FloatArray, third: FloatArray) -> FloatArray:
    """Row-wise ``np.column_stack([first, second, third])``: (N, 3, 3), C-contiguous."""
    out = np.empty((first.shape[0], 3, 3))
    out[:, :, 0] = first
    out[:, :, 1] = second
    out[:, :, 2] = third
    return out


def _matvec_rows(matrices: FloatArray, vectors: FloatArray) -> FloatArray:
    """Row-wise ``M @ v`` (N, 3) as a stacked matrix-vector matmul (a BLAS gemv per row)."""
    return np.asarray((matrices @ vectors[:, :, np.newaxis])[:, :, 0], dtype=float)


def _transpose_rows(matrices: FloatArray) -> FloatArray:
    """Row-wise transposes (views) of (N, 3, 3) matrices, strides as ``R.T`` of each."""
    return np.swapaxes(matrices, 1, 2)


def _row_count(name: str, value: ArrayLike, tail: tuple[int, ...]) -> int:
    """N of an array of shape (N, *tail), or a one-line ValueError."""
    shape = np.shape(value)
    if len(shape) != 1 + len(tail) or tuple(shape[1:]) != tail:
        expected = "(" + ", ".join(["N", *map(str, tail)]) + (")" if tail else ",)")
        raise ValueError(f"{name} must have shape {expected}, got {shape}")
    return int(shape[0])


def _rows(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    """A C-contiguous finite float64 array of exactly ``shape``, or a one-line ValueError."""
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    finite = np.isfinite(arr).reshape(shape[0], -1).all(axis=1) if arr.size else np.ones(shape[0], dtype=bool)
    if not finite.all():
        raise ValueError(f"{name} must be finite; rows {np.flatnonzero(~finite).tolist()} are not")
    return arr


def desired_rotation_and_rate_batch(
    b3_desired: FloatArray, b3_rate: FloatArray, b1_desired: FloatArray, fallback_b1: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`desired_rotation_and_rate` of N rows: R_d (N, 3, 3) and dR_d/dt (N, 3, 3) [1/s].

    Args:
        b3_desired: b3_d (N, 3), unit, world frame.
        b3_rate: d b3_d / dt (N, 3) [1/s], world frame.
        b1_desired: desired headings (N, 3), world frame, any length.
        fallback_b1: headings (N, 3) used where ``b1_desired`` is parallel to b3_d or zero.

    Bit-identical to the per-drone function row by row (the same fallbacks, world x then
    world y last). Raises ``ValueError`` naming the rows where no heading is usable.
    """
    n = _row_count("b3_desired", b3_desired, (3,))
    b3 = _rows("b3_desired", b3_desired, (n, 3))
    return _desired_rotation_and_rate_rows(
        b3,
        _rows("b3_rate", b3_rate, (n, 3)),
        _rows("b1_desired", b1_desired, (n, 3)),
        _rows("fallback_b1", fallback_b1, (n, 3)),
    )


def _desired_rotation_and_rate_rows(
    b3: FloatArray, b3_dot: FloatArray, b1_desired: FloatArray, fallback_b1: FloatArray
) -> tuple[FloatArray, FloatArray]:
    heading = b1_desired
    c = _cross_rows(b3, heading)
    norm = _norm_rows(c)
    usable = norm > _DIRECTION_EPS
    if not usable.all():
        for candidate in (fallback_b1, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
            heading = np.where(usable[:, np.newaxis], heading, candidate)
            c = _cross_rows(b3, heading)
            norm = _norm_rows(c)
            usable = norm > _DIRECTION_EPS
            if usable.all():
                break
        else:
            bad = np.flatnonzero(~usable).tolist()
            raise ValueError(f"desired_rotation: b3_desired of rows {bad} is not a unit direction")
    c_dot = _cross_rows(b3_dot, heading)
    norm_col = norm[:, np.newaxis]
    b2 = c / norm_col
    b2_dot = c_dot / norm_col - c * _dot_rows(c, c_dot)[:, np.newaxis] / _cube_rows(norm)[:, np.newaxis]
    b1c = _cross_rows(b2, b3)
    b1c_dot = _cross_rows(b2_dot, b3) + _cross_rows(b2, b3_dot)
    return _columns_rows(b1c, b2, b3), _columns_rows(b1c_dot, b2_dot, b3_dot)


def se3_control_batch(
    position: FloatArray,
    velocity: FloatArray,
    rotation: FloatArray,
    angular_velocity: FloatArray,
    goal_position: FloatArray,
    goal_velocity: FloatArray,
    goal_accel: FloatArray,
    b1_desired: FloatArray,
    params: QuadrotorParams,
    *,
    acceleration: FloatArray | None = None,
    acceleration_known: NDArray[np.bool_] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """:func:`se3_control` of N drones at once: thrusts f (N,) [N] and body moments M (N, 3) [N m].

    Args:
        position: x (N, 3) [m], world frame.
        velocity: v (N, 3) [m/s], world frame.
        rotation: R (N, 3, 3), body to world.
        angular_velocity: Omega (N, 3) [rad/s], body frame.
        goal_position, goal_velocity, goal_accel: x_d [m], v_d [m/s], a_d [m/s^2], (N, 3), world frame.
        b1_desired: desired headings (N, 3), world frame, any length.
        params: gains and physical parameters, the same for every drone.
        acceleration: measured accelerations (N, 3) [m/s^2], world frame; None uses the
            model's prediction for every drone.
        acceleration_known: (N,) bool, which rows of ``acceleration`` are measured; the others
            use the prediction (the per-drone ``acceleration=None``). None: all rows.

    Row i equals ``se3_control`` of drone i bit for bit.
    """
    n = _row_count("position", position, (3,))
    x = _rows("position", position, (n, 3))
    vectors = [
        _rows(name, value, (n, 3))
        for name, value in (
            ("velocity", velocity),
            ("angular_velocity", angular_velocity),
            ("goal_position", goal_position),
            ("goal_velocity", goal_velocity),
            ("goal_accel", goal_accel),
            ("b1_desired", b1_desired),
        )
    ]
    rot = _rows("rotation", rotation, (n, 3, 3))
    accel = None if acceleration is None else _rows("acceleration", acceleration, (n, 3))
    known = None
    if acceleration_known is not None:
        known = np.asarray(acceleration_known)
        if known.shape != (n,) or known.dtype != np.bool_:
            raise ValueError(
                f"acceleration_known must be a bool array of shape ({n},), got {known.dtype} {known.shape}"
            )
        if accel is None and known.any():
            raise ValueError("acceleration_known marks measured rows but acceleration is None")
    v, omega, x_d, v_d, a_d, b1_d = vectors
    return _se3_control_rows(x, v, rot, omega, x_d, v_d, a_d, b1_d, params, accel, known)


def _se3_control_rows(
    position: FloatArray,
    velocity: FloatArray,
    R: FloatArray,
    omega: FloatArray,
    x_d: FloatArray,
    v_d: FloatArray,
    a_d: FloatArray,
    b1_d: FloatArray,
    params: QuadrotorParams,
    acceleration: FloatArray | None,
    acceleration_known: NDArray[np.bool_] | None,
) -> tuple[FloatArray, FloatArray]:
    """The body of :func:`se3_control_batch` on validated arrays: the expressions of :func:`se3_control`."""
    m = params.mass
    b3_body = R[:, :, 2]  # per row the strided column R[:, 2] of the scalar code
    e_x = position - x_d
    e_v = velocity - v_d
    force = m * (-params.k_x * e_x - params.k_v * e_v + params.gravity * _E3 + a_d)
    thrust = _dot_rows(force, b3_body)
    force_norm = _norm_rows(force)
    defined = force_norm > _DIRECTION_EPS
    safe_norm = np.where(defined, force_norm, 1.0)
    b3_d = force / safe_norm[:, np.newaxis]
    if params.desired_rate_feedforward:
        predicted = thrust[:, np.newaxis] * b3_body / m - params.gravity * _E3
        if acceleration is None:
            accel = predicted
        elif acceleration_known is None:
            accel = acceleration
        else:
            accel = np.where(acceleration_known[:, np.newaxis], acceleration, predicted)
        force_rate = m * (-params.k_x * e_v - params.k_v * (accel - a_d))
        b3_rate = force_rate / safe_norm[:, np.newaxis] - force * _dot_rows(force, force_rate)[
            :, np.newaxis
        ] / _cube_rows(safe_norm)[:, np.newaxis]
    else:
        b3_rate = np.zeros_like(force)
    if not defined.all():
        b3_d = np.where(defined[:, np.newaxis], b3_d, _E3)
        b3_rate = np.where(defined[:, np.newaxis], b3_rate, 0.0)
    R_d, R_d_rate = _desired_rotation_and_rate_rows(b3_d, b3_rate, b1_d, np.ascontiguousarray(R[:, :, 0]))
    R_d_T = _transpose_rows(R_d)
    R_T = _transpose_rows(R)
    omega_d = _vee_rows(R_d_T @ R_d_rate)
    omega_d_body = _matvec_rows(R_T @ R_d, omega_d)
    e_R = 0.5 * _vee_rows(R_d_T @ R - R_T @ R_d)
    e_omega = omega - omega_d_body
    inertia = np.asarray(params.inertia, dtype=float)
    moment = (
        -params.k_r * e_R
        - params.k_omega * e_omega
        + _cross_rows(omega, inertia * omega)
        - inertia * _cross_rows(omega, omega_d_body)
    )
    return thrust, moment


def limit_wrench_batch(
    thrust: FloatArray, moment: FloatArray, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`limit_wrench` of N drones: achievable f (N,) [N], M (N, 3) [N m, body], rotor thrusts (N, 4) [N].

    Row i equals ``limit_wrench(thrust[i], moment[i], params)`` bit for bit, desaturation
    (thrust clip, roll/pitch scaling, yaw clip) included.
    """
    n = _row_count("thrust", thrust, ())
    return _limit_wrench_rows(_rows("thrust", thrust, (n,)), _rows("moment", moment, (n, 3)), params)


def _limit_wrench_rows(
    thrust: FloatArray, moment: FloatArray, params: QuadrotorParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The body of :func:`limit_wrench_batch`, the operations of :func:`limit_wrench` row by row.

    Python's ``min(a, b)`` keeps a unless b < a and ``max(a, b)`` keeps a unless b > a; the
    ``np.where`` calls below spell out exactly that. The roll/pitch scale is the one place that
    takes a numpy minimum over the four rotors: a minimum is exact, and the only value it could
    return differently from the scalar loop, a zero of the other sign, becomes 0.0 through
    ``max(0.0, scale)`` either way.
    """
    f_max = params.rotor_max_thrust
    allocation, inverse = _allocation_and_inverse(params)
    clipped = np.where(thrust < 0.0, 0.0, thrust)  # max(thrust, 0.0)
    f = np.where(4.0 * f_max < clipped, 4.0 * f_max, clipped)  # min(., 4 f_max)
    collective = inverse[:, 0] * f[:, np.newaxis]
    tilt = _matvec_rows(inverse[:, 1:3], moment[:, :2])
    reach = collective + tilt
    with np.errstate(divide="ignore", invalid="ignore"):  # the divisions by zero are not selected
        candidates = np.where(
            (tilt > 0.0) & (reach > f_max),
            (f_max - collective) / tilt,
            np.where((tilt < 0.0) & (reach < 0.0), -collective / tilt, np.inf),
        )
    scale = candidates.min(axis=1)
    scale = np.where(scale < 1.0, scale, 1.0)  # min(1.0, ...)
    scale = np.where(scale > 0.0, scale, 0.0)  # max(0.0, scale)
    rotors = collective + scale[:, np.newaxis] * tilt
    yaw_column = inverse[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):  # columns with c = 0 are not selected
        to_zero = -rotors / yaw_column  # the yaw at which a rotor reaches 0
        to_max = (f_max - rotors) / yaw_column  # ... and f_max
    positive, negative = yaw_column > 0.0, yaw_column < 0.0
    lows = np.where(positive, to_zero, np.where(negative, to_max, -math.inf))
    highs = np.where(positive, to_max, np.where(negative, to_zero, math.inf))
    low, high = lows[:, 0], highs[:, 0]  # max(-inf, lows[0]) and min(inf, highs[0])
    for j in range(1, 4):
        low = np.where(lows[:, j] > low, lows[:, j], low)
        high = np.where(highs[:, j] < high, highs[:, j], high)
    demand = moment[:, 2]
    yaw = np.where(low > demand, low, demand)  # max(M_3, low)
    yaw = np.where(high < yaw, high, yaw)  # min(., high)
    yaw = np.where(low <= high, yaw, 0.0)
    rotors = np.clip(rotors + yaw_column * yaw[:, np.newaxis], 0.0, f_max)
    wrench = _matvec_rows(allocation, rotors)
    return np.ascontiguousarray(wrench[:, 0]), np.ascontiguousarray(wrench[:, 1:]), rotors
