"""Figures of a flycam run (matplotlib, Agg canvas, no pyplot state).

- :func:`plot_ratios`: view ratio and detection ratio over the steps (cf. paper Fig. 4).
- :func:`plot_speeds`: mean formation speed and target speed over the steps (cf. Fig. 9).
- :func:`plot_formation`: formation error and formation-centre to target distance.
- :func:`plot_top_view`: target path, drone paths and the cameras' ground footprints at a
  few steps, world frame, equal aspect (cf. Fig. 8).

Each function writes one PNG and returns its path. Inputs are the arrays of
:mod:`flycam_tools.metrics`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flycam_agent.geometry import FloatArray
from flycam_tools.metrics import GroundTruthSeries, IntArray

__all__ = [
    "GROUND_Z_M",
    "choose_view_rows",
    "footprint",
    "plot_formation",
    "plot_ratios",
    "plot_speeds",
    "plot_top_view",
]

DPI = 120
WIDE_FIGSIZE_IN = (8.0, 4.0)
TALL_FIGSIZE_IN = (8.0, 6.0)
TOP_VIEW_FIGSIZE_IN = (9.0, 7.5)
RATIO_YLIM = (0.0, 1.05)
GROUND_Z_M = 0.0
"""Height [m, world] of the ground plane the footprints are drawn on."""
FOOTPRINT_MAX_RANGE_M = 60.0
"""Footprint rays that miss the ground (or hit it farther than this, horizontally) are cut here [m]."""
FOOTPRINT_EDGE_SAMPLES = 12
N_VIEW_STEPS = 4
TOP_VIEW_MARGIN_M = 5.0
FOOTPRINT_ALPHA = 0.12
MIN_DOWNWARD = 1e-6  # a ray must point down by at least this (z of a unit-ish direction) to hit the ground
LEGEND_FONTSIZE = "small"
MAX_LEGEND_DRONES = 12


def _new_figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    fig.savefig(out)
    return out


def _stats_label(name: str, series: FloatArray) -> str:
    if series.size == 0 or np.all(np.isnan(series)):
        return f"{name} (no data)"
    return f"{name} (mean {np.nanmean(series):.3f}, min {np.nanmin(series):.3f})"


def plot_ratios(
    steps: IntArray,
    ratios: Mapping[str, FloatArray | None],
    path: str | os.PathLike[str],
    *,
    title: str = "Target view ratio",
) -> Path:
    """Ratio series (each in [0, 1], one per name; None entries are skipped) over the step k."""
    fig = _new_figure(WIDE_FIGSIZE_IN)
    ax = fig.add_subplot()
    styles = ("-", "--", ":", "-.")
    drawn = 0
    for name, series in ratios.items():
        if series is None:
            continue
        values = np.asarray(series, dtype=float)
        ax.step(steps, values, where="post", linestyle=styles[drawn % len(styles)], label=_stats_label(name, values))
        drawn += 1
    ax.axhline(1.0, color="0.6", linewidth=0.8, zorder=0)
    ax.set_ylim(*RATIO_YLIM)
    ax.set_xlim(float(steps[0]), float(max(steps[-1], steps[0] + 1)))
    ax.set_xlabel("step k (dk = 0.04 s)")
    ax.set_ylabel("ratio of cameras [-]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="lower left", fontsize=LEGEND_FONTSIZE)
    return _save(fig, path)


def plot_speeds(
    steps: IntArray,
    formation: FloatArray,
    target: FloatArray,
    path: str | os.PathLike[str],
    *,
    title: str = "Formation and target speed",
) -> Path:
    """Mean horizontal drone speed and target speed [m/s] over the step k."""
    fig = _new_figure(WIDE_FIGSIZE_IN)
    ax = fig.add_subplot()
    ax.plot(steps, target, color="black", linewidth=2.0, label=f"target (mean {np.nanmean(target):.2f} m/s)")
    ax.plot(
        steps, formation, color="tab:blue", label=f"formation, mean over drones (mean {np.nanmean(formation):.2f} m/s)"
    )
    top = float(np.nanmax(np.concatenate([formation, target]))) if formation.size else 1.0
    ax.set_ylim(0.0, max(1.0, 1.1 * top))
    ax.set_xlim(float(steps[0]), float(max(steps[-1], steps[0] + 1)))
    ax.set_xlabel("step k (dk = 0.04 s)")
    ax.set_ylabel("horizontal speed [m/s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=LEGEND_FONTSIZE)
    return _save(fig, path)


def plot_formation(
    steps: IntArray,
    formation_error: FloatArray,
    centre_distance: FloatArray,
    path: str | os.PathLike[str],
    *,
    title: str = "Formation keeping",
) -> Path:
    """Formation error [m] (top) and formation-centre to target distance [m] (bottom) over the step k."""
    fig = _new_figure(TALL_FIGSIZE_IN)
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(steps, formation_error, color="tab:red", label="mean |d_ij(k) - d_ij(0)| over ring pairs")
    top.set_ylabel("formation error [m]")
    top.set_title(title)
    bottom.plot(steps, centre_distance, color="tab:green", label="|centroid_xy - target_xy|")
    bottom.set_ylabel("centre to target [m]")
    bottom.set_xlabel("step k (dk = 0.04 s)")
    for ax in (top, bottom):
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=LEGEND_FONTSIZE)
    return _save(fig, path)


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
    """
    half_w, half_h = width / 2.0, height / 2.0
    corners = np.array([[-half_w, -half_h], [half_w, -half_h], [half_w, half_h], [-half_w, half_h]])
    border = np.concatenate(
        [
            np.linspace(corners[j], corners[(j + 1) % 4], FOOTPRINT_EDGE_SAMPLES, endpoint=False)
            for j in range(len(corners))
        ]
    )
    rays_cam = np.column_stack([border / focal_px, np.ones(len(border))])
    rays = rays_cam @ np.asarray(camera_rotation, dtype=float).T  # (M, 3) world directions
    centre = np.asarray(camera_position, dtype=float)
    out = np.empty((len(rays), 2))
    for j, ray in enumerate(rays):
        horizontal = float(np.hypot(ray[0], ray[1]))
        t_far = max_range / horizontal if horizontal > 0 else np.inf
        t = (ground_z - centre[2]) / ray[2] if ray[2] < -MIN_DOWNWARD else np.inf
        t = min(t, t_far) if t > 0 else t_far
        out[j] = centre[:2] + t * ray[:2] if np.isfinite(t) else centre[:2]
    return np.vstack([out, out[:1]])


