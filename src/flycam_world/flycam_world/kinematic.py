"""The kinematic world: a second implementation of "everything else" around the agents, without pybullet.

Pure core (no rclpy, no message types, no pybullet): numpy, OpenCV and the flycam geometry helpers.
:mod:`flycam_world.kinematic_node` is its ROS adapter; it honours the same topic contract
(docs/INTERFACES.md) as the pybullet world node, so the unchanged agents fly in it. See
docs/SECOND_WORLD.md.

Model:

- The scene of SPEC 2: N drones placed by Eq. 11 (:func:`formation_positions`), take-off yaw by
  the scenario's ``takeoff_yaw`` (:func:`takeoff_yaw`), the target centre on its trajectory at
  height ``target_size / 2`` (:func:`flycam_world.core.trajectories.load_trajectory`).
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

from flycam_agent.core.formation import ring_neighbours
from flycam_agent.geometry import (
    FloatArray,
    focal_length_px,
    matrix_to_quat,
    rot_z,
)
from flycam_agent.scenario import Scenario
from flycam_world.core.mount import CAMERA_MOUNTS, CameraMount
from flycam_world.core.sensors import Odometry, SensorNoise, proximity_readings
from flycam_world.core.silhouette import NEAR_CLIP_M, TargetSilhouette, ideal_detection, target_mask
from flycam_world.core.trajectories import CONTROL_PERIOD_S, Trajectory, load_trajectory

__all__ = [
    "CAMERA_MODES",
    "GROUND_TILE_M",
    "MIN_HEADING_NORM",
    "NEAR_CLIP_M",
    "SKY_RGB",
    "TAKEOFF_YAWS",
    "TARGET_RGB",
    "DroneReading",
    "KinematicConfig",
    "KinematicGoal",
    "KinematicObservation",
    "KinematicTruth",
    "KinematicWorld",
    "formation_positions",
    "kinematic_config",
    "render_view",
    "takeoff_yaw",
]

CAMERA_MODES = ("rendered", "projection")
TAKEOFF_YAWS = ("velocity", "target")

#: colour of the target polygon (pure red, RGB uint8): saturated red for the agents' detector
TARGET_RGB = (255, 0, 0)
#: colour of rays that miss the ground (above the horizon): pale blue-grey, far from red
SKY_RGB = (180, 196, 214)
#: side [m] of one ground checker square
GROUND_TILE_M = 2.0
#: grey levels (R = G = B) of the two checker colours
GROUND_DARK_LEVEL = 100.0
GROUND_LIGHT_LEVEL = 150.0
#: relative luminance variation per checker square (a deterministic hash of the square's indices)
GROUND_VARIATION = 0.2
#: a goal heading shorter than this (xy plane) keeps the current yaw
MIN_HEADING_NORM = 1e-9
_PERIOD_TOLERANCE_S = 1e-9
_MIN_DRONES = 3
_HASH_X = 73856093
_HASH_Y = 19349663
_HASH_LEVELS = 256


def _check_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"KinematicConfig.{name} must be a positive finite number, got {value!r}")


def _check_non_negative(name: str, value: float) -> None:
    if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"KinematicConfig.{name} must be a finite number >= 0, got {value!r}")


def _check_int(name: str, value: int, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"KinematicConfig.{name} must be an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True)
class KinematicConfig:
    """Scenario of the kinematic world (defaults: SPEC 2, paper Sec. VI).

    Attributes:
        n_cameras: N, number of flying cameras (>= 3).
        trajectory: "LT", "ST", "T1", "T2" or the path of a trajectory CSV.
        formation_radius: L [m] of Eq. 11.
        altitude: A [m] of Eq. 11.
        start_speed: initial speed [m/s] of every drone along world +x.
        image_size: W = H [px].
        angle_of_view: phi [rad] (both axes).
        control_period: dk [s]; must match the trajectory's sample spacing (0.04 s).
        camera_mode: "rendered" (OpenCV images) or "projection" (exact target projection).
        target_size: side [m] of the red target cube.
        proximity_noise: std [m] per axis of the proximity sensor noise.
        odometry_drift: odometry random-walk intensity [m/sqrt(s)] per axis.
        neighbours: k ring neighbours per drone (even, 2 <= k < N).
        seed: seed of the sensor noise (>= 0).
        steps: control steps to run; 0 means the trajectory's full length.
        takeoff_yaw: body heading at k = 0: "velocity" (along the start velocity, +x when it is
            zero) or "target" (towards the formation centre).
        lag_time_constant: tau [s] of the first-order lag towards the goal; 0 puts the drone on
            its goal at the end of every step.
        camera_mount: "locked", "follow" or "rigid" (flycam_world.core.mount).
    """

    n_cameras: int = 6
    trajectory: str = "LT"
    formation_radius: float = 15.0
    altitude: float = 10.0
    start_speed: float = 2.0
    image_size: int = 100
    angle_of_view: float = math.pi / 5.0
    control_period: float = CONTROL_PERIOD_S
    camera_mode: str = "rendered"
    target_size: float = 1.0
    proximity_noise: float = 0.0
    odometry_drift: float = 0.0
    neighbours: int = 2
    seed: int = 0
    steps: int = 0
    takeoff_yaw: str = "velocity"
    lag_time_constant: float = 0.0
    camera_mount: str = "locked"

    def __post_init__(self) -> None:
        _check_int("n_cameras", self.n_cameras, _MIN_DRONES)
        if not isinstance(self.trajectory, str) or not self.trajectory:
            raise ValueError(f"KinematicConfig.trajectory must be a trajectory name or a path, got {self.trajectory!r}")
        for name in ("formation_radius", "altitude", "control_period", "target_size"):
            _check_positive(name, getattr(self, name))
        for name in ("start_speed", "proximity_noise", "odometry_drift", "lag_time_constant"):
            _check_non_negative(name, getattr(self, name))
        _check_int("image_size", self.image_size, 1)
        if not (isinstance(self.angle_of_view, int | float) and 0.0 < self.angle_of_view < math.pi):
            raise ValueError(f"KinematicConfig.angle_of_view must be in (0, pi) rad, got {self.angle_of_view!r}")
        if self.camera_mode not in CAMERA_MODES:
            raise ValueError(f"KinematicConfig.camera_mode must be one of {CAMERA_MODES}, got {self.camera_mode!r}")
        _check_int("neighbours", self.neighbours, 2)
        if self.neighbours % 2 or self.neighbours >= self.n_cameras:
            raise ValueError(
                f"KinematicConfig.neighbours must be even and < n_cameras = {self.n_cameras}, got {self.neighbours!r}"
            )
        _check_int("seed", self.seed, 0)
        _check_int("steps", self.steps, 0)
        if self.takeoff_yaw not in TAKEOFF_YAWS:
            raise ValueError(f"KinematicConfig.takeoff_yaw must be one of {TAKEOFF_YAWS}, got {self.takeoff_yaw!r}")
        if self.camera_mount not in CAMERA_MOUNTS:
            raise ValueError(
                f"KinematicConfig.camera_mount must be one of {CAMERA_MOUNTS}, got {self.camera_mount!r}")
        if self.altitude <= self.target_size:
            raise ValueError(
                f"KinematicConfig.altitude {self.altitude!r} m must be above the target (size {self.target_size!r} m)"
            )


def kinematic_config(scenario: Scenario, *, lag_time_constant: float = 0.0) -> KinematicConfig:
    """The kinematic world's share of a scenario (``physics_substeps`` has no meaning here)."""
    return KinematicConfig(
        n_cameras=scenario.n_cameras,
        trajectory=scenario.trajectory,
        formation_radius=scenario.formation_radius,
        altitude=scenario.altitude,
        start_speed=scenario.start_speed,
        image_size=scenario.image_size,
        angle_of_view=scenario.angle_of_view,
        control_period=scenario.control_period,
        camera_mode=scenario.camera_mode,
        target_size=scenario.target_size,
        proximity_noise=scenario.proximity_noise,
        odometry_drift=scenario.odometry_drift,
        neighbours=scenario.neighbours,
        seed=scenario.seed,
        steps=scenario.steps,
        takeoff_yaw=scenario.takeoff_yaw,
        lag_time_constant=lag_time_constant,
        camera_mount=scenario.camera_mount,
    )


