"""The kinematic world: a second implementation of "everything else" around the agents, without pybullet.

Pure core (no rclpy, no message types, no pybullet): numpy, OpenCV and the flycam geometry helpers.
It is a :class:`flycam_world.core.world.WorldBase` like the pybullet world: the start state, the
sensors, the ground truth and the step bookkeeping are shared; this module only moves the drones and
draws the images. The one world node hosts it (``backend: kinematic``), so the unchanged agents fly
in it. See docs/SECOND_WORLD.md.

Model:

- The scene of SPEC 2 (:class:`~flycam_world.core.world.WorldBase`): N drones placed by Eq. 11,
  take-off yaw by the scenario's ``takeoff_yaw``, the target centre on its trajectory at height
  ``target_size / 2``.
- Drones are kinematic points. :meth:`KinematicWorld.apply` moves each drone to its goal (odometry
  frame + take-off point) in one control step, or, with ``lag_time_constant`` tau > 0 [s], along a
  first-order lag ``x(k+1) = g + exp(-dk / tau) (x(k) - g)``. The velocity is the displacement
  over dk [m/s, ENU]; the feed-forward velocity of the goal is not used. The attitude is level
  (roll = pitch = 0) with yaw = the heading of the goal's ``heading`` in the xy plane (kept when
  that is shorter than :data:`MIN_HEADING_NORM`); the angular velocity [rad/s, body] is the yaw
  change over dk about body z.
- Camera mount: :class:`flycam_world.core.mount.CameraMount`, as in the pybullet world (aimed at
  the target at k = 0, then ``locked``, ``follow`` or ``rigid``; the gimbal's report R_bc(k) is in
  each drone's reading). The camera centre is the drone position.
- ``"projection"`` camera mode: the ideal detector of :mod:`flycam_world.core.silhouette` (the
  centroid of the pixels the target covers, what the agents' detector finds in a rendered image).
  ``"rendered"``: :func:`render_view`, an RGB image drawn with OpenCV:
  a grey checker ground (one ray per pixel centre intersected with z = 0, luminance varied per
  checker cell, never red), a pale sky above the horizon, and the target as a pure red filled
  polygon: the convex hull (``cv2.convexHull``) of the 8 corners of the cube projected with
  ``geometry.project_points``, filled by a pixel-centre test (the pixels whose centres lie in the
  hull, as a renderer samples them), drawn only when all 8 corners are at least
  :data:`NEAR_CLIP_M` in front of the camera.
- Odometry and proximity readings, with the pybullet world's noise models and draw order
  (:class:`flycam_world.core.sensors.SensorNoise`).

Image conventions (geometry.py): centred coordinates u right, v down; pixel (col, row) has its
centre at ``u = col + 0.5 - W/2``, ``v = row + 0.5 - H/2``; row 0 is the top row.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray, rot_z
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.silhouette import NEAR_CLIP_M, target_mask
from flycam_world.core.world import DroneGoal, WorldBase, WorldConfig

__all__ = [
    "GROUND",
    "MIN_HEADING_NORM",
    "NEAR_CLIP_M",
    "SKY_RGB",
    "TARGET_RGB",
    "GroundLook",
    "KinematicWorld",
    "render_view",
]

#: colour of the target polygon (pure red, RGB uint8): saturated red for the agents' detector
TARGET_RGB = (255, 0, 0)
#: colour of rays that miss the ground (above the horizon): pale blue-grey, far from red
SKY_RGB = (180, 196, 214)


@dataclass(frozen=True)
class GroundLook:
    """How the kinematic world draws the ground: a grey checker, R = G = B (never red).

    Attributes:
        tile_m: side [m] of one checker square.
        dark_level, light_level: grey levels of the two checker colours.
        variation: relative luminance variation per square (a deterministic hash of its indices).
    """

    tile_m: float = 2.0
    dark_level: float = 100.0
    light_level: float = 150.0
    variation: float = 0.2


GROUND = GroundLook()
#: a goal heading shorter than this (xy plane) keeps the current yaw
MIN_HEADING_NORM = 1e-9
_HASH_X = 73856093
_HASH_Y = 19349663
_HASH_LEVELS = 256


def _ground_levels(x: FloatArray, y: FloatArray) -> FloatArray:
    """Grey level of the ground at world (x, y) [m]: checker squares with a per-square luminance hash."""
    ix = np.floor(x / GROUND.tile_m).astype(np.int64)
    iy = np.floor(y / GROUND.tile_m).astype(np.int64)
    base = np.where((ix + iy) % 2 == 0, GROUND.dark_level, GROUND.light_level)
    hashed = ((ix * _HASH_X) ^ (iy * _HASH_Y)) % _HASH_LEVELS
    factor = 1.0 + GROUND.variation * (hashed / (_HASH_LEVELS - 1) - 0.5)
    return np.asarray(base * factor, dtype=float)


def render_view(
    camera_position: FloatArray,
    camera_rotation: FloatArray,
    focal_px: float,
    image_size: int,
    target_position: FloatArray,
    target_size: float,
) -> NDArray[np.uint8]:
    """RGB uint8 (H, W, 3) image of a pinhole camera: grey checker ground, sky, red target polygon.

    Args:
        camera_position: camera centre [m], world frame.
        camera_rotation: optical-to-world rotation (3, 3).
        focal_px: focal length [px].
        image_size: W = H [px].
        target_position: centre [m], world frame, of the cube of side ``target_size`` [m].
        target_size: side [m] of the cube.
    """
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size <= 0:
        raise ValueError(f"render_view: image_size must be a positive integer [px], got {image_size!r}")
    if not (math.isfinite(focal_px) and focal_px > 0.0):
        raise ValueError(f"render_view: focal_px must be a positive finite number [px], got {focal_px!r}")
    eye = np.asarray(camera_position, dtype=float)
    rotation = np.asarray(camera_rotation, dtype=float)
    centres = np.arange(image_size, dtype=float) + 0.5 - image_size / 2.0
    u, v = np.meshgrid(centres, centres)  # row index = v, column index = u
    rays_optical = np.stack([u, v, np.full_like(u, focal_px)], axis=-1)
    rays = rays_optical @ rotation.T  # optical -> world directions, (H, W, 3)
    image = np.empty((image_size, image_size, 3), dtype=np.uint8)
    image[:] = np.array(SKY_RGB, dtype=np.uint8)
    down = rays[..., 2] < 0.0
    if eye[2] > 0.0 and np.any(down):
        scale = -eye[2] / rays[..., 2][down]
        levels = _ground_levels(eye[0] + scale * rays[..., 0][down], eye[1] + scale * rays[..., 1][down])
        image[down] = np.clip(np.rint(levels), 0, 255).astype(np.uint8)[:, None]
    mask = target_mask(target_position, target_size, eye, rotation, focal_px, image_size)
    image[mask] = np.array(TARGET_RGB, dtype=np.uint8)
    return image


def _wrap_angle(angle: float) -> float:
    """``angle`` [rad] wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


