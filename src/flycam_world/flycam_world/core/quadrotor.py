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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.geometry import FloatArray, matrix_to_quat, quat_to_matrix, rot_z
from flycam_world.core._pybullet import p

from .se3 import QuadrotorParams, RigidBodyState, limit_wrench, se3_control

__all__ = [
    "DEFAULT_BODY_HALF_EXTENTS_M",
    "Quadrotor",
    "TrackingSetpoint",
    "configure_physics",
    "physics_period",
    "run_control_step",
    "substeps_for_rate",
]

#: half sizes [m] of the box body (x, y, z), body frame; only used for the (disabled) collision shape
DEFAULT_BODY_HALF_EXTENTS_M = (0.35, 0.35, 0.06)
#: relative tolerance when checking that the physics rate is a whole multiple of the control rate
_RATE_TOLERANCE = 1e-9
_GRAVITY_M_S2 = 9.81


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
        after each step).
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
) -> None:
    """Advance the client by one control step: ``physics_substeps`` controlled pybullet steps.

    The client's fixed time step must already be ``control_period / physics_substeps``
    (:func:`configure_physics`). ``wind_force`` [N, world] acts on every drone.
    """
    if len(drones) != len(setpoints):
        raise ValueError(f"run_control_step: {len(drones)} drones but {len(setpoints)} setpoints")
    sub_dt = physics_period(control_period, physics_substeps)
    wind = np.zeros(3) if wind_force is None else np.asarray(wind_force, dtype=float)
    if wind.shape != (3,) or not np.all(np.isfinite(wind)):
        raise ValueError(f"wind force must be a finite 3-vector [N], got {wind_force!r}")
    for j in range(physics_substeps):
        elapsed = j * sub_dt
        for drone, setpoint in zip(drones, setpoints, strict=True):
            drone.apply_control(setpoint.reference_at(elapsed, control_period), setpoint, wind, sub_dt)
        p.stepSimulation(physicsClientId=client_id)