def _vector3(owner: str, name: str, value: FloatArray) -> FloatArray:
    vec = np.array(value, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{owner}.{name} must be a finite 3-vector, got {value!r}")
    return vec


@dataclass(frozen=True)
class KinematicGoal:
    """Goal of one drone for one control step (what the agent publishes on ``goal``).

    Attributes:
        position: x_g [m], the drone's odometry frame (origin at take-off, ENU axes).
        velocity: feed-forward velocity [m/s], ENU axes (recorded, not used by the kinematics).
        heading: desired body x axis b1 [ENU axes]; its xy direction sets the yaw, a vector
            shorter than MIN_HEADING_NORM in xy keeps the current yaw.
    """

    position: FloatArray
    velocity: FloatArray
    heading: FloatArray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "heading"):
            object.__setattr__(self, name, _vector3("KinematicGoal", name, getattr(self, name)))


@dataclass(frozen=True)
class DroneReading:
    """What drone i's own sensors give at step k.

    Attributes:
        agent_id: i.
        step: k.
        time: t = k dk [s].
        image: RGB uint8 (H, W, 3), row 0 at the top ("rendered" mode), else None.
        projection: the ideal detector's view of the target ("projection" mode), else None.
        camera_mounting: R_bc(k), optical to body (3, 3), rebuilt from ``mounting_quaternion``.
        mounting_quaternion: the camera mount's report R_bc(k), (x, y, z, w), w >= 0.
        odometry: position [m, odometry frame], attitude (x, y, z, w) body to world, velocities.
        neighbours: ``{j: r_ij}`` [m, ENU axes], vector from drone i to neighbour j.
    """

    agent_id: int
    step: int
    time: float
    image: NDArray[np.uint8] | None
    projection: TargetSilhouette | None
    camera_mounting: FloatArray
    mounting_quaternion: FloatArray
    odometry: Odometry
    neighbours: dict[int, FloatArray]


