"""Frames of the best-view video: a synthetic camera view and the composed video frame.

- :func:`synthetic_view`: what a pinhole camera sees of a checkered ground plane and the cubic
  target, for bags recorded in projection mode (no images). Rendered from ground truth with
  :func:`flycam_agent.geometry.project_points`, so the target lands exactly where the
  projection put it.
- :func:`compose_frame`: one video frame: a caption bar ("step k  camera i"), the chosen
  camera's image enlarged (nearest neighbour) with the detected target marked by a cross,
  and a strip of every camera's image at native size below, the chosen one framed.

Images are RGB ``uint8`` arrays (H, W, 3), as in ``sensor_msgs/Image`` ``rgb8``; the
composed frame is BGR, as ``cv2.VideoWriter`` wants it. Image coordinates are centred
(u right, v down, pixels), as everywhere in flycam: pixel (col, row) has its centre at
``u = col + 0.5 - W/2``.

Pure numpy + OpenCV: no rclpy, no message types.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray, project_points

__all__ = [
    "DEFAULT_SCALE",
    "FrameLayout",
    "TileInfo",
    "UInt8Image",
    "compose_frame",
    "frame_layout",
    "synthetic_view",
]

UInt8Image = NDArray[np.uint8]

DEFAULT_SCALE = 4
"""The chosen camera's image is enlarged this many times (nearest neighbour)."""
CAPTION_HEIGHT_PX = 32
STRIP_COLUMNS_MAX = 6
"""At most this many cameras per row of the strip; more cameras wrap onto further rows."""
TILE_GAP_PX = 6
LABEL_HEIGHT_PX = 16
FRAME_ALIGN_PX = 16
"""Frame sides are padded to a multiple of this (MPEG-4 encoders want even, ideally 16-aligned, sides)."""
MARGIN_PX = 8

BACKGROUND_BGR = (32, 32, 32)
CAPTION_BGR = (255, 255, 255)
LABEL_BGR = (200, 200, 200)
CHOSEN_BGR = (0, 215, 255)  # amber frame around the chosen camera's tile
CROSS_BGR = (0, 255, 0)
NOT_DETECTED_BGR = (0, 0, 255)
FONT = cv2.FONT_HERSHEY_SIMPLEX
CAPTION_FONT_SCALE = 0.7
LABEL_FONT_SCALE = 0.4
CROSS_SIZE_BIG_PX = 24
CROSS_SIZE_TILE_PX = 9
CHOSEN_BORDER_PX = 3

# synthetic view
SKY_RGB = (150, 190, 235)
GROUND_LIGHT_RGB = (110, 150, 90)
GROUND_DARK_RGB = (80, 115, 65)
TARGET_RGB = (220, 30, 30)
CHECKER_SIDE_M = 2.0
"""Side of the ground checkerboard squares of the synthetic view [m]."""
GROUND_Z_M = 0.0
MIN_DOWNWARD = 1e-9  # a ray must point down at least this much (world z) to reach the ground
CUBE_CORNERS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])


def _check_image(name: str, image: UInt8Image) -> None:
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name} must be an RGB uint8 image of shape (H, W, 3), got {image.dtype} {image.shape}")