class KinematicWorld(WorldBase):
    """N kinematic flying cameras around a moving target; no physics engine (module docstring).

    Args:
        config: the scenario (``physics_substeps`` and ``wind`` have no meaning here).
        lag_time_constant: tau [s] of the first-order lag towards the goal, >= 0; 0 puts the drone
            on its goal at the end of every step.
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.
    """

    def __init__(
        self, config: WorldConfig, *, lag_time_constant: float = 0.0,
        neighbour_map: Mapping[int, tuple[int, ...]] | None = None,
    ) -> None:
        tau = lag_time_constant
        if isinstance(tau, bool) or not isinstance(tau, int | float) or not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"KinematicWorld: lag_time_constant must be a finite number >= 0 [s], got {tau!r}")
        self.lag_time_constant = float(tau)
        self._keep = math.exp(-config.control_period / tau) if tau else 0.0
        self._positions: dict[int, FloatArray] = {}
        self._velocities: dict[int, FloatArray] = {}
        self._yaws: dict[int, float] = {}
        self._yaw_rates: dict[int, float] = {}
        super().__init__(config, neighbour_map=neighbour_map)

    def body_rotation(self, agent_id: int) -> FloatArray:
        """Body-to-world rotation (3, 3) of drone ``agent_id``: level, at its current yaw."""
        return rot_z(self._yaws[agent_id])

    # ------------------------------------------------------------------ WorldBase hooks
    def _create_drone(self, agent_id: int, position: FloatArray, yaw: float, velocity: FloatArray) -> RigidBodyState:
        self._positions[agent_id] = position.copy()
        self._velocities[agent_id] = velocity.copy()
        self._yaws[agent_id] = yaw
        self._yaw_rates[agent_id] = 0.0
        return self._state(agent_id)

    def _state(self, agent_id: int) -> RigidBodyState:
        return RigidBodyState(
            position=self._positions[agent_id], velocity=self._velocities[agent_id],
            rotation=self.body_rotation(agent_id), angular_velocity=np.array([0.0, 0.0, self._yaw_rates[agent_id]]),
        )

    def _read_states(self) -> dict[int, RigidBodyState]:
        return {i: self._state(i) for i in self.agent_ids}

    def _fly(self, goals: Mapping[int, DroneGoal]) -> None:
        """Move every drone one control step towards its goal (odometry frame + take-off point)."""
        dt = self.config.control_period
        for i in self.agent_ids:
            goal = goals[i]
            target = self.takeoff_points[i] + goal.position
            new_position = target + self._keep * (self._positions[i] - target)
            self._velocities[i] = (new_position - self._positions[i]) / dt
            self._positions[i] = new_position
            heading_xy = float(np.hypot(goal.heading[0], goal.heading[1]))
            old_yaw = self._yaws[i]
            if heading_xy >= MIN_HEADING_NORM:
                self._yaws[i] = math.atan2(float(goal.heading[1]), float(goal.heading[0]))
            self._yaw_rates[i] = _wrap_angle(self._yaws[i] - old_yaw) / dt

    def _render(self, agent_id: int, camera_position: FloatArray, camera_rotation: FloatArray) -> NDArray[np.uint8]:
        cfg = self.config
        target = self.trajectory.position[self._step].copy()
        return render_view(camera_position, camera_rotation, self.focal_px, cfg.image_size, target, cfg.target_size)
