"""``flycam-figures``: the paper's experiment figures (Sec. VI, Figs. 4-7 and 9) and the beyond-the-paper ones.

Reads the results of the shipped sweeps (``flycam_tools/sweeps/fig*.yaml`` and ``beyond_*.yaml``) from the
sweep cache, runs the missing ones through :func:`flycam_tools.sweep.run_sweep` (unless ``--no-run``),
and writes one PNG per figure plus ``tables.md`` (the numbers behind them) into the output directory::

    flycam-figures [--cache runs/sweep-cache] [--out docs/figures] [--scheduler tcp://HOST:PORT] [--local pool|dask]
                   [--jobs J] [--no-run] [--only fig4,fig9]

The missing runs go where flycam-sweep sends them (``--scheduler``, ``$FLYCAM_SCHEDULER``, docs/CLUSTER.md).

A cached result is found by its key (:func:`flycam_tools.sweep.cache_key`) or, failing that, by content:
a stored result whose scenario equals the wanted one on every stored key, the wanted scenario's other
keys being at their defaults (fields added to :class:`~flycam_agent.scenario.Scenario` later with
defaults that keep the behaviour, so older results stay usable), stored by the same flycam version
(a new version may change the models). Figures whose runs are missing are
drawn from the runs that are there, with a note (``--no-run``; a sweep with none is skipped). The wall
time is printed at the end.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import flycam_tools
from flycam_agent.common.scenario import Scenario
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import FlycamError
from flycam_tools.metrics import lost_recovery, turn_response, turn_steps
from flycam_tools.sweep import (
    DEFAULT_CACHE,
    Sweep,
    add_cluster_arguments,
    cache_key,
    cluster_options,
    load_sweep,
    run_sweep,
    sweep_file,
)
from flycam_world.core.trajectories import load_trajectory

__all__ = [
    "FIGURES",
    "ResultIndex",
    "Results",
    "main",
    "make_figures",
    "moving_mean",
]

PROG = "flycam-figures"
DEFAULT_OUT = pathlib.Path("docs") / "figures"
DPI = 110
PANEL_IN = (4.6, 3.4)  # width, height of one panel [in]
RATIO_YLIM = (-0.03, 1.05)
SMOOTH_STEPS = 25  # moving mean of long ratio series: 1 s at dk = 0.04 s
SMOOTH_MIN_STEPS = 400  # series longer than this are drawn smoothed (the raw 1/N steps blur into a band)
N_COLOURS = {6: "tab:blue", 8: "tab:orange", 10: "tab:green", 12: "tab:red"}
HEADING_MARKERS = {"goal": "o", "velocity": "s", "hold": "^"}
HEADING_COLOURS = {"goal": "tab:blue", "velocity": "tab:orange", "hold": "tab:green"}
SPEED_COLOURS = {0.0: "cyan", 0.5: "black", 1.0: "green", 2.0: "gold", 3.0: "tab:orange", 4.0: "magenta",
                 5.0: "tab:blue"}
"""Start speed [m/s] -> colour, after the paper's Fig. 9 legend (cyan 0, dotted black 0.5, green 1, magenta 4,
dotted blue 5; the paper's colours for 2 and 3 m/s are lost in the text)."""
DOTTED_SPEEDS = (0.5, 5.0)
FULL_RATIO = 1.0


# ----------------------------------------------------------------------------------------------- results
class ResultIndex:
    """The results stored in a sweep cache directory, found by key or by content (module docstring)."""

    def __init__(self, cache: pathlib.Path) -> None:
        self._cache = cache
        self._defaults = {f.name: f.default for f in dataclasses.fields(Scenario)}
        self._stored: list[tuple[dict[str, Any], pathlib.Path]] | None = None

    def _scan(self) -> list[tuple[dict[str, Any], pathlib.Path]]:
        if self._stored is None:
            self._stored = []
            for path in sorted(self._cache.glob("*.json")):
                try:
                    stored = json.loads(path.read_text(encoding="utf-8"))
                except (OSError, json.JSONDecodeError):
                    continue
                scenario = stored.get("scenario") if isinstance(stored, dict) else None
                # results of another flycam version may come from other models (e.g. the camera
                # mount before 0.2.0): only the exact key finds those, never the content lookup
                if isinstance(scenario, dict) and stored.get("version") == flycam_tools.__version__:
                    self._stored.append((scenario, path))
        return self._stored

    def find(self, scenario: Scenario) -> pathlib.Path | None:
        """Path of the stored result of ``scenario``, or None."""
        exact = self._cache / f"{cache_key(scenario)}.json"
        if exact.is_file():
            return exact
        wanted = scenario.as_dict()
        for stored, path in self._scan():
            if set(stored) - set(wanted):
                continue
            if all(stored[k] == v if k in stored else v == self._defaults[k] for k, v in wanted.items()):
                return path
        return None

    def forget(self) -> None:
        """Drop the content index (after new results were written)."""
        self._stored = None