def choose_view_rows(n_steps: int, n_views: int = N_VIEW_STEPS) -> list[int]:
    """``n_views`` row indices spread evenly over ``n_steps`` rows, first and last included."""
    if n_steps <= 0:
        raise ValueError(f"need at least one step, got {n_steps}")
    if n_views <= 0:
        raise ValueError(f"need at least one view, got {n_views}")
    return sorted({round(x) for x in np.linspace(0, n_steps - 1, n_views)})


def _draw_views(ax: Axes, gt: GroundTruthSeries, rows: Sequence[int], colours: Sequence[object]) -> None:
    for row in rows:
        target = gt.target_position[row]
        for i in range(gt.n_agents):
            poly = footprint(gt.drone_position[row, i], gt.camera_rotation[row, i], gt.focal_px, gt.width, gt.height)
            ax.fill(poly[:, 0], poly[:, 1], color=colours[i], alpha=FOOTPRINT_ALPHA, linewidth=0)
            ax.plot(poly[:, 0], poly[:, 1], color=colours[i], linewidth=0.6, alpha=0.7)
            pos = gt.drone_position[row, i]
            ax.plot([pos[0], target[0]], [pos[1], target[1]], color=colours[i], linewidth=0.5, linestyle=":")
            ax.plot(pos[0], pos[1], marker="o", markersize=4, color=colours[i])
        ax.plot(target[0], target[1], marker="*", markersize=11, color="black", zorder=5)
        ax.annotate(
            f"k={int(gt.steps[row])}",
            (target[0], target[1]),
            textcoords="offset points",
            xytext=(6, 6),
            fontsize="small",
            fontweight="bold",
        )


def plot_top_view(
    gt: GroundTruthSeries,
    path: str | os.PathLike[str],
    *,
    n_views: int = N_VIEW_STEPS,
    title: str = "Top view",
) -> Path:
    """Target path, drone paths and, at ``n_views`` steps, camera ground footprints (world xy [m])."""
    fig = _new_figure(TOP_VIEW_FIGSIZE_IN)
    ax = fig.add_subplot()
    cmap = "tab10" if gt.n_agents <= 10 else "tab20"
    colour_map = matplotlib.colormaps[cmap]
    colours = [colour_map(i % colour_map.N) for i in range(gt.n_agents)]
    rows = choose_view_rows(gt.n_steps, n_views)
    _draw_views(ax, gt, rows, colours)
    for i, agent in enumerate(gt.agent_ids):
        label = f"drone {int(agent)}" if gt.n_agents <= MAX_LEGEND_DRONES else None
        ax.plot(gt.drone_position[:, i, 0], gt.drone_position[:, i, 1], color=colours[i], linewidth=1.2, label=label)
    ax.plot(gt.target_position[:, 0], gt.target_position[:, 1], color="black", linewidth=2.2, label="target")
    ax.plot([], [], color="0.5", alpha=0.5, linewidth=6, label="camera footprints")
    ax.plot([], [], color="0.3", linestyle=":", linewidth=0.8, label="drone to target")
    margin = TOP_VIEW_MARGIN_M
    xy = np.concatenate([gt.drone_position[:, :, :2].reshape(-1, 2), gt.target_position[:, :2]])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    steps_text = ", ".join(str(int(gt.steps[r])) for r in rows)
    ax.set_title(f"{title}\n(footprints on z = {GROUND_Z_M:g} m at k = {steps_text})")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=LEGEND_FONTSIZE)
    return _save(fig, path)