def synthetic_view(
    camera_position: FloatArray,
    camera_rotation: FloatArray,
    target_position: FloatArray,
    *,
    focal_px: float,
    width: int,
    height: int,
    target_size: float = 1.0,
) -> UInt8Image:
    """RGB image (height, width, 3) of the ground plane z = 0 and the cubic target, seen by a pinhole camera.

    Args:
        camera_position: camera centre [m; world ENU], shape (3,).
        camera_rotation: optical (x right, y down, z forward) to world rotation, shape (3, 3).
        target_position: centre of the cubic target [m; world ENU], shape (3,).
        focal_px: focal length [px], > 0.
        width, height: image size [px], > 0.
        target_size: side of the cube [m], > 0.

    The ground is a checkerboard of :data:`CHECKER_SIDE_M` squares fixed in the world (so the
    motion of the camera shows), the sky is plain, the target is its cube's projected convex
    hull filled red; it is left out when a corner is behind the camera.
    """
    if not (math.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"focal_px must be a positive finite number of pixels, got {focal_px}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height} px")
    if not (math.isfinite(target_size) and target_size > 0):
        raise ValueError(f"target_size must be a positive finite length [m], got {target_size}")
    centre = np.asarray(camera_position, dtype=float).reshape(3)
    rotation = np.asarray(camera_rotation, dtype=float).reshape(3, 3)
    cols, rows = np.meshgrid(np.arange(width) + 0.5 - width / 2.0, np.arange(height) + 0.5 - height / 2.0)
    rays_optical = np.stack([cols / focal_px, rows / focal_px, np.ones_like(cols)], axis=-1)  # (H, W, 3)
    rays = rays_optical @ rotation.T  # world directions
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = SKY_RGB
    down = rays[..., 2] < -MIN_DOWNWARD
    depth = np.where(down, (GROUND_Z_M - centre[2]) / np.where(down, rays[..., 2], -1.0), 0.0)
    hits = centre[:2] + depth[..., None] * rays[..., :2]
    parity = (np.floor(hits[..., 0] / CHECKER_SIDE_M) + np.floor(hits[..., 1] / CHECKER_SIDE_M)).astype(np.int64) % 2
    ground = down & (depth > 0)
    image[ground & (parity == 0)] = GROUND_LIGHT_RGB
    image[ground & (parity == 1)] = GROUND_DARK_RGB
    corners = np.asarray(target_position, dtype=float).reshape(3) + target_size * CUBE_CORNERS
    uv, in_front = project_points(corners, centre, rotation, focal_px)
    if np.all(in_front):
        image[_inside_convex_hull(uv, cols, rows)] = TARGET_RGB
    return image


def _inside_convex_hull(points: FloatArray, u: FloatArray, v: FloatArray) -> NDArray[np.bool_]:
    """Mask of the pixel centres (u, v) [px, centred] inside the convex hull of ``points`` (n, 2) [px, centred]."""
    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if hull.shape[0] < 3:
        return np.zeros(u.shape, dtype=bool)
    edges = np.roll(hull, -1, axis=0) - hull
    # cross product of each edge with (pixel - edge start): one sign for every edge means inside
    cross = edges[:, 0, None, None] * (v[None] - hull[:, 1, None, None]) - edges[:, 1, None, None] * (
        u[None] - hull[:, 0, None, None]
    )
    return np.asarray(np.all(cross >= 0, axis=0) | np.all(cross <= 0, axis=0), dtype=bool)


@dataclass(frozen=True)
class TileInfo:
    """One camera of the strip.

    Attributes:
        label: text under the tile, e.g. "3".
        image: the camera's RGB image (H, W, 3).
        detection_uv: detected target, centred image coordinates (u right, v down) [px]; None if not detected.
    """

    label: str
    image: UInt8Image
    detection_uv: tuple[float, float] | None


@dataclass(frozen=True)
class FrameLayout:
    """Where everything goes in a frame [px, frame coordinates: x right, y down, origin top left]."""

    width: int
    height: int
    big_origin: tuple[int, int]
    tile_origins: tuple[tuple[int, int], ...]
    scale: int