@dataclasses.dataclass(frozen=True)
class Results:
    """The runs of one sweep: grid values and result dict (summary + ``series``), in grid order."""

    sweep: Sweep
    rows: tuple[tuple[dict[str, Any], dict[str, Any]], ...]

    def select(self, **values: Any) -> list[tuple[dict[str, Any], dict[str, Any]]]:
        """The rows whose grid values (or fixed scenario values) equal ``values``."""
        out = []
        for grid, result in self.rows:
            scenario = result.get("scenario", {})
            if all(grid.get(k, scenario.get(k)) == v for k, v in values.items()):
                out.append((grid, result))
        return out

    def one(self, **values: Any) -> dict[str, Any]:
        """The single row matching ``values`` (ValueError if there is not exactly one)."""
        rows = self.select(**values)
        if len(rows) != 1:
            raise ValueError(f"{self.sweep.name}: {len(rows)} runs match {values}, expected 1")
        return rows[0][1]

    def values(self, axis: str) -> list[Any]:
        """The distinct values of grid axis ``axis``, in grid order."""
        seen: list[Any] = []
        for grid, _ in self.rows:
            if grid[axis] not in seen:
                seen.append(grid[axis])
        return seen


def load_results(
    name: str, index: ResultIndex, *, cache: pathlib.Path, run: bool, cluster: Mapping[str, Any] | None = None
) -> Results | None:
    """The results of shipped sweep ``name``; missing runs are run (``run``) or the sweep is skipped (None).

    ``cluster``: where the missing runs go (keyword arguments of :func:`flycam_tools.sweep.run_sweep`).
    """
    sweep = load_sweep(sweep_file(name))
    found = [index.find(scenario) for _, scenario in sweep.runs]
    missing = tuple(run_ for run_, path in zip(sweep.runs, found, strict=True) if path is None)
    if missing and run:
        outcome = run_sweep(Sweep(name=sweep.name, axes=sweep.axes, runs=missing), cache=cache, **(cluster or {}))
        failed = [result["error"] for result in outcome if "error" in result]
        if failed:
            raise FlycamError(f"{name}: {len(failed)} of {len(missing)} runs failed, first: {failed[0]}")
        index.forget()
        found = [index.find(scenario) for _, scenario in sweep.runs]
        if any(path is None for path in found):
            raise FlycamError(f"{name}: runs are still missing from {cache} after running them")
    elif missing:
        if len(missing) == len(sweep.runs):
            print(f"{PROG}: {name}: none of its {len(sweep.runs)} runs is in {cache}; skipped", file=sys.stderr)
            return None
        print(f"{PROG}: {name}: {len(missing)} of {len(sweep.runs)} runs not in {cache}; drawn partially "
              f"(missing: {[grid for grid, _ in missing]})", file=sys.stderr)
    rows = [(grid, json.loads(path.read_text(encoding="utf-8")))
            for (grid, _), path in zip(sweep.runs, found, strict=True) if path is not None]
    return Results(sweep=sweep, rows=tuple(rows))


# ----------------------------------------------------------------------------------------------- helpers
def moving_mean(values: Sequence[float], window: int) -> np.ndarray:
    """Centred moving mean over ``window`` samples (shorter at the ends, same length as ``values``)."""
    if window < 1:
        raise ValueError(f"window must be >= 1 sample, got {window}")
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return x
    kernel = np.ones(window)
    total = np.convolve(x, kernel, mode="same")
    count = np.convolve(np.ones_like(x), kernel, mode="same")
    return np.asarray(total / count)


