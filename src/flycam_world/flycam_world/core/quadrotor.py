"""Rigid-body quadrotor dynamics in pybullet, flown by the SE(3) controller of :mod:`.se3`.

Each drone is a pybullet multibody: a box collision shape (collisions disabled: drones never
touch each other, the ground or the target) with mass m and the diagonal inertia J of
:class:`~.se3.QuadrotorParams` set through ``changeDynamics(localInertiaDiagonal=...)``, the
centre of mass at the base frame origin, and zero linear/angular damping. It has no visual
shape, so no camera ever sees a drone (nor its own body, the camera sits at its centre).

Every pybullet call passes ``physicsClientId``, so several worlds can live in one process.
One control step of length dk runs ``physics_substeps`` pybullet steps; in every sub-step the
controller is evaluated on the current state, its wrench goes through the rotor limits
(:func:`~.se3.limit_wrench`), and the thrust ``f R e3`` (plus an optional wind force) is
applied at the centre of mass and the moment ``R M`` as a torque, both in WORLD_FRAME
(pybullet's LINK_FRAME torque for the base is unreliable in some versions).

:func:`run_control_step` evaluates the controller of all drones at once on (N, 3) arrays
(:func:`~.se3.se3_control_batch`, :func:`~.se3.limit_wrench_batch`): the same numbers bit for
bit as :meth:`Quadrotor.apply_control` drone by drone, which stays the specification and is
what ``vectorised=False`` (or :data:`VECTORISED_CONTROL` = False) runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.geometry import FloatArray, matrix_to_quat, quat_to_matrix, rot_z
from flycam_world.core._pybullet import p

from .se3 import (
    QuadrotorParams,
    RigidBodyState,
    _limit_wrench_rows,
    _matvec_rows,
    _se3_control_rows,
    _transpose_rows,
    limit_wrench,
    se3_control,
)

__all__ = [
    "DEFAULT_BODY_HALF_EXTENTS_M",
    "VECTORISED_CONTROL",
    "Quadrotor",
    "TrackingSetpoint",
    "configure_physics",
    "physics_period",
    "rotations_of_quaternions",
    "run_control_step",
    "substeps_for_rate",
]

#: half sizes [m] of the box body (x, y, z), body frame; only used for the (disabled) collision shape
DEFAULT_BODY_HALF_EXTENTS_M = (0.35, 0.35, 0.06)
#: relative tolerance when checking that the physics rate is a whole multiple of the control rate
_RATE_TOLERANCE = 1e-9
_GRAVITY_M_S2 = 9.81
#: default of :func:`run_control_step`: all drones' controllers at once (True) or one drone at a
#: time through :meth:`Quadrotor.apply_control` (False); both give the same numbers bit for bit
VECTORISED_CONTROL = True


def physics_period(control_period: float, physics_substeps: int) -> float:
    """Physics time step [s] = ``control_period / physics_substeps``, after validating both."""
    if not (math.isfinite(control_period) and control_period > 0.0):
        raise ValueError(f"control period must be a positive finite number of seconds, got {control_period!r}")
    if isinstance(physics_substeps, bool) or not isinstance(physics_substeps, int) or physics_substeps < 1:
        raise ValueError(f"physics_substeps must be an integer >= 1, got {physics_substeps!r}")
    return control_period / physics_substeps


def substeps_for_rate(control_period: float, physics_rate_hz: float) -> int:
    """Number of physics sub-steps per control step for a physics rate [Hz].

    Raises ``ValueError`` unless ``control_period * physics_rate_hz`` is a whole number
    (e.g. 0.04 s at 250 Hz -> 10).
    """
    if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0.0):
        raise ValueError(f"physics rate must be a positive finite number of Hz, got {physics_rate_hz!r}")
    ratio = control_period * physics_rate_hz
    whole = round(ratio)
    if whole < 1 or abs(ratio - whole) > _RATE_TOLERANCE * max(1.0, ratio):
        raise ValueError(
            f"physics rate {physics_rate_hz} Hz is not a whole multiple of the control rate "
            f"{1.0 / control_period} Hz (ratio {ratio})"
        )
    physics_period(control_period, whole)
    return whole


def configure_physics(client_id: int, time_step: float, gravity: float = _GRAVITY_M_S2) -> None:
    """Set gravity (-z) [m/s^2] and the fixed physics time step [s] of a pybullet client."""
    p.setGravity(0.0, 0.0, -gravity, physicsClientId=client_id)
    p.setPhysicsEngineParameter(fixedTimeStep=time_step, numSubSteps=0, physicsClientId=client_id)


@dataclass(frozen=True)
class TrackingSetpoint:
    """Reference of the SE(3) controller over one control step, world frame.

    Attributes:
        position: x_g [m], world frame: where the drone should be at the END of the step.
        velocity: feed-forward velocity v [m/s], world frame (ENU).
        heading: desired body x axis b1_d (world frame, any non-zero length).
        acceleration: feed-forward acceleration [m/s^2], world frame (default zero).

    During the step the position reference moves along the feed-forward velocity and reaches
    ``position`` at the end: at time s in [0, dk) after the start of the step the controller
    tracks ``position - velocity * (dk - s)``. A drone that is already moving at ``velocity``
    and is on the line towards ``position`` therefore sees no position error.
    """

    position: FloatArray
    velocity: FloatArray
    heading: FloatArray
    acceleration: FloatArray | None = None

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "heading"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"TrackingSetpoint.{name} must be a finite 3-vector, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        acc = np.zeros(3) if self.acceleration is None else np.asarray(self.acceleration, dtype=float)
        if acc.shape != (3,) or not np.all(np.isfinite(acc)):
            raise ValueError(f"TrackingSetpoint.acceleration must be a finite 3-vector, got {self.acceleration!r}")
        object.__setattr__(self, "acceleration", acc)

    def reference_at(self, elapsed: float, control_period: float) -> FloatArray:
        """Position reference [m, world] ``elapsed`` seconds after the start of the step."""
        return self.position - self.velocity * (control_period - elapsed)


class Quadrotor:
    """One quadrotor body in a pybullet client.

    Args:
        client_id: pybullet physics client.
        params: mass, inertia and controller gains.
        position: initial centre of mass [m], world frame.
        yaw: initial heading [rad] of the body x axis about world z (roll = pitch = 0).
        velocity: initial linear velocity [m/s], world frame.
        half_extents: box half sizes [m], body frame.
    """

    def __init__(
        self,
        client_id: int,
        params: QuadrotorParams,
        *,
        position: FloatArray,
        yaw: float = 0.0,
        velocity: FloatArray | None = None,
        half_extents: tuple[float, float, float] = DEFAULT_BODY_HALF_EXTENTS_M,
    ) -> None:
        pos = np.asarray(position, dtype=float)
        vel = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"Quadrotor position must be a finite 3-vector, got {position!r}")
        if vel.shape != (3,) or not np.all(np.isfinite(vel)):
            raise ValueError(f"Quadrotor velocity must be a finite 3-vector, got {velocity!r}")
        if not math.isfinite(yaw):
            raise ValueError(f"Quadrotor yaw must be finite, got {yaw!r}")
        self.client_id = client_id
        self.params = params
        collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=client_id)
        quat = matrix_to_quat(rot_z(yaw))
        self.body_id = p.createMultiBody(
            baseMass=params.mass,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=-1,
            basePosition=pos.tolist(),
            baseOrientation=quat.tolist(),
            baseInertialFramePosition=[0.0, 0.0, 0.0],
            physicsClientId=client_id,
        )
        p.changeDynamics(
            self.body_id,
            -1,
            mass=params.mass,
            localInertiaDiagonal=list(params.inertia),
            linearDamping=0.0,
            angularDamping=0.0,
            physicsClientId=client_id,
        )
        p.setCollisionFilterGroupMask(self.body_id, -1, 0, 0, physicsClientId=client_id)
        p.resetBaseVelocity(self.body_id, vel.tolist(), [0.0, 0.0, 0.0], physicsClientId=client_id)
        self.last_rotor_thrusts: FloatArray = np.full(4, params.weight / 4.0)
        self._previous_velocity: FloatArray | None = None

    def state(self) -> RigidBodyState:
        """Current state: world position/velocity, body-to-world rotation, body angular velocity."""
        pos, quat = p.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client_id)
        lin, ang = p.getBaseVelocity(self.body_id, physicsClientId=self.client_id)
        rotation = quat_to_matrix(quat)
        return RigidBodyState(
            position=np.array(pos, dtype=float),
            velocity=np.array(lin, dtype=float),
            rotation=rotation,
            angular_velocity=rotation.T @ np.array(ang, dtype=float),
        )

    def apply_control(
        self, setpoint_position: FloatArray, setpoint: TrackingSetpoint, wind_force: FloatArray, time_step: float
    ) -> None:
        """Evaluate the SE(3) controller on the current state and apply its limited wrench.

        ``setpoint_position`` [m, world] is the position reference of this sub-step; the
        velocity, acceleration and heading come from ``setpoint``. ``wind_force`` [N, world]
        is added at the centre of mass. ``time_step`` [s] is the physics step, used to
        estimate the acceleration (what an IMU gives) from the velocity of the previous call.
        Must be called before every ``stepSimulation`` (pybullet clears external forces
        after each step). This is the specification of one drone's update; the vectorised
        :func:`run_control_step` gives the same numbers for all drones at once.
        """
        state = self.state()
        feedforward = np.zeros(3) if setpoint.acceleration is None else setpoint.acceleration
        measured = None
        if self._previous_velocity is not None:
            measured = (state.velocity - self._previous_velocity) / time_step
        self._previous_velocity = state.velocity
        thrust, moment = se3_control(
            state,
            setpoint_position,
            setpoint.velocity,
            feedforward,
            setpoint.heading,
            self.params,
            acceleration=measured,
        )
        thrust, moment, rotors = limit_wrench(thrust, moment, self.params)
        self.last_rotor_thrusts = rotors
        force_world = thrust * state.rotation[:, 2] + wind_force
        torque_world = state.rotation @ moment
        p.applyExternalForce(
            self.body_id,
            -1,
            force_world.tolist(),
            state.position.tolist(),
            p.WORLD_FRAME,
            physicsClientId=self.client_id,
        )
        p.applyExternalTorque(self.body_id, -1, torque_world.tolist(), p.WORLD_FRAME, physicsClientId=self.client_id)


def run_control_step(
    client_id: int,
    drones: Sequence[Quadrotor],
    setpoints: Sequence[TrackingSetpoint],
    *,
    control_period: float,
    physics_substeps: int,
    wind_force: FloatArray | None = None,
    vectorised: bool | None = None,
) -> None:
    """Advance the client by one control step: ``physics_substeps`` controlled pybullet steps.

    The client's fixed time step must already be ``control_period / physics_substeps``
    (:func:`configure_physics`). ``wind_force`` [N, world] acts on every drone.
    ``vectorised`` (default :data:`VECTORISED_CONTROL`): evaluate the controllers of all
    drones at once; the result is the same bit for bit as :meth:`Quadrotor.apply_control`
    drone by drone (False). Drones with different :class:`~.se3.QuadrotorParams` are always
    flown one at a time.
    """
    if len(drones) != len(setpoints):
        raise ValueError(f"run_control_step: {len(drones)} drones but {len(setpoints)} setpoints")
    sub_dt = physics_period(control_period, physics_substeps)
    wind = np.zeros(3) if wind_force is None else np.asarray(wind_force, dtype=float)
    if wind.shape != (3,) or not np.all(np.isfinite(wind)):
        raise ValueError(f"wind force must be a finite 3-vector [N], got {wind_force!r}")
    if vectorised is None:
        vectorised = VECTORISED_CONTROL
    if vectorised and drones and all(d.params == drones[0].params for d in drones):
        _run_control_step_vectorised(client_id, drones, setpoints, control_period, physics_substeps, sub_dt, wind)
        return
    for j in range(physics_substeps):
        elapsed = j * sub_dt
        for drone, setpoint in zip(drones, setpoints, strict=True):
            drone.apply_control(setpoint.reference_at(elapsed, control_period), setpoint, wind, sub_dt)
        p.stepSimulation(physicsClientId=client_id)


def rotations_of_quaternions(quaternions: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3), body to world, of unit quaternions (N, 4) (x, y, z, w).

    Row i equals ``quat_to_matrix(quaternions[i])`` bit for bit (the same normalisation and
    products). Raises ``ValueError`` for a non-finite or zero quaternion.
    """
    q = np.asarray(quaternions, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"quaternions must have shape (N, 4), got {q.shape}")
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    bad = ~(np.isfinite(norm) & (norm >= 1e-12))
    if bad.any():
        raise ValueError(f"quaternions of rows {np.flatnonzero(bad).tolist()} are not finite non-zero rotations")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    rotation = np.empty((q.shape[0], 3, 3))
    rotation[:, 0, 0] = 1 - 2 * (y * y + z * z)
    rotation[:, 0, 1] = 2 * (x * y - z * w)
    rotation[:, 0, 2] = 2 * (x * z + y * w)
    rotation[:, 1, 0] = 2 * (x * y + z * w)
    rotation[:, 1, 1] = 1 - 2 * (x * x + z * z)
    rotation[:, 1, 2] = 2 * (y * z - x * w)
    rotation[:, 2, 0] = 2 * (x * z - y * w)
    rotation[:, 2, 1] = 2 * (y * z + x * w)
    rotation[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return rotation


def _run_control_step_vectorised(
    client_id: int,
    drones: Sequence[Quadrotor],
    setpoints: Sequence[TrackingSetpoint],
    control_period: float,
    physics_substeps: int,
    sub_dt: float,
    wind: FloatArray,
) -> None:
    """:func:`run_control_step` with the controllers of all drones evaluated at once.

    Per sub-step: two pybullet reads per drone, the controller and rotor limits on (N, 3)
    arrays, two pybullet applies per drone, one ``stepSimulation``. The expressions are those
    of :meth:`Quadrotor.apply_control` and :meth:`Quadrotor.state` row by row.
    """
    params = drones[0].params
    bodies = [(d.body_id, d.client_id) for d in drones]
    goal_position = np.array([sp.position for sp in setpoints])
    goal_velocity = np.array([sp.velocity for sp in setpoints])
    goal_accel = np.array([np.zeros(3) if sp.acceleration is None else sp.acceleration for sp in setpoints])
    heading = np.array([sp.heading for sp in setpoints])
    known = np.array([d._previous_velocity is not None for d in drones])
    previous = np.array([np.zeros(3) if d._previous_velocity is None else d._previous_velocity for d in drones])
    world_frame = p.WORLD_FRAME
    get_pose, get_velocity = p.getBasePositionAndOrientation, p.getBaseVelocity
    apply_force, apply_torque = p.applyExternalForce, p.applyExternalTorque
    rotors = np.empty((len(drones), 4))
    velocity = previous
    for j in range(physics_substeps):
        elapsed = j * sub_dt
        positions = []
        rows = []
        for body, cid in bodies:
            position_j, quaternion = get_pose(body, cid)
            linear, angular = get_velocity(body, cid)
            positions.append(position_j)
            rows.append(position_j + quaternion + linear + angular)
        state = np.array(rows, dtype=float)  # (N, 13): position, quaternion (x, y, z, w), velocity, angular velocity
        if not np.all(np.isfinite(state)):
            raise ValueError("run_control_step: pybullet returned a non-finite drone state")
        position, velocity, angular_world = state[:, 0:3], state[:, 7:10], state[:, 10:13]
        rotation = rotations_of_quaternions(state[:, 3:7])
        angular_velocity = _matvec_rows(_transpose_rows(rotation), angular_world)
        measured = (velocity - previous) / sub_dt
        reference = goal_position - goal_velocity * (control_period - elapsed)
        thrust, moment = _se3_control_rows(
            position, velocity, rotation, angular_velocity, reference, goal_velocity, goal_accel, heading, params,
            measured, None if known.all() else known,
        )
        thrust, moment, rotors = _limit_wrench_rows(thrust, moment, params)
        previous = velocity
        known = np.ones(len(drones), dtype=bool)
        force_world = (thrust[:, np.newaxis] * rotation[:, :, 2] + wind).tolist()
        torque_world = _matvec_rows(rotation, moment).tolist()
        for (body, cid), force, at, torque in zip(bodies, force_world, positions, torque_world, strict=True):
            apply_force(body, -1, force, at, world_frame, cid)
            apply_torque(body, -1, torque, world_frame, cid)
        p.stepSimulation(physicsClientId=client_id)
    for i, drone in enumerate(drones):
        drone.last_rotor_thrusts = rotors[i].copy()
        drone._previous_velocity = velocity[i].copy()
