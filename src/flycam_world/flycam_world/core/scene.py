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
- Camera mount (:mod:`.mount`, scenario ``camera_mount``): aimed at the target at k = 0,
  ``R_c,i = R_i(0)^T look_at_optical(x_i(0), target centre at k = 0)``; then held at its k = 0
  world attitude (``locked``, the default), turned with the body's yaw only (``follow``) or fixed
  to the body (``rigid``). The gimbal's report R_bc(k) (base_link -> camera_optical) is part of
  each drone's observation.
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

Rendering: an image depends on the camera pose, the ground, the target pose and the drone poses.
The drones have no visual shape, but pybullet's TinyRenderer draws a body without one from its
collision shape, so every drone appears as a white box (0.7 x 0.7 x 0.12 m) in the cameras
that look at it (measured). :class:`VisualScene` describes what is drawn and
:func:`build_render_replica` rebuilds it in another pybullet client (ground and target with
:func:`build_visual_scene`, drones with :class:`~.quadrotor.Quadrotor`: the world's own
functions, in the world's creation order), so render worker processes
(:mod:`flycam_world.render_pool`, ``World(..., render_workers=W)``) give the same images bit for
bit once they hold the same :class:`ScenePose`. With workers, :meth:`World.apply` hands the poses
of the new step to the pool at once, and :meth:`World.images_as_ready` yields each image as soon
as it is rendered.
"""

from __future__ import annotations

import contextlib
import math
import struct
import tempfile
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from flycam_agent.core.formation import ring_neighbours
from flycam_agent.geometry import FloatArray, matrix_to_quat
from flycam_world.core._pybullet import p

from .cameras import CAMERA_MODES, CameraModel, render_rgb
from .mount import CAMERA_MOUNTS, CameraMount, MountReading
from .quadrotor import (
    DEFAULT_BODY_HALF_EXTENTS_M,
    Quadrotor,
    TrackingSetpoint,
    configure_physics,
    physics_period,
    run_control_step,
)
from .se3 import QuadrotorParams
from .sensors import Odometry, SensorNoise, odometry_from_state, proximity_readings
from .silhouette import TargetSilhouette, ideal_detection
from .trajectories import CONTROL_PERIOD_S, Trajectory, load_trajectory

if TYPE_CHECKING:  # render_pool builds on this module; World imports it only when it is used
    from flycam_world.render_pool import RenderPool

TAKEOFF_YAWS = ("velocity", "target")

__all__ = [
    "GROUND_TILE_M",
    "TAKEOFF_YAWS",
    "TARGET_RGBA",
    "AgentObservation",
    "DroneGoal",
    "GroundTruth",
    "ScenePose",
    "VisualScene",
    "World",
    "WorldConfig",
    "WorldObservation",
    "build_render_replica",
    "build_visual_scene",
    "formation_positions",
    "ground_texture",
    "move_target",
    "place_bodies",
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
        camera_mode: "rendered" (RGB images) or "projection" (the ideal detector, :mod:`.silhouette`).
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
        camera_mount: "locked" (stabilised, held at its k = 0 world attitude), "follow" (roll and
            pitch stabilised, yaw with the body) or "rigid" (body-fixed); SPEC 2, :mod:`.mount`.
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
    camera_mount: str = "locked"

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
        if self.camera_mount not in CAMERA_MOUNTS:
            raise ValueError(f"WorldConfig.camera_mount must be one of {CAMERA_MOUNTS}, got {self.camera_mount!r}")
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
        projection: the ideal detector's view of the target ("projection" mode), else None.
        camera_mounting: R_bc(k), optical to body, (3, 3), rebuilt from ``mounting_quaternion``:
            the camera mount's report at step k (constant R_c for a rigid mount).
        mounting_quaternion: R_bc(k) as a quaternion (x, y, z, w), w >= 0 (what is published).
        odometry: position in the drone's odometry frame, attitude, velocities.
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


def _finite_tuple(owner: str, name: str, value: Sequence[float], length: int) -> tuple[float, ...]:
    values = tuple(float(c) for c in value)
    if len(values) != length or not all(math.isfinite(c) for c in values):
        raise ValueError(f"{owner}.{name} must be {length} finite numbers [m], got {value!r}")
    return values


@dataclass(frozen=True)
class VisualScene:
    """What the cameras of a world can see: ground square, target cube and the drones' boxes.

    Picklable: render workers rebuild the scene from it (:func:`build_render_replica`).

    Attributes:
        ground_centre: (x, y) [m, world frame] of the centre of the ground square (z = 0).
        ground_half_size: half of the ground square's side [m].
        target_size: side [m] of the target cube.
        target_start: target centre [m, world frame] where the target is created (step 0).
        drone_count: number of drones N (bodies created after the target, in id order).
        drone_half_extents: half sizes [m] of each drone's collision box, body frame (x, y, z);
            the TinyRenderer draws it since the drones have no visual shape.
    """

    ground_centre: tuple[float, float]
    ground_half_size: float
    target_size: float
    target_start: tuple[float, float, float]
    drone_count: int = 0
    drone_half_extents: tuple[float, float, float] = DEFAULT_BODY_HALF_EXTENTS_M

    def __post_init__(self) -> None:
        object.__setattr__(self, "ground_centre", _finite_tuple("VisualScene", "ground_centre", self.ground_centre, 2))
        object.__setattr__(self, "target_start", _finite_tuple("VisualScene", "target_start", self.target_start, 3))
        extents = _finite_tuple("VisualScene", "drone_half_extents", self.drone_half_extents, 3)
        if min(extents) <= 0.0:
            raise ValueError(f"VisualScene.drone_half_extents must be positive [m], got {self.drone_half_extents!r}")
        object.__setattr__(self, "drone_half_extents", extents)
        for name in ("ground_half_size", "target_size"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"VisualScene.{name} must be a positive finite number [m], got {value!r}")
        count = self.drone_count
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ValueError(f"VisualScene.drone_count must be an integer >= 0, got {count!r}")

    @classmethod
    def of_trajectory(cls, trajectory: Trajectory, target_size: float, drone_count: int = 0) -> VisualScene:
        """The scene of a run: the ground covers the trajectory's bounding box with a margin.

        Half size ``max(GROUND_MIN_HALF_SIZE_M, extent / 2 + GROUND_MARGIN_M)`` around the
        centre of the trajectory's xy bounding box; the target starts at the trajectory's
        first position; drones with the default body box.
        """
        xy = trajectory.position[:, :2]
        centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
        half = max(GROUND_MIN_HALF_SIZE_M, float(np.max(xy.max(axis=0) - xy.min(axis=0))) / 2.0 + GROUND_MARGIN_M)
        start = trajectory.position[0]
        return cls(
            ground_centre=(float(centre[0]), float(centre[1])),
            ground_half_size=half,
            target_size=target_size,
            target_start=(float(start[0]), float(start[1]), float(start[2])),
            drone_count=drone_count,
        )


@dataclass(frozen=True)
class ScenePose:
    """Where the moving visible bodies are at one step, exactly as pybullet holds them.

    Attributes:
        target_position: target centre [m, world frame], (3,).
        drone_positions: drone centres of mass [m, world frame], (N, 3), drone id order.
        drone_orientations: quaternions (x, y, z, w), body to world, (N, 4), as pybullet
            returns them (not made canonical: the renderer gets the same numbers).
    """

    target_position: FloatArray
    drone_positions: FloatArray
    drone_orientations: FloatArray

    def __post_init__(self) -> None:
        target = np.array(self.target_position, dtype=float)
        positions = np.array(self.drone_positions, dtype=float).reshape(-1, 3)
        orientations = np.array(self.drone_orientations, dtype=float).reshape(-1, 4)
        if target.shape != (3,) or positions.shape[0] != orientations.shape[0]:
            raise ValueError(
                f"ScenePose needs a 3-vector target and as many drone positions as orientations, got shapes "
                f"{target.shape}, {positions.shape}, {orientations.shape}"
            )
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(positions)) and np.all(np.isfinite(orientations))):
            raise ValueError("ScenePose values must be finite")
        object.__setattr__(self, "target_position", target)
        object.__setattr__(self, "drone_positions", positions)
        object.__setattr__(self, "drone_orientations", orientations)


def build_visual_scene(client_id: int, scene: VisualScene, texture_dir: Path) -> int:
    """Create the ground and the target of ``scene`` in a pybullet client; return the target's body id.

    The ground texture PNG is written into ``texture_dir`` (which must outlive the client's use
    of it). Called by :class:`World` and by every render worker, so all hold the same scene:
    the same bodies, created in the same order, with the same numbers.
    """
    half = scene.ground_half_size
    cx, cy = scene.ground_centre
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    vertices = [[cx + dx, cy + dy, 0.0] for dx, dy in corners]
    tiles = 2.0 * half / GROUND_TILE_M
    uvs = [[0.0, 0.0], [tiles, 0.0], [tiles, tiles], [0.0, tiles]]
    visual = p.createVisualShape(
        p.GEOM_MESH,
        vertices=vertices,
        indices=[0, 1, 2, 0, 2, 3],
        uvs=uvs,
        normals=[[0.0, 0.0, 1.0]] * 4,
        physicsClientId=client_id,
    )
    ground = p.createMultiBody(0.0, -1, visual, physicsClientId=client_id)
    texture_path = Path(texture_dir) / "ground.png"
    _write_png(texture_path, ground_texture())
    texture = p.loadTexture(str(texture_path), physicsClientId=client_id)
    p.changeVisualShape(ground, -1, textureUniqueId=texture, rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=client_id)
    box = scene.target_size / 2.0
    target_visual = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=[box, box, box],
        rgbaColor=list(TARGET_RGBA),
        specularColor=[0.0, 0.0, 0.0],
        physicsClientId=client_id,
    )
    return int(
        p.createMultiBody(0.0, -1, target_visual, basePosition=list(scene.target_start), physicsClientId=client_id)
    )


def move_target(client_id: int, target_id: int, position: FloatArray) -> None:
    """Put the target's centre at ``position`` [m, world frame], axes along the world's."""
    p.resetBasePositionAndOrientation(
        target_id, [float(c) for c in position], [0.0, 0.0, 0.0, 1.0], physicsClientId=client_id
    )


def build_render_replica(client_id: int, scene: VisualScene, texture_dir: Path) -> tuple[int, tuple[int, ...]]:
    """A render-only copy of a world in a pybullet client: ``(target id, drone body ids)``.

    Ground and target by :func:`build_visual_scene`, then ``scene.drone_count`` drones by
    :class:`~.quadrotor.Quadrotor` (the same collision box, which is what the TinyRenderer
    draws), in the world's creation order. Nothing is simulated: :func:`place_bodies` puts the
    bodies where a world's :class:`ScenePose` says.
    """
    target_id = build_visual_scene(client_id, scene, texture_dir)
    params = QuadrotorParams()
    drones = tuple(
        Quadrotor(client_id, params, position=np.zeros(3), half_extents=scene.drone_half_extents).body_id
        for _ in range(scene.drone_count)
    )
    return target_id, drones


def place_bodies(client_id: int, target_id: int, drone_ids: Sequence[int], pose: ScenePose) -> None:
    """Move the target and the drones of a replica (:func:`build_render_replica`) to ``pose``."""
    if len(drone_ids) != pose.drone_positions.shape[0]:
        raise ValueError(
            f"place_bodies: {len(drone_ids)} drone bodies but a pose of {pose.drone_positions.shape[0]} drones"
        )
    move_target(client_id, target_id, pose.target_position)
    for body, position, orientation in zip(drone_ids, pose.drone_positions, pose.drone_orientations, strict=True):
        p.resetBasePositionAndOrientation(body, position.tolist(), orientation.tolist(), physicsClientId=client_id)


class World:
    """The pybullet world of one flycam run.

    Args:
        config: the scenario.
        quadrotor: physical parameters and gains of every drone (default: SPEC 5).
        neighbour_map: ``{agent_id: neighbour ids}`` overriding the ring neighbours.
        render_workers: "rendered" mode: number of render worker processes
            (:class:`~flycam_world.render_pool.RenderPool`); 0 renders in this process. The
            images are the same bit for bit either way.

    Use as a context manager, or call :meth:`close` (which also stops the render workers).
    """

    def __init__(
        self,
        config: WorldConfig,
        *,
        quadrotor: QuadrotorParams | None = None,
        neighbour_map: Mapping[int, Sequence[int]] | None = None,
        render_workers: int = 0,
    ) -> None:
        if isinstance(render_workers, bool) or not isinstance(render_workers, int) or render_workers < 0:
            raise ValueError(f"World: render_workers must be an integer >= 0, got {render_workers!r}")
        self._pool: RenderPool | None = None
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
        self.visual_scene = VisualScene.of_trajectory(self.trajectory, config.target_size, config.n_cameras)
        self._tmp = tempfile.TemporaryDirectory(prefix="flycam_world_")
        self._client = p.connect(p.DIRECT)
        self._closed = False
        try:
            configure_physics(self._client, self._sub_dt, self.params.gravity)
            self._target_id = build_visual_scene(self._client, self.visual_scene, Path(self._tmp.name))
            starts = formation_positions(n, config.formation_radius, config.altitude)
            start_velocity = np.array([config.start_speed, 0.0, 0.0])
            target0 = self.trajectory.position[0]
            self.takeoff_points: dict[int, FloatArray] = {}
            self.camera_mounts: dict[int, CameraMount] = {}
            self.camera_mountings: dict[int, FloatArray] = {}  # R_c(0), optical to body
            self.camera_mounting_quaternions: dict[int, FloatArray] = {}  # (x, y, z, w) of R_c(0)
            self._drones: dict[int, Quadrotor] = {}
            self._goals: dict[int, DroneGoal] = {}
            for i, start in zip(self.agent_ids, starts, strict=True):
                yaw = takeoff_yaw(config.takeoff_yaw, start, start_velocity)
                drone = Quadrotor(self._client, self.params, position=start, yaw=yaw, velocity=start_velocity)
                state = drone.state()
                self._drones[i] = drone
                self.takeoff_points[i] = start.copy()
                mount = CameraMount(config.camera_mount, state.rotation, state.position, target0)
                self.camera_mounts[i] = mount
                self.camera_mounting_quaternions[i] = mount.rigid_quaternion.copy()
                self.camera_mountings[i] = mount.rigid_mounting.copy()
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
            if render_workers > 0 and config.camera_mode == "rendered":
                from flycam_world.render_pool import RenderPool  # builds on this module

                self._pool = RenderPool(self.visual_scene, self.camera, render_workers)
        except Exception:
            self.close()
            raise
        self._step = 0
        self._observation: WorldObservation | None = None  # of the current step, images not included
        self._full_observation: WorldObservation | None = None  # the same with the images
        self._poses: dict[int, tuple[FloatArray, MountReading]] | None = None  # camera poses of the current step
        self._images: dict[int, NDArray[np.uint8]] = {}  # images of the current step rendered so far
        self._submitted = False  # the pool renders the current step
        self._submit_render(eager=True)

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

    @property
    def render_workers(self) -> int:
        """Number of render worker processes (0: images are rendered in this process)."""
        return 0 if self._pool is None else self._pool.workers

    @property
    def render_worker_pids(self) -> tuple[int, ...]:
        """Process ids of the render workers (empty without a pool)."""
        return () if self._pool is None else self._pool.pids

    def render_pool_ready(self) -> bool:
        """True when every render worker has built its scene (always true without a pool)."""
        self._require_open()
        return self._pool is None or self._pool.ready()

    def ground_truth(self) -> GroundTruth:
        """Ground truth of the current step (renders nothing)."""
        return self.sense(images=False).ground_truth

    def _mount_readings(self) -> dict[int, tuple[FloatArray, MountReading]]:
        """``{i: (camera centre [m, world], camera mount reading)}`` of the current step (cached).

        The camera centre is the drone's centre of mass.
        """
        if self._poses is None:
            self._poses = {}
            for i in self.agent_ids:
                state = self._drones[i].state()
                self._poses[i] = (state.position.copy(), self.camera_mounts[i].reading(state.rotation))
        return self._poses

    def _camera_poses(self) -> dict[int, tuple[FloatArray, FloatArray]]:
        """``{i: (camera centre [m, world], optical-to-world rotation)}`` of the current step (cached)."""
        return {i: (eye, reading.camera_rotation) for i, (eye, reading) in self._mount_readings().items()}

    def scene_pose(self) -> ScenePose:
        """Target and drone poses of the current step as pybullet holds them (what a renderer needs)."""
        self._require_open()
        bodies = [self._drones[i].body_id for i in self.agent_ids]
        poses = [p.getBasePositionAndOrientation(body, physicsClientId=self._client) for body in bodies]
        target, _ = p.getBasePositionAndOrientation(self._target_id, physicsClientId=self._client)
        return ScenePose(
            target_position=np.array(target, dtype=float),
            drone_positions=np.array([position for position, _ in poses], dtype=float).reshape(-1, 3),
            drone_orientations=np.array([orientation for _, orientation in poses], dtype=float).reshape(-1, 4),
        )

    def _submit_render(self, *, eager: bool = False) -> None:
        """With a pool: hand the current step's scene pose and camera poses to the workers.

        ``eager`` (at construction and after :meth:`apply`): not once the run is over, since
        nobody senses the last step of a finished run.
        """
        if self._pool is None or self._submitted or (eager and self.done):
            return
        poses = self._camera_poses()
        self._pool.submit(self.scene_pose(), [poses[i] for i in self.agent_ids])
        self._submitted = True

    def images_as_ready(self) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """The current step's camera images as ``(agent_id, RGB uint8 (H, W, 3))``, each as soon as it is ready.

        Images already rendered come first; then, with a pool, the others in the order the
        workers finish them, or, without one, in id order as they are rendered here. Every
        image of a step is rendered once (later calls and :meth:`sense` reuse them). Nothing in
        "projection" mode. Raises ``RuntimeError`` if the world steps while the iterator runs.
        """
        self._require_open()
        if self.config.camera_mode != "rendered":
            return
        k = self._step
        yield from list(self._images.items())
        if len(self._images) == len(self.agent_ids):
            return
        if self._pool is None:
            poses = self._camera_poses()
            for i in self.agent_ids:
                if i not in self._images:
                    eye, r_wc = poses[i]
                    self._images[i] = render_rgb(self._client, eye, r_wc, self.camera)
                    yield i, self._images[i]
                    self._check_same_step(k)
            return
        self._submit_render()
        for index, image in self._pool.results():
            agent_id = self.agent_ids[index]
            self._images[agent_id] = image
            yield agent_id, image
            self._check_same_step(k)

    def _check_same_step(self, step: int) -> None:
        if self._step != step:
            raise RuntimeError(f"World.images_as_ready: the world moved from step {step} to {self._step}")

    def sense(self, *, images: bool = True) -> WorldObservation:
        """Sensor readings of every drone and the ground truth at the current step (cached per step).

        With ``images=False`` the observation holds no images (``image`` is None) and nothing
        waits for rendering; :meth:`images_as_ready` gives them. In "projection" mode both are
        the same.
        """
        self._require_open()
        base = self._observe()
        if not images or self.config.camera_mode != "rendered":
            return base
        if self._full_observation is None:
            for _ in self.images_as_ready():
                pass
            agents = {i: replace(seen, image=self._images[i]) for i, seen in base.agents.items()}
            self._full_observation = replace(base, agents=agents)
        return self._full_observation

    def _observe(self) -> WorldObservation:
        """The current step's observation without images (cached)."""
        if self._observation is not None and self._observation.step == self._step:
            return self._observation
        k = self._step
        t = self.time
        states = {i: d.state() for i, d in self._drones.items()}
        positions = {i: s.position for i, s in states.items()}
        target = self.trajectory.position[k].copy()
        poses = self._mount_readings()
        agents: dict[int, AgentObservation] = {}
        cam_rotations = []
        for i in self.agent_ids:
            state = states[i]
            eye, mount = poses[i]
            r_wc = mount.camera_rotation
            cam_rotations.append(r_wc)
            projection = None
            if self.config.camera_mode != "rendered":
                projection = ideal_detection(target, self.config.target_size, eye, r_wc, self.camera.focal_px,
                                             self.camera.image_size)
            agents[i] = AgentObservation(
                agent_id=i,
                step=k,
                time=t,
                image=None,
                projection=projection,
                camera_mounting=mount.mounting.copy(),
                mounting_quaternion=mount.mounting_quaternion.copy(),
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
        move_target(self._client, self._target_id, self.trajectory.position[self._step])
        self._noise.advance()
        self._observation = None
        self._full_observation = None
        self._poses = None
        self._images = {}
        self._submitted = False
        self._submit_render(eager=True)

    # ---------------------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the pybullet client and delete the temporary files (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        try:
            if self._pool is not None:
                self._pool.close()
        finally:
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
