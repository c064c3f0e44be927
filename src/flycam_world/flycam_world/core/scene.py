"""The simulated world: ground, moving target, N quadrotors with body-fixed cameras and sensors.

Pure core (no rclpy, no message types): pybullet in ``p.DIRECT`` with ``physicsClientId`` on
every call, numpy, and the flycam geometry helpers.

Scene (SPEC 2, 6):

- A textured ground plane at z = 0: a grey/green checker with luminance blotches (no red),
  generated procedurally (:func:`ground_texture`, fixed seed), written as a PNG into a
  temporary directory owned by the world, mapped onto a large quad with tiled texture
  coordinates (one texture tile per :data:`GROUND_TILE_M` metres).
- The target: a red box (rgba (1, 0, 0, 1)) of side ``target_size`` resting on the ground
  (centre at z = target_size / 2), moved kinematically along the trajectory at every step
  (``resetBasePositionAndOrientation``; it keeps the world axes). Its velocity is the
  trajectory velocity.
- N drones placed by Eq. 11, ``x_i(0) = (L cos(2 pi (i-1)/N), L sin(2 pi (i-1)/N), A)``,
  i = 1..N, with initial velocity (start_speed, 0, 0) m/s, level (roll = pitch = 0) and yaw
  facing the formation centre (body x from x_i(0) towards the origin:
  ``yaw_i = atan2(-y_i, -x_i)``). The take-off point (odometry origin) is x_i(0).
- Camera mounting ``R_c,i = R_i(0)^T look_at_optical(x_i(0), target centre at k = 0)``.
- Neighbours: ``flycam_agent.core.formation.ring_neighbours(N, i, k=config.neighbours)``
  (i-1, i+1, ... nearest first), unless an explicit neighbour map is given.

Time: the world is at step k (t = k dk). :meth:`World.sense` reports step k;
:meth:`World.apply` takes the goals, flies dk with ``physics_substeps`` controlled physics
steps, moves the target to its position of step k + 1 and advances k.

Goals (:class:`DroneGoal`) are in each drone's odometry frame (origin at take-off, ENU axes);
the world adds the take-off point. The goal position is where the drone should be at the end
of the step; the controller's position reference moves along the feed-forward velocity and
reaches it at t_{k+1} (:class:`~.quadrotor.TrackingSetpoint`). A drone without a goal in a
call keeps its last goal (unchanged, not extrapolated). Before the first goal, each drone's
goal is "continue at the start velocity": position ``v(0) dk``, velocity v(0), heading its
take-off heading.

Determinism: the same config gives bit-identical states and images (pybullet DIRECT, the
TinyRenderer, seeded noise drawn in a fixed order; see :mod:`.sensors`).
"""

from __future__ import annotations

import contextlib
import math
import struct
import tempfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from flycam_agent.core.formation import ring_neighbours
from flycam_agent.geometry import FloatArray, matrix_to_quat, quat_to_matrix
from flycam_world.core._pybullet import p

from .cameras import (
    CAMERA_MODES,
    CameraModel,
    TargetProjection,
    camera_pose,
    mounting_rotation,
    project_target,
    render_rgb,
)
from .quadrotor import Quadrotor, TrackingSetpoint, configure_physics, physics_period, run_control_step
from .se3 import QuadrotorParams
from .sensors import Odometry, SensorNoise, odometry_from_state, proximity_readings
from .trajectories import CONTROL_PERIOD_S, Trajectory, load_trajectory

TAKEOFF_YAWS = ("velocity", "target")

__all__ = [
    "GROUND_TILE_M",
    "TAKEOFF_YAWS",
    "TARGET_RGBA",
    "AgentObservation",
    "DroneGoal",
    "GroundTruth",
    "World",
    "WorldConfig",
    "WorldObservation",
    "formation_positions",
    "ground_texture",
    "takeoff_yaw",
]

