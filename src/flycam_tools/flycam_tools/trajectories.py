"""The target trajectories as a person would look at them: plots, a summary, and the rebuild of the data.

The trajectories themselves (the data files, their loader and the seeded builders of T1 and T2)
are the world's: :mod:`flycam_world.core.trajectories`. This module draws them (cf. paper Fig. 3)
and rewrites the shipped CSVs::

    python -m flycam_tools.trajectories --rebuild          # the four CSVs into the package
    python -m flycam_tools.trajectories --plot             # docs/figures/trajectories*.png
    python -m flycam_tools.trajectories --summary          # durations, average velocities, headings
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flycam_world.core.trajectories import (
    KNOWN_TRAJECTORIES,
    Trajectory,
    build_trajectory,
    heading_deviation_deg,
    load_trajectory,
    trajectory_path,
    write_trajectory_csv,
)

__all__ = ["main", "plot_headings", "plot_trajectories"]


def plot_trajectories(output_path: Path, trajectories: Sequence[Trajectory] | None = None) -> Path:
    """Plot the trajectories in the xy plane (cf. paper Fig. 3): one panel each, start marked, equal aspect.

    Writes ``output_path`` (PNG) and returns it. Default: the four shipped trajectories.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajs = list(trajectories) if trajectories is not None else [load_trajectory(n) for n in KNOWN_TRAJECTORIES]
    cols = 2
    rows = math.ceil(len(trajs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 4.2 * rows), squeeze=False)
    for ax, traj in zip(axes.flat, trajs, strict=False):
        ax.plot(traj.position[:, 0], traj.position[:, 1], color="tab:blue", linewidth=1.2)
        ax.plot(traj.position[0, 0], traj.position[0, 1], "o", color="tab:green", markersize=7, label="start")
        ax.plot(traj.position[-1, 0], traj.position[-1, 1], "s", color="tab:red", markersize=6, label="end")
        mean_v = traj.average_velocity
        ax.set_title(
            f"{traj.name}: {traj.duration:g} s ({traj.steps} steps), "
            f"mean velocity ({mean_v[0]:.2f}, {mean_v[1]:.2f}) m/s"
        )
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in list(axes.flat)[len(trajs) :]:
        ax.set_visible(False)
    fig.suptitle("flycam target trajectories (world frame, target starts at the origin)")
    fig.tight_layout()
    output_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output_path, dpi=110)
    plt.close(fig)
    return output_path


def plot_headings(output_path: Path, trajectories: Sequence[Trajectory] | None = None) -> Path:
    """Plot the heading relative to the start heading against the step, with the +-90 deg bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajs = list(trajectories) if trajectories is not None else [load_trajectory(n) for n in KNOWN_TRAJECTORIES]
    fig, axes = plt.subplots(len(trajs), 1, figsize=(10, 2.2 * len(trajs)), squeeze=False)
    for ax, traj in zip(axes[:, 0], trajs, strict=True):
        ax.plot(np.arange(traj.steps + 1), heading_deviation_deg(traj), color="tab:blue", linewidth=1.0)
        for bound in (-90.0, 90.0):
            ax.axhline(bound, color="tab:red", linestyle="--", linewidth=0.8)
        ax.set_ylabel(f"{traj.name} heading [deg]")
        ax.set_ylim(-100, 100)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("step k (dk = 0.04 s)")
    fig.suptitle("target heading relative to its start heading")
    fig.tight_layout()
    output_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output_path, dpi=110)
    plt.close(fig)
    return output_path


def _summary_lines(trajs: Sequence[Trajectory]) -> list[str]:
    lines = []
    for traj in trajs:
        dev = heading_deviation_deg(traj)
        avg = traj.average_velocity
        mean = traj.mean_velocity
        speed = np.linalg.norm(traj.velocity[:, :2], axis=1)
        length = float(np.sum(np.linalg.norm(np.diff(traj.position[:, :2], axis=0), axis=1)))
        lines.append(
            f"{traj.name}: steps={traj.steps} duration={traj.duration:.2f} s "
            f"displacement/duration=({avg[0]:.4f}, {avg[1]:.4f}) m/s mean(v)=({mean[0]:.4f}, {mean[1]:.4f}) m/s "
            f"speed=[{speed.min():.3f}, {speed.max():.3f}] m/s length={length:.1f} m "
            f"heading vs start=[{dev.min():.1f}, {dev.max():.1f}] deg"
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``--rebuild`` writes the four CSVs, ``--plot`` the figures, ``--summary`` prints stats."""
    parser = argparse.ArgumentParser(prog="python -m flycam_tools.trajectories", description=__doc__)
    parser.add_argument("--rebuild", action="store_true", help="rebuild LT, ST, T1, T2 CSVs in the package data")
    parser.add_argument("--plot", action="store_true", help="write trajectories.png and trajectories_heading.png")
    parser.add_argument("--summary", action="store_true", help="print durations, average velocities, headings")
    parser.add_argument("--data-dir", type=Path, default=None, help="where to write the CSVs (default: package)")
    parser.add_argument("--figure-dir", type=Path, default=Path("docs/figures"), help="where to write the figures")
    args = parser.parse_args(argv)
    if not (args.rebuild or args.plot or args.summary):
        parser.error("nothing to do: give --rebuild, --plot and/or --summary")
    if args.rebuild:
        for name in KNOWN_TRAJECTORIES:
            target = (args.data_dir / f"{name}.csv") if args.data_dir else trajectory_path(name)
            write_trajectory_csv(build_trajectory(name), target)
            print(f"wrote {target}")
    if args.plot:
        print(f"wrote {plot_trajectories(args.figure_dir / 'trajectories.png')}")
        print(f"wrote {plot_headings(args.figure_dir / 'trajectories_heading.png')}")
    if args.summary:
        for line in _summary_lines([load_trajectory(n) for n in KNOWN_TRAJECTORIES]):
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