@dataclass(frozen=True)
class KinematicTruth:
    """Ground truth at one step (for the judge only; never for the agents). N rows follow ``agent_ids``.

    Attributes:
        step: k.
        time: t = k dk [s].
        target_position: target centre [m], world frame, (3,).
        target_velocity: [m/s], world frame, (3,).
        agent_ids: ids 1..N.
        drone_positions: [m], world frame, (N, 3).
        drone_orientations: quaternions (x, y, z, w), body to world, w >= 0, (N, 4).
        drone_velocities: [m/s], world frame, (N, 3).
        camera_orientations: quaternions (x, y, z, w), optical to world, w >= 0, (N, 4).
        odom_origins: take-off points [m], world frame, (N, 3).
        focal_length_px: pinhole focal length [px].
        image_width: W [px].
        image_height: H [px].
    """

    step: int
    time: float
    target_position: FloatArray
    target_velocity: FloatArray
    agent_ids: tuple[int, ...]
    drone_positions: FloatArray
    drone_orientations: FloatArray
    drone_velocities: FloatArray
    camera_orientations: FloatArray
    odom_origins: FloatArray
    focal_length_px: float
    image_width: int
    image_height: int


@dataclass(frozen=True)
class KinematicObservation:
    """Everything the world reports at step k: per-drone readings and the ground truth."""

    step: int
    time: float
    agents: dict[int, DroneReading]
    ground_truth: KinematicTruth


