"""Camera footprints on the ground: where a pinhole camera's image border meets the plane z = 0.

Used by the top-view figure (:mod:`flycam_tools.plots`) and by the recorder's 3D markers
(:mod:`flycam_tools.scene3d`). Pure numpy; world frame ENU [m]; camera rotations map optical
coordinates (x right, y down, z forward) into world coordinates.
"""

from __future__ import annotations

import functools

import numpy as np

from flycam_agent.common.geometry import FloatArray

__all__ = ["FOOTPRINT_EDGE_SAMPLES", "FOOTPRINT_MAX_RANGE_M", "GROUND_Z_M", "footprint", "ground_hit", "ground_hits"]

GROUND_Z_M = 0.0
"""Height [m, world] of the ground plane the footprints are drawn on."""
FOOTPRINT_MAX_RANGE_M = 60.0
"""Footprint rays that miss the ground (or hit it farther than this, horizontally) are cut here [m]."""
FOOTPRINT_EDGE_SAMPLES = 12
MIN_DOWNWARD = 1e-6  # a ray must point down by at least this (z of a unit-ish direction) to hit the ground


def footprint(
    camera_position: FloatArray,
    camera_rotation: FloatArray,
    focal_px: float,
    width: int,
    height: int,
    *,
    ground_z: float = GROUND_Z_M,
    max_range: float = FOOTPRINT_MAX_RANGE_M,
) -> FloatArray:
    """Ground footprint of a pinhole camera: closed polygon (M, 2) of world xy points [m].

    The image border is sampled, each border pixel's ray (optical to world with
    ``camera_rotation``) is cut with the plane z = ``ground_z``; rays that point above the
    horizon, or meet the ground farther than ``max_range`` horizontally, end at
    ``max_range``. Exact for a camera looking down at the ground (a quadrilateral).
    Shape (0, 2) when no part of the image sees the ground.
    """
    rays = _border_rays(float(focal_px), int(width), int(height)) @ np.asarray(camera_rotation, dtype=float).T
    # (M, 3) world directions
    if not np.any(rays[:, 2] < -MIN_DOWNWARD):
        return np.empty((0, 2))  # the camera sees no ground at all
    out = ground_hits(camera_position, rays, ground_z=ground_z, max_range=max_range)
    return np.vstack([out, out[:1]])


@functools.lru_cache(maxsize=16)
def _border_rays(focal_px: float, width: int, height: int) -> FloatArray:
    """Rays (M, 3) through the sampled image border, optical frame (the same for every step of a run)."""
    half_w, half_h = width / 2.0, height / 2.0
    corners = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
    border = np.concatenate(
        [
            np.linspace(corners[j], corners[(j + 1) % 4], FOOTPRINT_EDGE_SAMPLES, endpoint=False)
            for j in range(len(corners))
        ]
    )
    rays = np.column_stack([border / focal_px, np.ones(len(border))])
    rays.setflags(write=False)  # shared by every call
    return rays


def ground_hits(
    position: FloatArray,
    directions: FloatArray,
    *,
    ground_z: float = GROUND_Z_M,
    max_range: float = FOOTPRINT_MAX_RANGE_M,
) -> FloatArray:
    """:func:`ground_hit` of many rays (M, 3) from one ``position`` at once: xy (M, 2) [m, world]."""
    pos, d = np.asarray(position, dtype=float), np.asarray(directions, dtype=float).reshape(-1, 3)
    horizontal = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_far = np.where(horizontal > 0, max_range / horizontal, np.inf)
        down = d[:, 2] < -MIN_DOWNWARD
        t = np.where(down, (ground_z - pos[2]) / np.where(down, d[:, 2], -1.0), np.inf)
    t = np.where(t > 0, np.minimum(t, t_far), t_far)
    finite = np.isfinite(t)
    return np.where(finite[:, None], pos[:2] + np.where(finite, t, 0.0)[:, None] * d[:, :2], pos[:2])


def ground_hit(
    position: FloatArray,
    direction: FloatArray,
    *,
    ground_z: float = GROUND_Z_M,
    max_range: float = FOOTPRINT_MAX_RANGE_M,
) -> FloatArray:
    """Where the ray from ``position`` [m] along ``direction`` (world) meets z = ``ground_z``: xy [m, world].

    A ray that does not point down, or meets the ground farther than ``max_range``
    horizontally, ends at that horizontal range; a vertical ray that never meets it ends at ``position``.
    """
    pos, d = np.asarray(position, dtype=float), np.asarray(direction, dtype=float)
    horizontal = float(np.hypot(d[0], d[1]))
    t_far = max_range / horizontal if horizontal > 0 else np.inf
    t = (ground_z - pos[2]) / d[2] if d[2] < -MIN_DOWNWARD else np.inf
    t = min(t, t_far) if t > 0 else t_far
    return np.asarray(pos[:2] + t * d[:2], dtype=float) if np.isfinite(t) else np.asarray(pos[:2], dtype=float)