#: colour of the target box (pure red)
TARGET_RGBA = (1.0, 0.0, 0.0, 1.0)
#: one ground texture tile covers this many metres (the checker squares are 1/8 of it)
GROUND_TILE_M = 8.0
#: the ground extends this far [m] beyond the trajectory's bounding box, and at least
#: GROUND_MIN_HALF_SIZE_M from its centre
GROUND_MARGIN_M = 200.0
GROUND_MIN_HALF_SIZE_M = 500.0
#: side of the ground texture [px] and number of checker squares per side
GROUND_TEXTURE_PX = 256
GROUND_TEXTURE_SQUARES = 8
#: luminance blotches: texels per blotch cell and relative std
GROUND_BLOTCH_PX = 4
GROUND_BLOTCH_STD = 0.15
GROUND_TEXTURE_SEED = 7
#: base colours of the checker (RGB, uint8): a mid green and a neutral grey
GROUND_GREEN = (70, 125, 60)
GROUND_GREY = (118, 118, 118)
#: tolerance [s] between config.control_period and the trajectory's sample spacing
_PERIOD_TOLERANCE_S = 1e-9
_MIN_DRONES = 3


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"WorldConfig.{name} must be a positive finite number, got {value!r}")


def _check_non_negative(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"WorldConfig.{name} must be a finite number >= 0, got {value!r}")


