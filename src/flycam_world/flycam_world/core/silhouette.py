"""The ideal detector of the "projection" camera mode: the target as a perfect pixel detector sees it.

Pure numpy + OpenCV (no pybullet, no rclpy): both worlds use it, and the kinematic world draws its
rendered target with the same mask.

Rule (docs/DESIGN.md, "Ideal detector"): the target is the cube of side ``target_size`` centred on
its trajectory point, axes along the world's. Its 8 corners are projected with the pinhole model
(``geometry.project_points``), and the detection is the centroid of the pixel *centres* that lie
inside the convex hull of those projections (borders included), in centred image coordinates
(pixel (col, row) at ``u = col + 0.5 - W/2``, ``v = row + 0.5 - H/2``). That is exactly what the
agents' OpenCV detector computes on a rendered image (the centroid of the red pixels; pybullet's
TinyRenderer, with the half-pixel principal point shift of :mod:`.cameras`, fills the pixels whose
centres are covered). So:

- a target that is cut by the image border gives the centroid of its visible part, as rendered;
- a symmetric view gives u = 0 exactly (a mean of whole column indices), so the ``sgn`` of Eq. 2
  never sees floating-point dust (the exact centre projection gives u = -7e-15 px for a drone on
  the x axis, and sgn turns that into a full-size sideways push);
- the image position moves in the same pixel steps as the rendered one, so the Eq. 3 gate
  (``|a(k)| > |a(k - tau_a)|``) fires at the same steps.

Measured (reference loop, full dynamics, locked mount, goal heading): projection and rendered runs of
LT and ST at N = 6, 7 and 12 follow the same drone positions within 0.1 mm over 200 steps, against
0.23-0.81 m with the exact centre projection (test_projection_rendered.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flycam_agent.geometry import FloatArray, project_points

__all__ = ["NEAR_CLIP_M", "TargetSilhouette", "cube_corners", "ideal_detection", "silhouette_mask", "target_mask"]

#: a corner closer than this [m] along the optical axis (or behind) hides the target (renderer near plane)
NEAR_CLIP_M = 0.05
_MIN_POLYGON_VERTICES = 3
_CUBE_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


@dataclass(frozen=True)
class TargetSilhouette:
    """The ideal detector's view of the target in one camera.

    Attributes:
        u: centroid [px] of the covered pixel centres, centred, to the right; NaN when none.
        v: centroid [px], centred, downwards; NaN when none.
        pixel_count: number of pixels the target covers (0: not visible).
    """

    u: float
    v: float
    pixel_count: int

    @property
    def detected(self) -> bool:
        """True when the target covers at least one pixel."""
        return self.pixel_count > 0


def cube_corners(centre: FloatArray, size: float) -> FloatArray:
    """(8, 3) corners [m, world] of an axis-aligned cube of side ``size`` [m] centred at ``centre`` [m]."""
    if not (math.isfinite(size) and size > 0.0):
        raise ValueError(f"cube_corners: size must be a positive finite number [m], got {size!r}")
    return np.asarray(centre, dtype=float) + 0.5 * size * _CUBE_CORNER_SIGNS


def silhouette_mask(uv: FloatArray, image_size: int) -> NDArray[np.bool_]:
    """Pixels whose centres lie in the convex hull (borders included) of centred points ``uv`` [px], (n, 2).

    The hull comes from ``cv2.convexHull``; it is filled by a pixel-centre test rather than
    ``cv2.fillConvexPoly``, which also paints boundary pixels whose centres are outside (measured
    at k = 0: 23 % more pixels than the hull area and a +0.5 px bias of the centroid in v).
    """
    mask = np.zeros((image_size, image_size), dtype=bool)
    order = cv2.convexHull(uv.astype(np.float32), returnPoints=False).reshape(-1)
    hull = uv[order]
    if hull.shape[0] < _MIN_POLYGON_VERTICES:
        return mask
    low = np.floor(hull.min(axis=0) + image_size / 2.0 - 0.5).astype(int)
    high = np.ceil(hull.max(axis=0) + image_size / 2.0 - 0.5).astype(int)
    c0, r0 = np.maximum(low, 0)
    c1, r1 = np.minimum(high, image_size - 1)
    if c0 > c1 or r0 > r1:
        return mask
    centres_u = np.arange(c0, c1 + 1, dtype=float) + 0.5 - image_size / 2.0
    centres_v = np.arange(r0, r1 + 1, dtype=float) + 0.5 - image_size / 2.0
    u, v = np.meshgrid(centres_u, centres_v)
    edges = np.roll(hull, -1, axis=0) - hull
    cross = edges[:, 0, None, None] * (v - hull[:, 1, None, None]) - edges[:, 1, None, None] * (
        u - hull[:, 0, None, None]
    )
    inside = np.all(cross >= 0.0, axis=0) | np.all(cross <= 0.0, axis=0)
    mask[r0 : r1 + 1, c0 : c1 + 1] = inside
    return mask


def target_mask(
    target_position: FloatArray,
    target_size: float,
    camera_position: FloatArray,
    camera_rotation: FloatArray,
    focal_px: float,
    image_size: int,
) -> NDArray[np.bool_]:
    """(H, W) mask of the pixels the target cube covers; empty when a corner is within NEAR_CLIP_M or behind.

    ``camera_rotation`` is optical to world, positions are world [m].
    """
    eye = np.asarray(camera_position, dtype=float)
    rotation = np.asarray(camera_rotation, dtype=float)
    corners = cube_corners(target_position, target_size)
    depth = (corners - eye) @ rotation[:, 2]
    if not np.all(depth >= NEAR_CLIP_M):
        return np.zeros((image_size, image_size), dtype=bool)
    uv, _ = project_points(corners, eye, rotation, focal_px)
    return silhouette_mask(uv, image_size)


def ideal_detection(
    target_position: FloatArray,
    target_size: float,
    camera_position: FloatArray,
    camera_rotation: FloatArray,
    focal_px: float,
    image_size: int,
) -> TargetSilhouette:
    """The ideal detector (module docstring): centroid [px] and pixel count of the target's silhouette."""
    mask = target_mask(target_position, target_size, camera_position, camera_rotation, focal_px, image_size)
    rows, cols = np.nonzero(mask)
    count = int(rows.size)
    if count == 0:
        return TargetSilhouette(u=math.nan, v=math.nan, pixel_count=0)
    # the same expression as the agents' detector (detection.detect_target via geometry.pixel_to_centred)
    u = float(cols.mean()) + 0.5 - image_size / 2.0
    v = float(rows.mean()) + 0.5 - image_size / 2.0
    return TargetSilhouette(u=u, v=v, pixel_count=count)
