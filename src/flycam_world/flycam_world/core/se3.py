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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flycam_agent.geometry import FloatArray

__all__ = [
    "QUADROTOR_CONFIGURATIONS",
    "QuadrotorParams",
    "RigidBodyState",
    "allocation_matrix",
    "desired_rotation",
    "desired_rotation_and_rate",
    "limit_wrench",
    "mix",
    "se3_control",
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