def frame_layout(n_cameras: int, image_width: int, image_height: int, *, scale: int = DEFAULT_SCALE) -> FrameLayout:
    """The layout of a frame for ``n_cameras`` images of ``image_width`` x ``image_height`` px."""
    if n_cameras < 1:
        raise ValueError(f"a frame needs at least one camera, got {n_cameras}")
    if image_width <= 0 or image_height <= 0:
        raise ValueError(f"image size must be positive, got {image_width}x{image_height} px")
    if scale < 1:
        raise ValueError(f"scale must be a whole number >= 1, got {scale}")
    big_w, big_h = image_width * scale, image_height * scale
    columns = min(n_cameras, STRIP_COLUMNS_MAX)
    rows = math.ceil(n_cameras / columns)
    tile_w, tile_h = image_width + TILE_GAP_PX, image_height + LABEL_HEIGHT_PX + TILE_GAP_PX
    strip_w = columns * tile_w - TILE_GAP_PX
    content_w = max(big_w, strip_w) + 2 * MARGIN_PX
    content_h = CAPTION_HEIGHT_PX + big_h + MARGIN_PX + rows * tile_h
    width = math.ceil(content_w / FRAME_ALIGN_PX) * FRAME_ALIGN_PX
    height = math.ceil(content_h / FRAME_ALIGN_PX) * FRAME_ALIGN_PX
    big_origin = ((width - big_w) // 2, CAPTION_HEIGHT_PX)
    strip_x0 = (width - strip_w) // 2
    strip_y0 = CAPTION_HEIGHT_PX + big_h + MARGIN_PX
    tiles = tuple(
        (strip_x0 + (i % columns) * tile_w, strip_y0 + (i // columns) * tile_h) for i in range(n_cameras)
    )
    return FrameLayout(width=width, height=height, big_origin=big_origin, tile_origins=tiles, scale=scale)


def _pixel_of(uv: tuple[float, float], width: int, height: int, scale: int) -> tuple[int, int]:
    """Frame-pixel offset of centred image coordinates in an image shown ``scale`` times enlarged."""
    u, v = uv
    return math.floor((u + width / 2.0) * scale), math.floor((v + height / 2.0) * scale)


def compose_frame(
    tiles: Sequence[TileInfo],
    chosen: int,
    caption: str,
    *,
    scale: int = DEFAULT_SCALE,
    layout: FrameLayout | None = None,
) -> UInt8Image:
    """One BGR video frame: ``caption`` on top, ``tiles[chosen]`` enlarged ``scale`` times, all tiles below.

    Every tile must have the same image size. The enlarged view is exactly the chosen image
    repeated ``scale`` x ``scale`` (nearest neighbour) apart from the cross drawn on the detected
    target; a camera without a detection gets "not detected" written under its image instead.
    """
    if not tiles:
        raise ValueError("compose_frame needs at least one tile, got none")
    if not 0 <= chosen < len(tiles):
        raise ValueError(f"chosen tile {chosen} is out of range 0..{len(tiles) - 1}")
    for tile in tiles:
        _check_image(f"image of camera {tile.label}", tile.image)
    height, width = tiles[0].image.shape[:2]
    if any(t.image.shape[:2] != (height, width) for t in tiles):
        raise ValueError(f"every camera image must be {width}x{height} px, got {[t.image.shape for t in tiles]}")
    lay = layout if layout is not None else frame_layout(len(tiles), width, height, scale=scale)
    frame = np.empty((lay.height, lay.width, 3), dtype=np.uint8)
    frame[:] = BACKGROUND_BGR
    cv2.putText(frame, caption, (MARGIN_PX, CAPTION_HEIGHT_PX - 10), FONT, CAPTION_FONT_SCALE, CAPTION_BGR, 2,
                cv2.LINE_AA)

    chosen_tile = tiles[chosen]
    big = np.repeat(np.repeat(chosen_tile.image[..., ::-1], lay.scale, axis=0), lay.scale, axis=1)
    x0, y0 = lay.big_origin
    frame[y0:y0 + big.shape[0], x0:x0 + big.shape[1]] = big
    if chosen_tile.detection_uv is not None:
        px, py = _pixel_of(chosen_tile.detection_uv, width, height, lay.scale)
        cv2.drawMarker(frame, (x0 + px, y0 + py), CROSS_BGR, cv2.MARKER_CROSS, CROSS_SIZE_BIG_PX, 2)
    else:
        cv2.putText(frame, "not detected", (x0 + MARGIN_PX, y0 + big.shape[0] - MARGIN_PX), FONT,
                    CAPTION_FONT_SCALE, NOT_DETECTED_BGR, 2, cv2.LINE_AA)

    for index, (tile, (tx, ty)) in enumerate(zip(tiles, lay.tile_origins, strict=True)):
        frame[ty:ty + height, tx:tx + width] = tile.image[..., ::-1]
        if tile.detection_uv is not None:
            px, py = _pixel_of(tile.detection_uv, width, height, 1)
            cv2.drawMarker(frame, (tx + px, ty + py), CROSS_BGR, cv2.MARKER_CROSS, CROSS_SIZE_TILE_PX, 1)
        label = tile.label if tile.detection_uv is not None else f"{tile.label} (none)"
        cv2.putText(frame, label, (tx, ty + height + LABEL_HEIGHT_PX - 4), FONT, LABEL_FONT_SCALE,
                    CHOSEN_BGR if index == chosen else LABEL_BGR, 1, cv2.LINE_AA)
        if index == chosen:
            cv2.rectangle(frame, (tx - CHOSEN_BORDER_PX, ty - CHOSEN_BORDER_PX),
                          (tx + width + CHOSEN_BORDER_PX - 1, ty + height + CHOSEN_BORDER_PX - 1), CHOSEN_BGR,
                          CHOSEN_BORDER_PX - 1)
    return frame