def _check_int(name: str, value: int, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"WorldConfig.{name} must be an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True)
class WorldConfig:
    """Scenario of the world (defaults: SPEC 2, paper Sec. VI).

    Attributes:
        n_cameras: N, number of flying cameras (>= 3).
        trajectory: "LT", "ST", "T1", "T2" or the path of a trajectory CSV.
        formation_radius: L [m] of Eq. 11.
        altitude: A [m] of Eq. 11 (above the target's height).
        start_speed: initial speed [m/s] of every drone along world +x.
        image_size: W = H [px].
        angle_of_view: phi [rad] (both axes).
        control_period: dk [s]; must match the trajectory's sample spacing (0.04 s).
        physics_substeps: controlled physics steps per control step (10 -> 250 Hz).
        camera_mode: "rendered" (RGB images) or "projection" (exact target projection).
        target_size: side [m] of the red target cube.
        proximity_noise: std [m] per axis of the proximity sensor noise.
        odometry_drift: odometry random-walk intensity [m/sqrt(s)] per axis.
        neighbours: k ring neighbours per drone (even, 2 <= k < N).
        seed: seed of the sensor noise (>= 0).
        wind: constant wind force [N] on every drone, world frame.
        steps: control steps to run; 0 means the trajectory's full length.
        takeoff_yaw: body heading at k = 0: "velocity" (body x along the start velocity, +x when
            it is zero: what Eq. 10 commands at k = 0, so no yaw jump at the start) or "target"
            (body x towards the formation centre). The camera is aimed at the target either way.
    """

    n_cameras: int = 6
    trajectory: str = "LT"
    formation_radius: float = 15.0
    altitude: float = 10.0
    start_speed: float = 2.0
    image_size: int = 100
    angle_of_view: float = math.pi / 5.0
    control_period: float = CONTROL_PERIOD_S
    physics_substeps: int = 10
    camera_mode: str = "rendered"
    target_size: float = 1.0
    proximity_noise: float = 0.0
    odometry_drift: float = 0.0
    neighbours: int = 2
    seed: int = 0
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    steps: int = 0
    takeoff_yaw: str = "velocity"

    def __post_init__(self) -> None:
        _check_int("n_cameras", self.n_cameras, _MIN_DRONES)
        if not isinstance(self.trajectory, str) or not self.trajectory:
            raise ValueError(f"WorldConfig.trajectory must be a trajectory name or a path, got {self.trajectory!r}")
        for name in ("formation_radius", "altitude", "control_period", "target_size"):
            _check_positive(name, getattr(self, name))
        for name in ("start_speed", "proximity_noise", "odometry_drift"):
            _check_non_negative(name, getattr(self, name))
        _check_int("image_size", self.image_size, 1)
        if not (isinstance(self.angle_of_view, int | float) and 0.0 < self.angle_of_view < math.pi):
            raise ValueError(f"WorldConfig.angle_of_view must be in (0, pi) rad, got {self.angle_of_view!r}")
        _check_int("physics_substeps", self.physics_substeps, 1)
        if self.camera_mode not in CAMERA_MODES:
            raise ValueError(f"WorldConfig.camera_mode must be one of {CAMERA_MODES}, got {self.camera_mode!r}")
        _check_int("neighbours", self.neighbours, 2)
        if self.neighbours % 2 or self.neighbours >= self.n_cameras:
            raise ValueError(
                f"WorldConfig.neighbours must be even and < n_cameras = {self.n_cameras}, got {self.neighbours!r}"
            )
        _check_int("seed", self.seed, 0)
        _check_int("steps", self.steps, 0)
        if self.takeoff_yaw not in TAKEOFF_YAWS:
            raise ValueError(f"WorldConfig.takeoff_yaw must be one of {TAKEOFF_YAWS}, got {self.takeoff_yaw!r}")
        wind = tuple(self.wind)
        if len(wind) != 3 or not all(isinstance(w, int | float) and math.isfinite(w) for w in wind):
            raise ValueError(f"WorldConfig.wind must be 3 finite numbers [N], got {self.wind!r}")
        object.__setattr__(self, "wind", tuple(float(w) for w in wind))
        if self.altitude <= self.target_size:
            raise ValueError(
                f"WorldConfig.altitude {self.altitude!r} m must be above the target (size {self.target_size!r} m)"
            )


def _vector3(owner: str, name: str, value: FloatArray) -> FloatArray:
    vec = np.array(value, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{owner}.{name} must be a finite 3-vector, got {value!r}")
    return vec


@dataclass(frozen=True)
class DroneGoal:
    """Goal of one drone for one control step (what the agent publishes, SPEC 4).

    Attributes:
        position: x_g [m], the drone's odometry frame (origin at take-off, ENU axes).
        velocity: feed-forward velocity [m/s], ENU axes.
        heading: desired body x axis b1 (unit vector, ENU axes); a zero vector keeps the
            current heading.
    """

    position: FloatArray
    velocity: FloatArray
    heading: FloatArray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "heading"):
            object.__setattr__(self, name, _vector3("DroneGoal", name, getattr(self, name)))


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of the world at one step (for the judge only; never for the agents).

    Arrays with a leading N axis follow ``agent_ids``.

    Attributes:
        step: k.
        time: t = k dk [s].
        target_position: target centre [m], world frame, (3,).
        target_velocity: [m/s], world frame, (3,).
        agent_ids: ids 1..N.
        drone_positions: centres of mass [m], world frame, (N, 3).
        drone_orientations: quaternions (x, y, z, w), body to world, w >= 0, (N, 4).
        drone_velocities: [m/s], world frame, (N, 3).
        camera_orientations: quaternions (x, y, z, w), optical to world, w >= 0, (N, 4).
        camera_rotations: optical-to-world rotation matrices, (N, 3, 3).
        odom_origins: odometry origins (take-off points) [m], world frame, (N, 3).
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
    camera_rotations: FloatArray
    odom_origins: FloatArray
    focal_length_px: float
    image_width: int
    image_height: int


@dataclass(frozen=True)
class AgentObservation:
    """What drone i's own sensors give at step k.

    Attributes:
        agent_id: i.
        step: k.
        time: t = k dk [s].
        image: RGB uint8 (H, W, 3), row 0 at the top ("rendered" mode), else None.
        projection: exact target projection ("projection" mode), else None.
        camera_mounting: R_c, optical to body, (3, 3).
        odometry: position in the drone's odometry frame, attitude, velocities.
        neighbours: ``{j: r_ij}`` [m, ENU axes], vector from drone i to neighbour j.
    """

    agent_id: int
    step: int
    time: float
    image: NDArray[np.uint8] | None
    projection: TargetProjection | None
    camera_mounting: FloatArray
    odometry: Odometry
    neighbours: dict[int, FloatArray]


@dataclass(frozen=True)
class WorldObservation:
    """Everything the world reports at step k: per-agent observations and the ground truth."""

    step: int
    time: float
    agents: dict[int, AgentObservation]
    ground_truth: GroundTruth


def takeoff_yaw(mode: str, start: FloatArray, start_velocity: FloatArray) -> float:
    """Yaw [rad] of a drone at k = 0 placed at ``start`` [m, world] with ``start_velocity`` [m/s, ENU]."""
    if mode == "target":
        return math.atan2(-float(start[1]), -float(start[0]))
    if float(np.hypot(start_velocity[0], start_velocity[1])) < 1e-9:
        return 0.0
    return math.atan2(float(start_velocity[1]), float(start_velocity[0]))


def formation_positions(n: int, radius: float, altitude: float) -> FloatArray:
    """Eq. 11: (N, 3) start positions [m], world frame; row i-1 is drone i."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"formation_positions: n must be a positive integer, got {n!r}")
    angles = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, float(altitude))])


def ground_texture(
    size_px: int = GROUND_TEXTURE_PX, squares: int = GROUND_TEXTURE_SQUARES, seed: int = GROUND_TEXTURE_SEED
) -> NDArray[np.uint8]:
    """Ground texture RGB uint8 (size, size, 3): green/grey checker with luminance blotches, no red.

    Greens keep R < G, greys keep R = G = B, so no texel has a red hue.
    """
    if size_px % squares or size_px % GROUND_BLOTCH_PX:
        raise ValueError(
            f"ground_texture: size {size_px} px must be a multiple of {squares} squares and {GROUND_BLOTCH_PX} px"
        )
    rng = np.random.default_rng(seed)
    rows, cols = np.indices((size_px, size_px))
    square = size_px // squares
    checker = ((rows // square + cols // square) % 2).astype(bool)
    base = np.where(checker[..., None], np.array(GROUND_GREEN, dtype=float), np.array(GROUND_GREY, dtype=float))
    cells = size_px // GROUND_BLOTCH_PX
    blotches = np.kron(rng.standard_normal((cells, cells)), np.ones((GROUND_BLOTCH_PX, GROUND_BLOTCH_PX)))
    factor = np.clip(1.0 + GROUND_BLOTCH_STD * blotches, 0.5, 1.5)
    return np.asarray(np.clip(np.rint(base * factor[..., None]), 0, 255), dtype=np.uint8)


def _write_png(path: Path, rgb: NDArray[np.uint8]) -> None:
    """Write an RGB uint8 image as an 8-bit PNG (no external encoder needed)."""
    height, width, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[row].tobytes() for row in range(height))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    )


class World:
    """The pybullet world of one flycam run.

    Args:
        config: the scenario.
        quadrotor: physical parameters and gains of every drone (default: SPEC 5).
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        config: WorldConfig,
        *,
        quadrotor: QuadrotorParams | None = None,
        neighbour_map: Mapping[int, Sequence[int]] | None = None,
    ) -> None:
        self.config = config
        self.params = quadrotor if quadrotor is not None else QuadrotorParams()
        self.camera = CameraModel(image_size=config.image_size, angle_of_view=config.angle_of_view)
        self.trajectory: Trajectory = load_trajectory(config.trajectory, height=config.target_size / 2.0)
        if abs(config.control_period - CONTROL_PERIOD_S) > _PERIOD_TOLERANCE_S:
            raise ValueError(
                f"WorldConfig.control_period {config.control_period} s differs from the trajectory's "
                f"{CONTROL_PERIOD_S} s sample spacing"
            )
        if config.steps > self.trajectory.steps:
            raise ValueError(
                f"WorldConfig.steps {config.steps} exceeds the {self.trajectory.steps} steps of trajectory "
                f"{self.trajectory.name!r}"
            )
        self.total_steps = config.steps if config.steps > 0 else self.trajectory.steps
        n = config.n_cameras
        self.agent_ids: tuple[int, ...] = tuple(range(1, n + 1))
        self.neighbour_map = self._neighbours(neighbour_map)
        self._sub_dt = physics_period(config.control_period, config.physics_substeps)
        self._wind = np.asarray(config.wind, dtype=float)
        self._tmp = tempfile.TemporaryDirectory(prefix="flycam_world_")
        self._client = p.connect(p.DIRECT)
        self._closed = False
        try:
            configure_physics(self._client, self._sub_dt, self.params.gravity)
            self._build_ground()
            self._target_id = self._build_target()
            starts = formation_positions(n, config.formation_radius, config.altitude)
            start_velocity = np.array([config.start_speed, 0.0, 0.0])
            target0 = self.trajectory.position[0]
            self.takeoff_points: dict[int, FloatArray] = {}
            self.camera_mountings: dict[int, FloatArray] = {}
            self.camera_mounting_quaternions: dict[int, FloatArray] = {}  # (x, y, z, w), optical to body
            self._drones: dict[int, Quadrotor] = {}
            self._goals: dict[int, DroneGoal] = {}
            for i, start in zip(self.agent_ids, starts, strict=True):
                yaw = takeoff_yaw(config.takeoff_yaw, start, start_velocity)
                drone = Quadrotor(self._client, self.params, position=start, yaw=yaw, velocity=start_velocity)
                state = drone.state()
                self._drones[i] = drone
                self.takeoff_points[i] = start.copy()
                # R_c is defined by its quaternion, which is what a drone publishes (camera/mounting):
                # an agent that rebuilds the matrix from it gets these exact numbers.
                mounting_q = matrix_to_quat(mounting_rotation(state.rotation, state.position, target0))
                self.camera_mounting_quaternions[i] = mounting_q
                self.camera_mountings[i] = quat_to_matrix(mounting_q)
                self._goals[i] = DroneGoal(
                    position=start_velocity * config.control_period,
                    velocity=start_velocity,
                    heading=state.rotation[:, 0],
                )
            self._noise = SensorNoise(
                config.seed,
                self.neighbour_map,
                proximity_std=config.proximity_noise,
                drift_std=config.odometry_drift,
                control_period=config.control_period,
            )
        except Exception:
            self.close()
            raise
        self._step = 0
        self._observation: WorldObservation | None = None

    # ----------------------------------------------------------------- construction helpers
    def _neighbours(self, explicit: Mapping[int, Sequence[int]] | None) -> dict[int, tuple[int, ...]]:
        if explicit is None:
            return {i: ring_neighbours(len(self.agent_ids), i, self.config.neighbours) for i in self.agent_ids}
        out: dict[int, tuple[int, ...]] = {}
        for i in self.agent_ids:
            if i not in explicit:
                raise ValueError(f"neighbour_map has no entry for agent {i}")
            ids = tuple(int(j) for j in explicit[i])
            bad = [j for j in ids if j == i or j not in self.agent_ids]
            if bad:
                raise ValueError(
                    f"neighbour_map[{i}] has invalid neighbour ids {bad} (ids are 1..{len(self.agent_ids)})"
                )
            out[i] = ids
        extra = sorted(set(explicit) - set(self.agent_ids))
        if extra:
            raise ValueError(f"neighbour_map has unknown agent ids {extra}")
        return out

    def _build_ground(self) -> None:
        xy = self.trajectory.position[:, :2]
        centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
        half = max(GROUND_MIN_HALF_SIZE_M, float(np.max(xy.max(axis=0) - xy.min(axis=0))) / 2.0 + GROUND_MARGIN_M)
        corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
        vertices = [[centre[0] + cx, centre[1] + cy, 0.0] for cx, cy in corners]
        tiles = 2.0 * half / GROUND_TILE_M
        uvs = [[0.0, 0.0], [tiles, 0.0], [tiles, tiles], [0.0, tiles]]
        visual = p.createVisualShape(
            p.GEOM_MESH,
            vertices=vertices,
            indices=[0, 1, 2, 0, 2, 3],
            uvs=uvs,
            normals=[[0.0, 0.0, 1.0]] * 4,
            physicsClientId=self._client,
        )
        ground = p.createMultiBody(0.0, -1, visual, physicsClientId=self._client)
        texture_path = Path(self._tmp.name) / "ground.png"
        _write_png(texture_path, ground_texture())
        texture = p.loadTexture(str(texture_path), physicsClientId=self._client)
        p.changeVisualShape(
            ground, -1, textureUniqueId=texture, rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=self._client
        )

    def _build_target(self) -> int:
        half = self.config.target_size / 2.0
        visual = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[half, half, half],
            rgbaColor=list(TARGET_RGBA),
            specularColor=[0.0, 0.0, 0.0],
            physicsClientId=self._client,
        )
        return int(
            p.createMultiBody(
                0.0, -1, visual, basePosition=self.trajectory.position[0].tolist(), physicsClientId=self._client
            )
        )

    # ----------------------------------------------------------------------------- state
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

    @property
    def client_id(self) -> int:
        """The pybullet client of this world."""
        return self._client

    def goal(self, agent_id: int) -> DroneGoal:
        """The goal drone ``agent_id`` currently flies to (odometry frame)."""
        return self._goals[agent_id]

    def _require_open(self) -> None:
        if self._closed:
            raise RuntimeError("World is closed")

    def ground_truth(self) -> GroundTruth:
        """Ground truth of the current step."""
        return self.sense().ground_truth

    def sense(self) -> WorldObservation:
        """Sensor readings of every drone and the ground truth at the current step (cached per step)."""
        self._require_open()
        if self._observation is not None and self._observation.step == self._step:
            return self._observation
        k = self._step
        t = self.time
        states = {i: d.state() for i, d in self._drones.items()}
        positions = {i: s.position for i, s in states.items()}
        target = self.trajectory.position[k].copy()
        agents: dict[int, AgentObservation] = {}
        cam_rotations = []
        for i in self.agent_ids:
            state = states[i]
            eye, r_wc = camera_pose(state.position, state.rotation, self.camera_mountings[i])
            cam_rotations.append(r_wc)
            image = None
            projection = None
            if self.config.camera_mode == "rendered":
                image = render_rgb(self._client, eye, r_wc, self.camera)
            else:
                projection = project_target(target, eye, r_wc, self.camera)
            agents[i] = AgentObservation(
                agent_id=i,
                step=k,
                time=t,
                image=image,
                projection=projection,
                camera_mounting=self.camera_mountings[i].copy(),
                odometry=odometry_from_state(state, self.takeoff_points[i], self._noise.drift(i)),
                neighbours=proximity_readings(i, positions, self.neighbour_map[i], self._noise.proximity_noise(i)),
            )
        ids = self.agent_ids
        truth = GroundTruth(
            step=k,
            time=t,
            target_position=target,
            target_velocity=self.trajectory.velocity[k].copy(),
            agent_ids=ids,
            drone_positions=np.array([states[i].position for i in ids]),
            drone_orientations=np.array([matrix_to_quat(states[i].rotation) for i in ids]),
            drone_velocities=np.array([states[i].velocity for i in ids]),
            camera_orientations=np.array([matrix_to_quat(r) for r in cam_rotations]),
            camera_rotations=np.array(cam_rotations),
            odom_origins=np.array([self.takeoff_points[i] for i in ids]),
            focal_length_px=self.camera.focal_px,
            image_width=self.camera.image_size,
            image_height=self.camera.image_size,
        )
        self._observation = WorldObservation(step=k, time=t, agents=agents, ground_truth=truth)
        return self._observation

    def apply(self, goals: Mapping[int, DroneGoal]) -> None:
        """Fly one control step towards ``goals`` (odometry frames), move the target, advance k.

        Drones missing from ``goals`` keep their last goal. Raises ``ValueError`` for unknown
        agent ids and ``RuntimeError`` once :attr:`done`.
        """
        self._require_open()
        if self.done:
            raise RuntimeError(f"World.apply: the run is over (step {self._step} of {self.total_steps})")
        unknown = sorted(set(goals) - set(self.agent_ids))
        if unknown:
            raise ValueError(f"World.apply: unknown agent ids {unknown} (ids are 1..{len(self.agent_ids)})")
        for i, goal in goals.items():
            if not isinstance(goal, DroneGoal):
                raise ValueError(f"World.apply: goal of agent {i} must be a DroneGoal, got {type(goal).__name__}")
            self._goals[i] = goal
        setpoints = [
            TrackingSetpoint(
                position=self.takeoff_points[i] + self._goals[i].position,
                velocity=self._goals[i].velocity,
                heading=self._goals[i].heading,
            )
            for i in self.agent_ids
        ]
        run_control_step(
            self._client,
            [self._drones[i] for i in self.agent_ids],
            setpoints,
            control_period=self.config.control_period,
            physics_substeps=self.config.physics_substeps,
            wind_force=self._wind,
        )
        self._step += 1
        p.resetBasePositionAndOrientation(
            self._target_id,
            self.trajectory.position[self._step].tolist(),
            [0.0, 0.0, 0.0, 1.0],
            physicsClientId=self._client,
        )
        self._noise.advance()
        self._observation = None

    # ---------------------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the pybullet client and delete the temporary files (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            p.disconnect(physicsClientId=self._client)
        finally:
            self._tmp.cleanup()

    def __enter__(self) -> World:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            with contextlib.suppress(Exception):  # never raise from a finaliser
                self.close()
