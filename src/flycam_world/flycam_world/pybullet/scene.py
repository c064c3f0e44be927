"""What the pybullet cameras can see: the textured ground, the red target and the drones' boxes.

Built in the world's own pybullet client and, bit for bit the same, in every render worker's
(:mod:`flycam_world.pybullet.render_pool`): :class:`VisualScene` describes the scene (picklable),
:func:`build_visual_scene` creates the ground and the target, :func:`build_render_replica` adds the
drones' collision boxes (which TinyRenderer draws), :class:`ScenePose` and :func:`place_bodies`
move a replica to a world's poses.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray
from flycam_world.core.se3 import QuadrotorParams
from flycam_world.core.trajectories import Trajectory
from flycam_world.pybullet._pybullet import p
from flycam_world.pybullet.quadrotor import DEFAULT_BODY_HALF_EXTENTS_M, Quadrotor

__all__ = [
    "GROUND_TILE_M",
    "TARGET_RGBA",
    "ScenePose",
    "VisualScene",
    "build_render_replica",
    "build_visual_scene",
    "ground_texture",
    "move_target",
    "place_bodies",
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


