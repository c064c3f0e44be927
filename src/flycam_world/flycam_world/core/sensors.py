"""On-board sensors of the simulated drones: odometry and the proximity (relative position) sensor.

- Odometry (SPEC 1): position in the drone's own odometry frame (origin at its take-off point,
  axes parallel to ENU) = world position - take-off point + drift; attitude quaternion
  (x, y, z, w) body to world; linear velocity [m/s] in ENU axes; angular velocity [rad/s] in
  the body frame. The drift is a 3-D random walk with std ``odometry_drift * sqrt(dk)`` [m]
  per step per axis (``odometry_drift`` in m/sqrt(s)).
- Proximity sensor: for each neighbour j of drone i, ``r_ij = x_j - x_i`` [m, ENU axes]
  (from drone i to drone j), plus Gaussian noise of std ``proximity_noise`` [m] per axis.

Randomness (:class:`SensorNoise`): one generator per agent,
``np.random.default_rng([seed, 1000 + agent_id])``, drawn in a fixed order whatever the
standard deviations (zero included), so runs stay comparable across noise levels: when the
world reaches step k, for every agent in increasing id order, first (k > 0 only) 3 normals for
the drift increment, then 3 normals per neighbour in the order of its neighbour tuple.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray, matrix_to_quat

from .se3 import RigidBodyState

__all__ = [
    "SEED_AGENT_OFFSET",
    "Odometry",
    "SensorNoise",
    "odometry_from_state",
    "proximity_readings",
]

#: the per-agent generator is default_rng([seed, SEED_AGENT_OFFSET + agent_id])
SEED_AGENT_OFFSET = 1000


@dataclass(frozen=True)
class Odometry:
    """Odometry of one drone.

    Attributes:
        position: [m], the drone's odometry frame (origin at take-off, ENU axes), shape (3,).
        orientation: quaternion (x, y, z, w), body to world (ENU), w >= 0, shape (4,).
        linear_velocity: [m/s], ENU axes, shape (3,).
        angular_velocity: [rad/s], body frame, shape (3,).
    """

    position: FloatArray
    orientation: FloatArray
    linear_velocity: FloatArray
    angular_velocity: FloatArray


def odometry_from_state(state: RigidBodyState, origin: FloatArray, drift: FloatArray | None = None) -> Odometry:
    """Odometry of a drone in ``state`` whose odometry origin (take-off point) is ``origin`` [m, world].

    ``drift`` [m, ENU axes] is added to the position (default none).
    """
    position = state.position - np.asarray(origin, dtype=float)
    if drift is not None:
        position = position + np.asarray(drift, dtype=float)
    return Odometry(
        position=position,
        orientation=matrix_to_quat(state.rotation),
        linear_velocity=state.velocity.copy(),
        angular_velocity=state.angular_velocity.copy(),
    )


def proximity_readings(
    agent_id: int,
    positions: Mapping[int, FloatArray],
    neighbour_ids: Sequence[int],
    noise: Mapping[int, FloatArray] | None = None,
) -> dict[int, FloatArray]:
    """Relative positions ``{j: r_ij = x_j - x_i (+ noise_j)}`` [m, ENU axes] of agent i's neighbours.

    Args:
        agent_id: i.
        positions: world positions [m] of (at least) i and its neighbours, keyed by agent id.
        neighbour_ids: the neighbours j of i, in the order of the returned dict.
        noise: optional additive noise [m] per neighbour id.

    Raises ``ValueError`` if an id is missing from ``positions`` or i lists itself.
    """
    if agent_id not in positions:
        raise ValueError(f"proximity_readings: no position for agent {agent_id}")
    own = np.asarray(positions[agent_id], dtype=float)
    out: dict[int, FloatArray] = {}
    for j in neighbour_ids:
        if j == agent_id:
            raise ValueError(f"proximity_readings: agent {agent_id} lists itself as a neighbour")
        if j not in positions:
            raise ValueError(f"proximity_readings: no position for neighbour {j} of agent {agent_id}")
        reading = np.asarray(positions[j], dtype=float) - own
        if noise is not None and j in noise:
            reading = reading + np.asarray(noise[j], dtype=float)
        out[j] = reading
    return out


class SensorNoise:
    """Seeded odometry drift and proximity noise of all agents, in a fixed draw order.

    Args:
        seed: the world seed.
        neighbour_map: ``{agent_id: tuple of neighbour ids}``; its keys are the agents.
        proximity_std: std [m] of the proximity noise per axis (>= 0).
        drift_std: random-walk intensity of the odometry drift [m/sqrt(s)] (>= 0).
        control_period: dk [s].

    The noise of step 0 is drawn at construction; :meth:`advance` draws the next step's.
    """

    def __init__(
        self,
        seed: int,
        neighbour_map: Mapping[int, Sequence[int]],
        *,
        proximity_std: float,
        drift_std: float,
        control_period: float,
    ) -> None:
        for name, value in (("proximity_std", proximity_std), ("drift_std", drift_std)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SensorNoise.{name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(control_period) and control_period > 0.0):
            raise ValueError(f"SensorNoise.control_period must be positive, got {control_period!r}")
        self._neighbours = {i: tuple(neighbour_map[i]) for i in sorted(neighbour_map)}
        self._proximity_std = float(proximity_std)
        self._drift_step_std = float(drift_std) * math.sqrt(control_period)
        self._rngs = {i: np.random.default_rng([int(seed), SEED_AGENT_OFFSET + i]) for i in self._neighbours}
        self._drift = {i: np.zeros(3) for i in self._neighbours}
        self._proximity: dict[int, dict[int, FloatArray]] = {}
        self._step = 0
        self._draw(first=True)

    @property
    def step(self) -> int:
        """The step whose noise is current."""
        return self._step

    def _draw(self, *, first: bool) -> None:
        for i, neighbours in self._neighbours.items():
            rng = self._rngs[i]
            if not first:
                self._drift[i] = self._drift[i] + self._drift_step_std * rng.standard_normal(3)
            self._proximity[i] = {j: self._proximity_std * rng.standard_normal(3) for j in neighbours}

    def advance(self) -> None:
        """Draw the noise of the next step (drift increment, then proximity noise, per agent)."""
        self._draw(first=False)
        self._step += 1

    def drift(self, agent_id: int) -> FloatArray:
        """Accumulated odometry drift [m, ENU axes] of an agent at the current step."""
        return self._drift[agent_id].copy()

    def proximity_noise(self, agent_id: int) -> dict[int, FloatArray]:
        """Proximity noise [m] per neighbour id of an agent at the current step."""
        return {j: n.copy() for j, n in self._proximity[agent_id].items()}