def formation_positions(n: int, radius: float, altitude: float) -> FloatArray:
    """Eq. 11: (N, 3) start positions [m], world frame; row i-1 is drone i."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"formation_positions: n must be a positive integer, got {n!r}")
    angles = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, float(altitude))])


def takeoff_yaw(mode: str, start: FloatArray, start_velocity: FloatArray) -> float:
    """Yaw [rad] at k = 0 of a drone at ``start`` [m, world] with ``start_velocity`` [m/s, ENU].

    "target": body x towards the formation centre (the origin); "velocity": along the start
    velocity's xy direction, 0 (+x) when it is zero.
    """
    if mode not in TAKEOFF_YAWS:
        raise ValueError(f"takeoff_yaw: mode must be one of {TAKEOFF_YAWS}, got {mode!r}")
    if mode == "target":
        return math.atan2(-float(start[1]), -float(start[0]))
    if float(np.hypot(start_velocity[0], start_velocity[1])) < MIN_HEADING_NORM:
        return 0.0
    return math.atan2(float(start_velocity[1]), float(start_velocity[0]))


def _ground_levels(x: FloatArray, y: FloatArray) -> FloatArray:
    """Grey level of the ground at world (x, y) [m]: checker squares with a per-square luminance hash."""
    ix = np.floor(x / GROUND_TILE_M).astype(np.int64)
    iy = np.floor(y / GROUND_TILE_M).astype(np.int64)
    base = np.where((ix + iy) % 2 == 0, GROUND_DARK_LEVEL, GROUND_LIGHT_LEVEL)
    hashed = ((ix * _HASH_X) ^ (iy * _HASH_Y)) % _HASH_LEVELS
    factor = 1.0 + GROUND_VARIATION * (hashed / (_HASH_LEVELS - 1) - 0.5)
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


class KinematicWorld:
    """N kinematic flying cameras around a moving target; no physics engine.

    :meth:`sense` reports step k; :meth:`apply` takes the goals (odometry frames), moves every
    drone, the target and the sensor noise to step k + 1. A drone without a goal in a call keeps
    its last goal. Before the first goal each drone's goal is "continue at the start velocity"
    (position ``v(0) dk`` in its odometry frame, heading its take-off heading), as in the pybullet
    world.
    """

    def __init__(self, config: KinematicConfig) -> None:
        self.config = config
        self.trajectory: Trajectory = load_trajectory(config.trajectory, height=config.target_size / 2.0)
        if abs(config.control_period - CONTROL_PERIOD_S) > _PERIOD_TOLERANCE_S:
            raise ValueError(
                f"KinematicConfig.control_period {config.control_period} s differs from the trajectory's "
                f"{CONTROL_PERIOD_S} s sample spacing"
            )
        if config.steps > self.trajectory.steps:
            raise ValueError(
                f"KinematicConfig.steps {config.steps} exceeds the {self.trajectory.steps} steps of trajectory "
                f"{self.trajectory.name!r}"
            )
        self.total_steps = config.steps if config.steps > 0 else self.trajectory.steps
        n = config.n_cameras
        self.agent_ids: tuple[int, ...] = tuple(range(1, n + 1))
        self.neighbour_map = {i: ring_neighbours(n, i, config.neighbours) for i in self.agent_ids}
        self.focal_px = focal_length_px(config.image_size, config.angle_of_view)
        self._keep = math.exp(-config.control_period / config.lag_time_constant) if config.lag_time_constant else 0.0
        starts = formation_positions(n, config.formation_radius, config.altitude)
        start_velocity = np.array([config.start_speed, 0.0, 0.0])
        target0 = self.trajectory.position[0]
        self.takeoff_points: dict[int, FloatArray] = {}
        self.camera_mounts: dict[int, CameraMount] = {}
        self.camera_mountings: dict[int, FloatArray] = {}  # R_c(0), optical to body
        self.camera_mounting_quaternions: dict[int, FloatArray] = {}  # (x, y, z, w) of R_c(0)
        self._positions: dict[int, FloatArray] = {}
        self._velocities: dict[int, FloatArray] = {}
        self._yaws: dict[int, float] = {}
        self._yaw_rates: dict[int, float] = {}
        self._goals: dict[int, KinematicGoal] = {}
        for i, start in zip(self.agent_ids, starts, strict=True):
            yaw = takeoff_yaw(config.takeoff_yaw, start, start_velocity)
            body = rot_z(yaw)
            mount = CameraMount(config.camera_mount, body, start, target0)
            self.takeoff_points[i] = start.copy()
            self.camera_mounts[i] = mount
            self.camera_mounting_quaternions[i] = mount.rigid_quaternion.copy()
            self.camera_mountings[i] = mount.rigid_mounting.copy()
            self._positions[i] = start.copy()
            self._velocities[i] = start_velocity.copy()
            self._yaws[i] = yaw
            self._yaw_rates[i] = 0.0
            self._goals[i] = KinematicGoal(
                position=start_velocity * config.control_period, velocity=start_velocity, heading=body[:, 0]
            )
        self._noise = SensorNoise(
            config.seed, self.neighbour_map, proximity_std=config.proximity_noise,
            drift_std=config.odometry_drift, control_period=config.control_period,
        )
        self._step = 0
        self._observation: KinematicObservation | None = None

    @property
    def step(self) -> int:
        """Current step k."""
        return self._step

    @property
    def time(self) -> float:
        """Current time t = k dk [s]."""
        return self._step * self.config.control_period

    @property
    def done(self) -> bool:
        """True once the last step of the run has been reached (no more :meth:`apply`)."""
        return self._step >= self.total_steps

    def goal(self, agent_id: int) -> KinematicGoal:
        """The goal drone ``agent_id`` currently flies to (odometry frame)."""
        return self._goals[agent_id]

    def body_rotation(self, agent_id: int) -> FloatArray:
        """Body-to-world rotation (3, 3) of drone ``agent_id``: level, at its current yaw."""
        return rot_z(self._yaws[agent_id])

    def sense(self) -> KinematicObservation:
        """Sensor readings of every drone and the ground truth at the current step (cached per step)."""
        if self._observation is not None and self._observation.step == self._step:
            return self._observation
        k = self._step
        t = self.time
        cfg = self.config
        target = self.trajectory.position[k].copy()
        agents: dict[int, DroneReading] = {}
        body_quats, cam_quats = [], []
        for i in self.agent_ids:
            body = self.body_rotation(i)
            eye = self._positions[i]
            mount = self.camera_mounts[i].reading(body)
            r_wc = mount.camera_rotation
            body_quats.append(matrix_to_quat(body))
            cam_quats.append(matrix_to_quat(r_wc))
            image = None
            projection = None
            if cfg.camera_mode == "rendered":
                image = render_view(eye, r_wc, self.focal_px, cfg.image_size, target, cfg.target_size)
            else:
                projection = ideal_detection(target, cfg.target_size, eye, r_wc, self.focal_px, cfg.image_size)
            odometry = Odometry(
                position=eye - self.takeoff_points[i] + self._noise.drift(i),
                orientation=body_quats[-1].copy(),
                linear_velocity=self._velocities[i].copy(),
                angular_velocity=np.array([0.0, 0.0, self._yaw_rates[i]]),
            )
            agents[i] = DroneReading(
                agent_id=i, step=k, time=t, image=image, projection=projection,
                camera_mounting=mount.mounting, mounting_quaternion=mount.mounting_quaternion, odometry=odometry,
                neighbours=proximity_readings(i, self._positions, self.neighbour_map[i],
                                              self._noise.proximity_noise(i)),
            )
        ids = self.agent_ids
        truth = KinematicTruth(
            step=k,
            time=t,
            target_position=target,
            target_velocity=self.trajectory.velocity[k].copy(),
            agent_ids=ids,
            drone_positions=np.array([self._positions[i] for i in ids]),
            drone_orientations=np.array(body_quats),
            drone_velocities=np.array([self._velocities[i] for i in ids]),
            camera_orientations=np.array(cam_quats),
            odom_origins=np.array([self.takeoff_points[i] for i in ids]),
            focal_length_px=self.focal_px,
            image_width=cfg.image_size,
            image_height=cfg.image_size,
        )
        self._observation = KinematicObservation(step=k, time=t, agents=agents, ground_truth=truth)
        return self._observation

    def apply(self, goals: Mapping[int, KinematicGoal]) -> None:
        """Move every drone one control step towards its goal, move the target, advance k.

        Drones missing from ``goals`` keep their last goal. Raises ``ValueError`` for unknown
        agent ids or goals that are not :class:`KinematicGoal`, ``RuntimeError`` once :attr:`done`.
        """
        if self.done:
            raise RuntimeError(f"KinematicWorld.apply: the run is over (step {self._step} of {self.total_steps})")
        unknown = sorted(set(goals) - set(self.agent_ids))
        if unknown:
            raise ValueError(f"KinematicWorld.apply: unknown agent ids {unknown} (ids are 1..{len(self.agent_ids)})")
        for i, goal in goals.items():
            if not isinstance(goal, KinematicGoal):
                raise ValueError(
                    f"KinematicWorld.apply: goal of agent {i} must be a KinematicGoal, got {type(goal).__name__}"
                )
        self._goals.update(goals)
        dt = self.config.control_period
        for i in self.agent_ids:
            goal = self._goals[i]
            target = self.takeoff_points[i] + goal.position
            new_position = target + self._keep * (self._positions[i] - target)
            self._velocities[i] = (new_position - self._positions[i]) / dt
            self._positions[i] = new_position
            heading_xy = float(np.hypot(goal.heading[0], goal.heading[1]))
            old_yaw = self._yaws[i]
            if heading_xy >= MIN_HEADING_NORM:
                self._yaws[i] = math.atan2(float(goal.heading[1]), float(goal.heading[0]))
            self._yaw_rates[i] = _wrap_angle(self._yaws[i] - old_yaw) / dt
        self._step += 1
        self._noise.advance()
        self._observation = None
