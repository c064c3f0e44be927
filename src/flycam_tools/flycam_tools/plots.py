"""Figures of a flycam run (matplotlib, Agg canvas, no pyplot state).

- :func:`plot_ratios`: view ratio and detection ratio over the steps (cf. paper Fig. 4); the
  first series is a wide pale band under the others, so equal curves (a perfect run: both at 1)
  stay visible.
- :func:`plot_camera_timeline`: one row per camera, one colour per step: target in view and
  detected, in view but missed, out of view, ... (which camera lost the target, and when).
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
import matplotlib.colors
import matplotlib.patches
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from flycam_agent.common.geometry import FloatArray
from flycam_tools.footprints import GROUND_Z_M, footprint, ground_hit
from flycam_tools.metrics import GroundTruthSeries, IntArray

__all__ = [
    "GROUND_Z_M",
    "camera_states",
    "choose_view_rows",
    "footprint",
    "ground_hit",
    "plot_camera_timeline",
    "plot_formation",
    "plot_ratios",
    "plot_speeds",
    "plot_top_view",
    "ratio_figure",
]

DPI = 120
WIDE_FIGSIZE_IN = (8.0, 4.0)
TALL_FIGSIZE_IN = (8.0, 6.0)
TOP_VIEW_WIDTH_IN = 13.0
TOP_VIEW_MAIN_WIDTH_IN = 10.5  # the rest is the legend
TOP_VIEW_ROW_IN = 3.6  # height of the row of per-step panels
TOP_VIEW_TITLE_IN = 0.6
TOP_VIEW_ASPECT_RANGE = (0.3, 0.65)  # height/width of the path panel; data limits are padded to it
RATIO_YLIM = (0.0, 1.05)
N_VIEW_STEPS = 4
TOP_VIEW_MARGIN_M = 5.0
FOOTPRINT_ALPHA = 0.12
LEGEND_FONTSIZE = "small"
SMOOTH_MIN_STEPS = 400
"""Ratio plots of longer runs also show a moving mean (the raw 1/N steps blur into a band)."""
SMOOTH_WINDOW_STEPS = 25  # 1 s at dk = 0.04 s
RAW_ALPHA = 0.35
MAX_LEGEND_DRONES = 12
BAND_WIDTH_PT = 6.0
"""Line width of the first ratio series: a pale band that later (narrower) series are drawn inside."""
BAND_ALPHA = 0.45
LINE_WIDTH_PT = 1.5
TIMELINE_ROW_IN = 0.32
TIMELINE_BASE_IN = 1.9

CAMERA_STATES: tuple[tuple[str, str], ...] = (
    ("target in view, detected", "#2ca02c"),
    ("target in view, not detected", "#ff7f0e"),
    ("target out of view", "#d62728"),
    ("target out of view, yet detected", "#9467bd"),
    ("no detection message", "#c7c7c7"),
    ("detected", "#2ca02c"),
    ("not detected", "#d62728"),
    ("target in view", "#2ca02c"),
)
"""(label, colour) of each state code of :func:`camera_states`."""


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


def _moving_mean(values: FloatArray, window: int) -> FloatArray:
    """Centred moving mean over ``window`` samples (shorter at the ends), NaN-aware."""
    valid = np.isfinite(values)
    kernel = np.ones(window)
    total = np.convolve(np.where(valid, values, 0.0), kernel, mode="same")
    count = np.convolve(valid.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(total / count, dtype=float)


def plot_ratios(
    steps: IntArray,
    ratios: Mapping[str, FloatArray | None],
    path: str | os.PathLike[str],
    *,
    title: str = "Target view ratio",
) -> Path:
    """Ratio series (each in [0, 1], one per name; None entries are skipped) over the step k."""
    return _save(ratio_figure(steps, ratios, title=title), path)


def ratio_figure(
    steps: IntArray, ratios: Mapping[str, FloatArray | None], *, title: str = "Target view ratio"
) -> Figure:
    """The figure of :func:`plot_ratios`: the first series a wide pale band, the others narrower lines on top."""
    fig = _new_figure(WIDE_FIGSIZE_IN)
    ax = fig.add_subplot()
    styles = ("-", "--", ":", "-.")
    long_run = len(steps) > SMOOTH_MIN_STEPS
    drawn = 0
    for name, series in ratios.items():
        if series is None:
            continue
        values = np.asarray(series, dtype=float)
        colour = f"C{drawn}"
        band = drawn == 0 and not long_run  # the first series as a band, the others inside it
        zorder = 3 + drawn  # later series on top of the band
        ax.step(  # each value holds from its step to the next; the last one for one step
            np.append(steps, steps[-1] + 1),
            np.append(values, values[-1]),
            where="post",
            color=colour,
            linestyle="-" if band else styles[drawn % len(styles)],
            linewidth=0.6 if long_run else (BAND_WIDTH_PT if band else LINE_WIDTH_PT),
            alpha=RAW_ALPHA if long_run else (BAND_ALPHA if band else 1.0),
            zorder=zorder,
            label=_stats_label(name, values),
        )
        if long_run:  # thousands of 1/N jumps blur into a band: add a 1 s moving mean on top
            ax.plot(
                steps,
                _moving_mean(values, SMOOTH_WINDOW_STEPS),
                color=colour,
                linewidth=1.8,
                zorder=zorder + len(ratios),
                label=f"{name}, {SMOOTH_WINDOW_STEPS}-step moving mean",
            )
        drawn += 1
    ax.axhline(1.0, color="0.6", linewidth=0.8, zorder=0)
    ax.set_ylim(*RATIO_YLIM)
    ax.set_xlim(float(steps[0]), float(steps[-1] + 1))
    ax.set_xlabel("step k (dk = 0.04 s)")
    ax.set_ylabel("ratio of cameras [-]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if drawn:  # below the axes, so it never hides a dip of the curves
        fig.legend(loc="outside lower center", ncols=min(drawn, 2), fontsize=LEGEND_FONTSIZE)
    return fig


def camera_states(visible: FloatArray | None, detected: FloatArray | None) -> NDArray[np.int64]:
    """State code (index into :data:`CAMERA_STATES`) of each camera at each step, shape (K, N).

    ``visible`` (K, N): 1 target centre in the image (ground truth), 0 not, NaN unknown;
    ``detected`` (K, N): 1 the camera reported it, 0 not, NaN no message. Either may be None
    (not measured at all): the states then use the other one alone.
    """
    if visible is None and detected is None:
        raise ValueError("camera_states needs visibility, detections or both")
    ref = np.asarray(visible if visible is not None else detected, dtype=float)
    vis = np.full(ref.shape, np.nan) if visible is None else np.asarray(visible, dtype=float)
    det = np.full(ref.shape, np.nan) if detected is None else np.asarray(detected, dtype=float)
    if vis.shape != det.shape:
        raise ValueError(f"visible {vis.shape} and detected {det.shape} must have the same shape")
    states = np.full(ref.shape, 4, dtype=np.int64)  # no detection message
    if visible is None:
        states[det == 1] = 5
        states[det == 0] = 6
        return states
    if detected is None:
        states[vis == 1] = 7
        states[vis == 0] = 2
        return states
    states[(vis == 1) & (det == 1)] = 0
    states[(vis == 1) & (det == 0)] = 1
    states[(vis == 0) & (det == 0)] = 2
    states[(vis == 0) & (det == 1)] = 3
    return states


def plot_camera_timeline(
    steps: IntArray,
    agent_ids: Sequence[int],
    visible: FloatArray | None,
    detected: FloatArray | None,
    path: str | os.PathLike[str],
    *,
    title: str = "Which camera had the target",
) -> Path:
    """One row per camera over the step k, coloured by :func:`camera_states` (legend: the states that occur)."""
    states = camera_states(visible, detected)  # (K, N)
    n = states.shape[1]
    fig = _new_figure((WIDE_FIGSIZE_IN[0], TIMELINE_BASE_IN + TIMELINE_ROW_IN * n))
    ax = fig.add_subplot()
    colours = matplotlib.colors.ListedColormap([colour for _, colour in CAMERA_STATES])
    first, last = float(steps[0]), float(steps[-1] + 1)
    ax.imshow(states.T, aspect="auto", interpolation="nearest", cmap=colours, vmin=-0.5,
              vmax=len(CAMERA_STATES) - 0.5, extent=(first, last, n - 0.5, -0.5))
    ax.set_yticks(range(n), [f"fc{int(a)}" for a in agent_ids])
    ax.set_xlabel("step k (dk = 0.04 s)")
    ax.set_ylabel("camera")
    ax.set_title(title)
    present = sorted({int(s) for s in np.unique(states)})
    handles = [matplotlib.patches.Patch(color=CAMERA_STATES[s][1], label=CAMERA_STATES[s][0]) for s in present]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3), fontsize=LEGEND_FONTSIZE)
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


def choose_view_rows(n_steps: int, n_views: int = N_VIEW_STEPS) -> list[int]:
    """``n_views`` row indices spread evenly over ``n_steps`` rows, first and last included."""
    if n_steps <= 0:
        raise ValueError(f"need at least one step, got {n_steps}")
    if n_views <= 0:
        raise ValueError(f"need at least one view, got {n_views}")
    return sorted({round(x) for x in np.linspace(0, n_steps - 1, n_views)})


def _draw_rays(ax: Axes, gt: GroundTruthSeries, row: int, colours: Sequence[object]) -> None:
    """Drone markers and optical-axis view rays (drone -> where the optical axis meets the ground)."""
    for i in range(gt.n_agents):
        pos = gt.drone_position[row, i]
        hit = ground_hit(pos, gt.camera_rotation[row, i][:, 2])
        ax.plot([pos[0], hit[0]], [pos[1], hit[1]], color=colours[i], linewidth=0.9, linestyle="--")
        ax.plot(
            pos[0], pos[1], marker="o", markersize=5, color=colours[i], markeredgecolor="black", markeredgewidth=0.5
        )


def _draw_target(ax: Axes, gt: GroundTruthSeries, row: int, *, label: bool) -> None:
    target = gt.target_position[row]
    ax.plot(target[0], target[1], marker="*", markersize=13, color="gold", markeredgecolor="black", zorder=5)
    if label:
        ax.annotate(
            f"k={int(gt.steps[row])}",
            (target[0], target[1]),
            textcoords="offset points",
            xytext=(0, 9),
            ha="center",
            fontsize="small",
            fontweight="bold",
        )


def _step_panel(ax: Axes, gt: GroundTruthSeries, row: int, colours: Sequence[object], ratio: FloatArray | None) -> None:
    """Footprints, view rays and target at one step, zoomed on the formation."""
    for i in range(gt.n_agents):
        poly = footprint(gt.drone_position[row, i], gt.camera_rotation[row, i], gt.focal_px, gt.width, gt.height)
        if poly.size == 0:
            continue
        ax.fill(poly[:, 0], poly[:, 1], color=colours[i], alpha=FOOTPRINT_ALPHA, linewidth=0)
        ax.plot(poly[:, 0], poly[:, 1], color=colours[i], linewidth=0.8)
    _draw_rays(ax, gt, row, colours)
    _draw_target(ax, gt, row, label=False)
    xy = np.vstack([gt.drone_position[row, :, :2], gt.target_position[row, :2]])
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2.0
    half = float(np.max(xy.max(axis=0) - xy.min(axis=0))) / 2.0 + TOP_VIEW_MARGIN_M
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ratio_text = "" if ratio is None else f", r = {ratio[row]:.2f}"
    ax.set_title(f"k = {int(gt.steps[row])} (t = {gt.time[row]:.2f} s){ratio_text}", fontsize="medium")
    ax.set_xlabel("x (east) [m]")
    ax.grid(True, alpha=0.3)


def _pad_to_aspect(
    lo: FloatArray, hi: FloatArray, aspect_range: tuple[float, float]
) -> tuple[FloatArray, FloatArray, float]:
    """Grow the box [lo, hi] (xy [m]) symmetrically so that height/width lies in ``aspect_range``."""
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    width, height = float(hi[0] - lo[0]), float(hi[1] - lo[1])
    aspect = min(max(height / width, aspect_range[0]), aspect_range[1])
    centre = (lo + hi) / 2.0
    width, height = max(width, height / aspect), max(height, width * aspect)
    half = np.array([width, height]) / 2.0
    return centre - half, centre + half, height / width


def plot_top_view(
    gt: GroundTruthSeries,
    path: str | os.PathLike[str],
    *,
    n_views: int = N_VIEW_STEPS,
    view_ratio: FloatArray | None = None,
    title: str = "Top view",
) -> Path:
    """Top view, world xy [m], equal aspect (cf. paper Fig. 8).

    Upper panel: target path, drone paths, and at ``n_views`` steps the drones and their
    optical-axis view rays. Lower row: one panel per such step with the cameras' ground
    footprints (z = 0). ``view_ratio`` (K,), if given, is quoted in the panel titles.
    """
    rows = choose_view_rows(gt.n_steps, n_views)
    xy = np.concatenate([gt.drone_position[:, :, :2].reshape(-1, 2), gt.target_position[:, :2]])
    lo, hi = xy.min(axis=0) - TOP_VIEW_MARGIN_M, xy.max(axis=0) + TOP_VIEW_MARGIN_M
    lo, hi, aspect = _pad_to_aspect(lo, hi, TOP_VIEW_ASPECT_RANGE)
    main_height = TOP_VIEW_MAIN_WIDTH_IN * aspect
    fig = _new_figure((TOP_VIEW_WIDTH_IN, main_height + TOP_VIEW_ROW_IN + TOP_VIEW_TITLE_IN))
    grid = fig.add_gridspec(2, len(rows), height_ratios=(main_height, TOP_VIEW_ROW_IN))
    main = fig.add_subplot(grid[0, :])
    cmap = "tab10" if gt.n_agents <= 10 else "tab20"
    colour_map = matplotlib.colormaps[cmap]
    colours = [colour_map(i % colour_map.N) for i in range(gt.n_agents)]
    for i, agent in enumerate(gt.agent_ids):
        label = f"drone {int(agent)}" if gt.n_agents <= MAX_LEGEND_DRONES else None
        main.plot(gt.drone_position[:, i, 0], gt.drone_position[:, i, 1], color=colours[i], linewidth=1.2, label=label)
    main.plot(gt.target_position[:, 0], gt.target_position[:, 1], color="black", linewidth=2.2, label="target")
    for row in rows:
        _draw_rays(main, gt, row, colours)
        _draw_target(main, gt, row, label=True)
    main.plot([], [], color="0.3", linestyle="--", linewidth=0.9, label="optical axis to ground")
    main.plot([], [], color="0.5", alpha=0.4, linewidth=6, label="camera footprint (below)")
    main.set_xlim(lo[0], hi[0])
    main.set_ylim(lo[1], hi[1])
    main.set_aspect("equal", adjustable="box")
    main.set_xlabel("x (east) [m]")
    main.set_ylabel("y (north) [m]")
    main.set_title(title)
    main.grid(True, alpha=0.3)
    handles, labels = main.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=LEGEND_FONTSIZE)
    for col, row in enumerate(rows):
        panel = fig.add_subplot(grid[1, col])
        _step_panel(panel, gt, row, colours, view_ratio)
        if col == 0:
            panel.set_ylabel("y (north) [m]")
    return _save(fig, path)