def _figure(rows: int, cols: int) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(PANEL_IN[0] * cols, PANEL_IN[1] * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(np.asarray(fig.subplots(rows, cols, squeeze=False)))
    return fig, axes


def _save(fig: Figure, out: pathlib.Path) -> pathlib.Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _ratio_axes(ax: Axes, xlabel: str) -> None:
    ax.set_ylim(*RATIO_YLIM)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("ratio of cameras viewing the target")
    ax.grid(alpha=0.3)


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.3f}"
    return str(value)


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- figures
def fig4(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Paper Fig. 4: view ratio over time on T1 and T2 per N (projection), the rendered runs over them,
    the target's turns shaded; the table compares the ratio in and out of the turns."""
    res = results["fig4_ratio_t1_t2"]
    rendered = results.get("t1_t2")
    trajectories = res.values("trajectory")
    fig, axes = _figure(1, len(trajectories))
    table = []
    for c, traj in enumerate(trajectories):
        ax = axes[0, c]
        turning: np.ndarray | None = None
        runs = [("projection", grid, result) for grid, result in res.select(trajectory=traj)]
        runs += [("rendered", grid, result) for grid, result in rendered.select(trajectory=traj)] if rendered else []
        for camera, grid, result in runs:
            n = grid["n_cameras"]
            ratio = result["series"]["view_ratio"]
            steps = result["series"]["step"]
            turning = _turns(result)
            y = moving_mean(ratio, SMOOTH_STEPS) if len(ratio) > SMOOTH_MIN_STEPS else np.asarray(ratio)
            mean = result["view_ratio_mean"]
            if camera == "projection":
                ax.plot(steps, y, color=N_COLOURS.get(n), lw=1.0, label=f"N={n} (mean {mean:.2f})")
            else:
                ax.plot(steps, y, color=N_COLOURS.get(n), lw=1.6, ls=":", label=f"N={n} rendered ({mean:.2f})")
            turns = turn_response(ratio, turning)
            table.append((traj, n, camera, result["view_ratio_mean"], result["view_ratio_min"],
                          turns["ratio_in_turns"], turns["ratio_outside_turns"],
                          f"{turns['turns_with_dip']} of {turns['turns']}", turns["recovery_steps_max"],
                          result["first_step_below_one"]))
        if turning is not None:
            _shade(ax, turning, "target turning")
        _ratio_axes(ax, "time step k")
        ax.set_title(f"({'ab'[c] if c < 2 else c}) {traj}: view ratio ({SMOOTH_STEPS}-step mean)", fontsize="medium")
        ax.legend(fontsize="small", loc="lower left")
    fig.suptitle("Fig. 4: view ratio over time, goal heading, locked mount (solid: projection, dotted: rendered)")
    text = _table(("trajectory", "N", "camera", "mean ratio", "min ratio", "mean in turns", "mean outside turns",
                   "turns with a dip", "max steps to recover after a turn", "first step < 1"), table)
    return [_save(fig, out / "fig4_ratio_t1_t2.png")], text


def _turns(result: Mapping[str, Any]) -> np.ndarray:
    """The target's turn mask (metrics.turn_steps) over the steps of a stored result."""
    scenario = result["scenario"]
    trajectory = load_trajectory(str(scenario["trajectory"]))
    steps = np.asarray(result["series"]["step"], dtype=int)
    return turn_steps(trajectory.velocity[steps], float(scenario["control_period"]))


def _shade(ax: Axes, mask: np.ndarray, label: str) -> None:
    """Grey spans over the runs of True in ``mask`` (index = step)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for i, (start, end) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(start, end, color="grey", alpha=0.2, label=label if i == 0 else None)


def mount_heading(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Camera mount x heading mode: mean (bar) and minimum (marker) view ratio on each trajectory."""
    res = results["mount_heading"]
    trajectories = res.values("trajectory")
    mounts = res.values("camera_mount")
    headings = res.values("heading_mode")
    fig, axes = _figure(1, len(trajectories))
    width = 0.8 / max(1, len(headings))
    table = []
    for c, traj in enumerate(trajectories):
        ax = axes[0, c]
        for h, heading in enumerate(headings):
            xs, means, mins = [], [], []
            for m, mount in enumerate(mounts):
                for _, result in res.select(trajectory=traj, camera_mount=mount, heading_mode=heading):
                    xs.append(m + (h - (len(headings) - 1) / 2) * width)
                    means.append(result["view_ratio_mean"])
                    mins.append(result["view_ratio_min"])
                    table.append((traj, mount, heading, result["n_cameras"], result["view_ratio_mean"],
                                  result["view_ratio_min"], result["first_step_below_one"],
                                  result["centre_distance_mean"]))
            colour = HEADING_COLOURS.get(heading)
            ax.bar(xs, means, width=width * 0.95, color=colour, label=f"{heading}: mean")
            ax.plot(xs, mins, linestyle="none", marker=HEADING_MARKERS.get(heading, "o"), color="black", ms=6,
                    mfc="white", label=f"{heading}: min")
        ax.set_xticks(range(len(mounts)), list(mounts))
        _ratio_axes(ax, "camera mount")
        ax.set_title(f"{traj}", fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(headings) * 2, fontsize="small")
    fig.suptitle("Camera mount x heading mode (SPEC 2, 4): mean (bars) and minimum (markers) view ratio, "
                 f"N = {res.rows[0][1]['n_cameras'] if res.rows else '?'}, projection camera")
    header = ("trajectory", "mount", "heading", "N", "mean ratio", "min ratio", "first step < 1",
              "mean centre-target distance [m]")
    return [_save(fig, out / "fig_mount_heading.png")], _table(header, table)


def _sensitivity(
    res: Results, axis: str, xlabel: str, title: str, path: pathlib.Path, *, log_x: bool
) -> tuple[list[pathlib.Path], str]:
    trajectories = res.values("trajectory")
    fig, axes = _figure(1, len(trajectories))
    table = []
    for c, traj in enumerate(trajectories):
        ax = axes[0, c]
        for n in res.values("n_cameras"):
            rows = res.select(trajectory=traj, n_cameras=n)
            x = [grid[axis] for grid, _ in rows]
            mean = [result["view_ratio_mean"] for _, result in rows]
            low = [result["view_ratio_min"] for _, result in rows]
            colour = N_COLOURS.get(n)
            ax.plot(x, mean, "-o", color=colour, label=f"N={n} mean")
            ax.plot(x, low, ":x", color=colour, ms=8, label=f"N={n} min")
            table += [(traj, n, xv, m, lo) for xv, m, lo in zip(x, mean, low, strict=True)]
        if log_x:
            ax.set_xscale("log", base=2)
            ax.set_xticks(res.values(axis), [str(v) for v in res.values(axis)])
        _ratio_axes(ax, xlabel)
        ax.set_title(f"{traj}: mean (o) and minimum (x) ratio", fontsize="medium")
        ax.legend(fontsize="small")
    fig.suptitle(title)
    return [_save(fig, path)], _table(("trajectory", "N", axis, "mean ratio", "min ratio"), table)


def fig5(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Paper Fig. 5: mean and minimum view ratio against alpha (Eq. 4)."""
    return _sensitivity(results["fig5_alpha"], "alpha", "alpha (Eq. 4) [m/s per step]",
                        "Fig. 5: sensitivity to alpha (goal heading, locked mount, projection camera)",
                        out / "fig5_alpha.png", log_x=True)


def fig6(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Paper Fig. 6: mean and minimum view ratio against tau_a (Eq. 3)."""
    return _sensitivity(results["fig6_tau"], "tau_a", "tau_a (Eq. 3) [steps]",
                        "Fig. 6: sensitivity to tau_a (goal heading, locked mount, projection camera)",
                        out / "fig6_tau.png", log_x=True)


def fig7(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Paper Fig. 7: mean and minimum view ratio against p_n (a, b) and p_m (c, d); spread over seeds."""
    panels = tuple(panel for panel in (("fig7_noise", "noise_pn", "p_n (sigma_n = p_n W) [-]"),
                                       ("fig7_miss", "miss_pm", "p_m [-]")) if panel[0] in results)
    trajectories = list(dict.fromkeys(t for name, _, _ in panels for t in results[name].values("trajectory")))
    fig, axes = _figure(len(panels), len(trajectories))
    table = []
    letters = iter("abcdefghijklmnop")
    for r, (name, axis, xlabel) in enumerate(panels):
        res = results[name]
        for c, traj in enumerate(trajectories):
            ax = axes[r, c]
            xs = [x for x in res.values(axis) if res.select(trajectory=traj, **{axis: x})]
            for key, marker, label in (("view_ratio_mean", "o", "mean"), ("view_ratio_min", "x", "min")):
                per_x = [[result[key] for _, result in res.select(trajectory=traj, **{axis: x})] for x in xs]
                centre = [float(np.mean(v)) for v in per_x]
                err = np.array([[c_ - min(v) for c_, v in zip(centre, per_x, strict=True)],
                                [max(v) - c_ for c_, v in zip(centre, per_x, strict=True)]])
                ax.errorbar(xs, centre, yerr=err, fmt=f"-{marker}", capsize=3, ms=7,
                            label=f"{label} (seed mean, bar = seed range)")
                if key == "view_ratio_mean":
                    mins = [[result["view_ratio_min"] for _, result in res.select(trajectory=traj, **{axis: x})]
                            for x in xs]
                    table += [(traj, axis, x, float(np.mean(v)), min(v), max(v), float(np.mean(m)))
                              for x, v, m in zip(xs, per_x, mins, strict=True)]
            _ratio_axes(ax, xlabel)
            ax.set_title(f"({next(letters)}) {traj}, N = 6", fontsize="medium")
            ax.legend(fontsize="small")
    fig.suptitle("Fig. 7: detection noise p_n (top row) and missed detections p_m (bottom row), goal heading, "
                 "locked mount, projection camera")
    header = ("trajectory", "parameter", "value", "mean ratio (seed mean)", "seed min", "seed max", "min ratio")
    return [_save(fig, out / "fig7_noise.png")], _table(header, table)


def _speed_panels(results: Iterable[Results], title: str, path: pathlib.Path, **fixed: Any) -> list[pathlib.Path]:
    merged = [row for res in results for row in res.select(**fixed)]
    trajectories = list(dict.fromkeys(grid["trajectory"] for grid, _ in merged))
    ns = sorted({grid["n_cameras"] for grid, _ in merged})
    fig, axes = _figure(len(ns), len(trajectories))
    for r, n in enumerate(ns):
        for c, traj in enumerate(trajectories):
            ax = axes[r, c]
            rows = [(g, res) for g, res in merged if g["trajectory"] == traj and g["n_cameras"] == n]
            for grid, result in rows:
                v0 = float(grid["start_speed"])
                series = result["series"]
                ax.plot(series["time"], series["formation_speed"], color=SPEED_COLOURS.get(v0, "grey"), lw=1.0,
                        ls=":" if v0 in DOTTED_SPEEDS else "-", label=f"v(0) = {v0:g} m/s")
            if rows:
                series = rows[0][1]["series"]
                ax.plot(series["time"], series["target_speed"], color="navy", lw=2.2, label="target")
            ax.set_xlabel("time t [s]")
            ax.set_ylabel("mean formation speed [m/s]")
            ax.set_title(f"{traj}, {n} FC", fontsize="medium")
            ax.grid(alpha=0.3)
            if r == 0 and c == 0:
                ax.legend(fontsize="x-small", ncol=2)
    fig.suptitle(title)
    return [_save(fig, path)]


def _speed_table(results: Iterable[Results], **fixed: Any) -> str:
    table = []
    for res in results:
        for grid, result in res.select(**fixed):
            table.append((grid["trajectory"], grid["n_cameras"], grid["start_speed"], result["view_ratio_mean"],
                          result["view_ratio_min"], result["formation_speed_mean"], result["target_speed_mean"],
                          result["centre_distance_max"]))
    return _table(("trajectory", "N", "start speed [m/s]", "mean ratio", "min ratio", "mean formation speed [m/s]",
                   "mean target speed [m/s]", "max centre-target distance [m]"), table)


def fig9(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Paper Fig. 9: mean formation speed over time for start speeds 0 .. 5 m/s, N = 6 and 10."""
    both = [results[name] for name in ("fig9_speed_short", "fig9_speed_long") if name in results]
    paths = _speed_panels(both, "Fig. 9: formation speed for start speeds 0-5 m/s (goal heading, locked mount; "
                          "T1, T2: first 1000 steps)", out / "fig9_speed.png")
    return paths, _speed_table(both)


def beyond_heading(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Beyond (a) and the projection check: mean ratio per heading mode on LT/ST; rendered runs overlaid."""
    proj = results["beyond_heading"]
    rendered = results.get("claim_lt_st")
    trajectories = proj.values("trajectory")
    fig, axes = _figure(1, len(trajectories))
    table = []
    for c, traj in enumerate(trajectories):
        ax = axes[0, c]
        for heading in proj.values("heading_mode"):
            rows = proj.select(trajectory=traj, heading_mode=heading)
            ns = [g["n_cameras"] for g, _ in rows]
            marker = HEADING_MARKERS.get(heading, "o")  # a new heading mode gets a plain marker
            ax.plot(ns, [r["view_ratio_mean"] for _, r in rows], "-", marker=marker,
                    label=f"{heading}: mean (projection)")
            ax.plot(ns, [r["view_ratio_min"] for _, r in rows], ":", marker=marker, mfc="none",
                    label=f"{heading}: min (projection)")
            for grid, result in rows:
                row: list[Any] = [traj, heading, grid["n_cameras"], result["view_ratio_mean"],
                                  result["view_ratio_min"]]
                match = rendered.select(trajectory=traj, heading_mode=heading,
                                        n_cameras=grid["n_cameras"]) if rendered else []
                if match:
                    other = match[0][1]
                    diff = np.abs(np.subtract(result["series"]["view_ratio"], other["series"]["view_ratio"]))
                    row += [other["view_ratio_mean"], other["view_ratio_min"], int(np.count_nonzero(diff))]
                    ax.plot([grid["n_cameras"]], [other["view_ratio_mean"]], "k+", ms=12, mew=1.5)
                else:
                    row += [None, None, None]
                table.append(row)
        ax.plot([], [], "k+", ms=12, mew=1.5, label="mean (rendered)")
        ax.set_xticks(proj.values("n_cameras"))
        _ratio_axes(ax, "number of cameras N")
        ax.set_title(f"{traj}: view ratio per heading mode", fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize="small")
    fig.suptitle("Heading modes (SPEC 4) on LT and ST, default parameters; + = rendered camera run")
    header = ("trajectory", "heading", "N", "mean (proj.)", "min (proj.)", "mean (rendered)", "min (rendered)",
              "steps whose ratio differs")
    return [_save(fig, out / "fig_beyond_heading.png")], _table(header, table)


def beyond_schedule(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Beyond (b): the drift gain schedule against the paper's single mapping, per start speed."""
    both = [results[name] for name in ("beyond_schedule_short", "beyond_schedule_long") if name in results]
    speeds = {g["start_speed"] for res in both for g, _ in res.rows}
    paper = [(dict(g, gain_schedule="off"), r) for name in ("fig9_speed_short", "fig9_speed_long") if name in results
             for g, r in results[name].rows if g["start_speed"] in speeds]
    merged = paper + [row for res in both for row in res.rows]
    trajectories = list(dict.fromkeys(g["trajectory"] for g, _ in merged))
    fig, axes = _figure(1, len(trajectories))
    table = []
    for c, traj in enumerate(trajectories):
        ax = axes[0, c]
        for n in sorted({g["n_cameras"] for g, _ in merged}):
            for schedule, ls in (("off", "-"), ("drift", "--")):
                rows = [(g, r) for g, r in merged
                        if g["trajectory"] == traj and g["n_cameras"] == n and g["gain_schedule"] == schedule]
                ax.plot([g["start_speed"] for g, _ in rows], [r["view_ratio_mean"] for _, r in rows], ls,
                        marker="o", color=N_COLOURS.get(n), label=f"N={n}, schedule {schedule}")
                table += [(traj, n, g["start_speed"], schedule, r["view_ratio_mean"], r["view_ratio_min"],
                           r["formation_speed_mean"], r["target_speed_mean"]) for g, r in rows]
        _ratio_axes(ax, "start speed v(0) [m/s]")
        ax.set_ylabel("mean ratio of cameras viewing the target")
        ax.set_title(f"{traj}: paper's M (solid) vs drift schedule (dashed)", fontsize="medium")
        ax.legend(fontsize="x-small", loc="lower left")
    fig.suptitle("Multi-phase mapping (gain schedule, alpha 0.05 -> max 0.1) against start speed (goal heading)")
    paths = [_save(fig, out / "fig_beyond_schedule.png")]
    paths += _speed_panels(both, "Formation speed with the drift gain schedule (goal heading)",
                           out / "fig_beyond_schedule_speed.png", gain_schedule="drift")
    header = ("trajectory", "N", "start speed [m/s]", "schedule", "mean ratio", "min ratio",
              "mean formation speed [m/s]", "mean target speed [m/s]")
    return paths, _table(header, table)


def beyond_lost(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Beyond (c): view ratio around a forced loss of detections, with and without the lost-target memory."""
    res = results["beyond_lost"]
    cases = [(t, a) for t in res.values("trajectory") for a in res.values("blackout_agents")]
    lengths = res.values("blackout_steps")
    fig, axes = _figure(len(cases), len(lengths))
    table = []
    for r, (traj, agents) in enumerate(cases):
        for c, length in enumerate(lengths):
            ax = axes[r, c]
            start = 0
            for grid, result in res.select(trajectory=traj, blackout_agents=agents, blackout_steps=length):
                start = int(result["scenario"]["blackout_start"])
                n, strategy = grid["n_cameras"], grid["lost_strategy"]
                ratio = result["series"]["view_ratio"]
                ax.plot(result["series"]["step"], ratio, lw=1.2, color=N_COLOURS.get(n),
                        ls="-" if strategy == "off" else "--", label=f"N={n}, lost strategy {strategy}")
                rec = lost_recovery(ratio, start=start, steps=int(length))
                table.append((traj, "all" if agents == 0 else f"1..{agents}", n, length, strategy, rec["min_after"],
                              rec["recovery_steps"], result["view_ratio_mean"]))
            ax.axvspan(start, start + int(length), color="grey", alpha=0.25, label="detections forced lost")
            _ratio_axes(ax, "time step k")
            who = "every agent" if agents == 0 else f"agents 1..{agents}"
            ax.set_title(f"{traj}: {who} blind for {length} steps", fontsize="medium")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize="small")
    fig.suptitle("Forced loss of the target (p_m = 1 from step 50), goal heading: paper (solid) vs lost-target "
                 "memory (dashed)")
    header = ("trajectory", "blind agents", "N", "blackout [steps]", "lost strategy", "min ratio from the start",
              "steps to recover after the blackout", "mean ratio")
    return [_save(fig, out / "fig_beyond_lost.png")], _table(header, table)


def longest_loss(ratio: Sequence[float]) -> int:
    """The longest run of consecutive steps [steps] with a view lost (ratio below 1)."""
    longest = run = 0
    for value in ratio:
        run = run + 1 if value < FULL_RATIO else 0
        longest = max(longest, run)
    return longest


ROBUST_CASE_AXES = ("trajectory", "n_cameras", "start_speed", "steps", "noise_pn", "miss_pm", "share_loss",
                    "image_loss", "camera_mode", "seed")
"""The scenario keys that name a case of the robust-vs-paper comparison (everything but ``tracking``)."""


def _case_label(scenario: Mapping[str, Any], defaults: Mapping[str, Any]) -> str:
    parts = [str(scenario["trajectory"]), f"N={scenario['n_cameras']}"]
    for key, short in (("start_speed", "v0"), ("steps", "steps"), ("noise_pn", "p_n"), ("miss_pm", "p_m"),
                       ("share_loss", "share loss"), ("image_loss", "image loss"), ("camera_mode", ""),
                       ("seed", "seed")):
        if scenario[key] != defaults[key] and not (key == "camera_mode" and scenario[key] == "projection"):
            parts.append(f"{short}={scenario[key]}" if short else str(scenario[key]))
    return " ".join(parts)


def robust_pairs(results: Mapping[str, Results]) -> list[tuple[str, dict[str, Any] | None, dict[str, Any]]]:
    """(case label, paper result or None, robust result) for every robust run of the robust sweeps.

    The paper's result of a case is the run with the same scenario and ``tracking: paper``, from any of the
    loaded sweeps (robust_vs_paper holds its own; robust_loss and robust_rendered find theirs in the loss and
    claim sweeps).
    """
    defaults = {f.name: f.default for f in dataclasses.fields(Scenario)}
    defaults["steps"] = 0
    key = lambda s: tuple(s.get(k, defaults[k]) for k in ROBUST_CASE_AXES)  # noqa: E731
    paper: dict[tuple[Any, ...], dict[str, Any]] = {}
    for res in results.values():
        for _, result in res.rows:
            scenario = result["scenario"]
            if scenario.get("tracking", "paper") == "paper" and scenario.get("heading_mode", "goal") == "goal":
                paper.setdefault(key(scenario), result)
    out = []
    listed: set[tuple[Any, ...]] = set()
    for name in ("robust_vs_paper", "robust_rendered", "robust_loss"):
        if name not in results:
            continue
        for _, result in results[name].rows:
            scenario = result["scenario"]
            if scenario.get("tracking") == "robust" and key(scenario) not in listed:  # a case two sweeps share
                listed.add(key(scenario))
                out.append((_case_label(scenario, defaults), paper.get(key(scenario)), result))
    return out


ROBUST_GROUPS = ("LT, ST, T1, T2", "start speeds (Fig. 9)", "noise, misses, message loss", "rendered cameras",
                 "training paths", "held-out paths")
"""The panels of the robust-vs-paper figure, in order."""


def _robust_group(scenario: Mapping[str, Any]) -> str:
    from flycam_world.core.generated import HELDOUT_PATHS, TRAINING_PATHS

    if scenario["trajectory"] in HELDOUT_PATHS:
        return ROBUST_GROUPS[5]
    if scenario["trajectory"] in TRAINING_PATHS:
        return ROBUST_GROUPS[4]
    if scenario["camera_mode"] == "rendered":
        return ROBUST_GROUPS[3]
    if any(scenario[k] for k in ("noise_pn", "miss_pm", "share_loss", "image_loss")):
        return ROBUST_GROUPS[2]
    if scenario["start_speed"] != Scenario().start_speed:
        return ROBUST_GROUPS[1]
    return ROBUST_GROUPS[0]


def robust_vs_paper(results: Mapping[str, Results], out: pathlib.Path) -> tuple[list[pathlib.Path], str]:
    """Beyond (d): tracking robust vs paper, mean (bars) and min (markers) view ratio per case, and the table."""
    groups: dict[str, list[tuple[str, dict[str, Any] | None, dict[str, Any]]]] = {}
    for label, paper, robust in robust_pairs(results):
        groups.setdefault(_robust_group(robust["scenario"]), []).append((label, paper, robust))
    names = [g for g in ROBUST_GROUPS if g in groups]
    fig = Figure(figsize=(16, 3.6 * max(1, len(names))), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(np.asarray(fig.subplots(max(1, len(names)), 1, squeeze=False))).ravel()
    table = []
    for ax, group in zip(axes, names, strict=False):
        rows = groups[group]
        xs = np.arange(len(rows))
        for offset, which, colour in ((-0.2, 1, "tab:grey"), (0.2, 2, "tab:green")):
            means = [np.nan if r[which] is None else r[which]["view_ratio_mean"] for r in rows]  # type: ignore[index]
            mins = [np.nan if r[which] is None else r[which]["view_ratio_min"] for r in rows]  # type: ignore[index]
            name = "paper" if which == 1 else "robust"
            ax.bar(xs + offset, means, width=0.38, color=colour, label=f"{name}: mean")
            ax.plot(xs + offset, mins, ls="none", marker="v", color="black", mfc=colour, ms=5, label=f"{name}: min")
        ax.set_xticks(xs, [r[0] for r in rows], rotation=70, fontsize="x-small", ha="right")
        ax.set_ylim(*RATIO_YLIM)
        ax.set_ylabel("view ratio")
        ax.grid(alpha=0.3, axis="y")
        ax.set_title(group, fontsize="medium")
        for label, paper, robust in rows:
            p_mean = None if paper is None else paper["view_ratio_mean"]
            table.append((group, label, p_mean, None if paper is None else paper["view_ratio_min"],
                          None if paper is None else longest_loss(paper["series"]["view_ratio"]),
                          robust["view_ratio_mean"], robust["view_ratio_min"],
                          longest_loss(robust["series"]["view_ratio"]),
                          None if p_mean is None else robust["view_ratio_mean"] - p_mean))
    if names:
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize="small")
    fig.suptitle("tracking: paper (grey) vs robust (green): mean (bars) and minimum (markers) view ratio per case, "
                 "goal heading, locked mount")
    header = ("set", "case", "paper mean", "paper min", "paper longest loss [steps]", "robust mean", "robust min",
              "robust longest loss [steps]", "robust - paper (mean)")
    return [_save(fig, out / "fig_robust_vs_paper.png")], _table(header, table)


FigureMaker = Callable[[Mapping[str, Results], pathlib.Path], tuple[list[pathlib.Path], str]]

FIGURES: dict[str, tuple[tuple[str, ...], FigureMaker]] = {
    "fig4": (("fig4_ratio_t1_t2", "t1_t2"), fig4),
    "fig5": (("fig5_alpha",), fig5),
    "fig6": (("fig6_tau",), fig6),
    "fig7": (("fig7_noise", "fig7_miss"), fig7),
    "fig9": (("fig9_speed_short", "fig9_speed_long"), fig9),
    "beyond_heading": (("beyond_heading", "claim_lt_st"), beyond_heading),
    "mount_heading": (("mount_heading",), mount_heading),
    "beyond_schedule": (("beyond_schedule_short", "beyond_schedule_long", "fig9_speed_short", "fig9_speed_long"),
                        beyond_schedule),
    "beyond_lost": (("beyond_lost",), beyond_lost),
    "robust_vs_paper": (("robust_vs_paper", "robust_rendered", "robust_loss", "loss_shares", "loss_images",
                         "claim_lt_st", "t1_t2"), robust_vs_paper),
}
"""Figure name -> (the shipped sweeps it reads, the function drawing it). A figure is drawn when its first
sweep has results; the other sweeps add to it when they have."""

OPTIONAL = frozenset({"claim_lt_st", "t1_t2", "robust_rendered", "robust_loss", "loss_shares", "loss_images"})
"""Sweeps a figure can do without (the rendered runs over the projection ones)."""
CACHED_ONLY: frozenset[str] = frozenset({"robust_vs_paper", "robust_rendered", "robust_loss", "loss_shares",
                                         "loss_images"})
"""Sweeps only read from the cache, never run by flycam-figures: the robust-mode comparison (its runs take longer
than ``make figures``' budget allows; run them with ``flycam-sweep``, docs/EXPERIMENTS.md (d))."""


def make_figures(
    *, cache: pathlib.Path, out: pathlib.Path, run: bool = True, cluster: Mapping[str, Any] | None = None,
    only: Sequence[str] | None = None,
) -> list[pathlib.Path]:
    """Draw the figures (all, or those named in ``only``) into ``out``; write ``out/tables.md``; return the paths.

    ``cluster``: where missing runs go (keyword arguments of :func:`flycam_tools.sweep.run_sweep`).
    """
    names = list(FIGURES) if not only else list(only)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise FlycamError(f"unknown figure(s) {unknown}; known: {', '.join(FIGURES)}")
    index = ResultIndex(cache)
    written: list[pathlib.Path] = []
    sections = []
    for name in names:
        sweeps, draw = FIGURES[name]
        first = load_results(sweeps[0], index, cache=cache, run=run and sweeps[0] not in CACHED_ONLY, cluster=cluster)
        if first is None:  # the first sweep is the figure's own; the others may be partial or absent
            continue
        available = {sweeps[0]: first}
        for s in sweeps[1:]:
            more = load_results(s, index, cache=cache, run=run and s not in CACHED_ONLY, cluster=cluster)
            if more is not None:
                available[s] = more
        paths, table = draw(available, out)
        written += paths
        sections.append(f"## {name}\n\nSweeps: {', '.join(sweeps)}\n\n{table}\n")
        for path in paths:
            print(f"{PROG}: wrote {path}")
    if sections:
        out.mkdir(parents=True, exist_ok=True)
        (out / "tables.md").write_text("# Numbers behind the experiment figures (flycam-figures)\n\n"
                                       + "\n".join(sections), encoding="utf-8")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog=PROG, description="Draw the paper's experiment figures from the sweeps.")
    parser.add_argument("--cache", type=pathlib.Path, default=DEFAULT_CACHE, help=f"sweep cache ({DEFAULT_CACHE})")
    parser.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help=f"output directory ({DEFAULT_OUT})")
    add_cluster_arguments(parser)
    parser.add_argument("--no-run", action="store_true", help="only draw figures whose runs are all cached")
    parser.add_argument("--only", default="", help=f"comma-separated figures ({', '.join(FIGURES)})")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    try:
        only = [s.strip() for s in args.only.split(",") if s.strip()]
        make_figures(cache=args.cache, out=args.out, run=not args.no_run, cluster=cluster_options(args), only=only)
    except FlycamError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished runs are cached", file=sys.stderr)
        return 130
    print(f"{PROG}: wall time {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
