"""Time per control step of the world (sense + apply), printed, for both camera modes.

Run: ``python -m flycam_world.pybullet.bench [--cameras 12] [--steps 50]``. The goals keep every
drone on its start velocity (what a formation on LT roughly does), so the numbers include the
controller, ``physics_substeps`` pybullet steps, sensors and, in "rendered" mode, N renders.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from flycam_world.core.world import DroneGoal, WorldConfig
from flycam_world.pybullet.cameras import CAMERA_MODES
from flycam_world.pybullet.world import World

__all__ = ["benchmark", "main"]

DEFAULT_CAMERAS = 12
DEFAULT_STEPS = 50


def benchmark(config: WorldConfig, steps: int) -> dict[str, float]:
    """Run ``steps`` control steps; return mean seconds per step for sense, apply and the total."""
    if steps < 1:
        raise ValueError(f"benchmark: steps must be >= 1, got {steps}")
    sense_s = 0.0
    apply_s = 0.0
    with World(config) as world:
        velocity = np.array([config.start_speed, 0.0, 0.0])
        for _ in range(min(steps, world.total_steps)):
            t0 = time.perf_counter()
            obs = world.sense()
            t1 = time.perf_counter()
            goals = {
                i: DroneGoal(
                    position=a.odometry.position + velocity * config.control_period,
                    velocity=velocity,
                    heading=world.goal(i).heading,
                )
                for i, a in obs.agents.items()
            }
            world.apply(goals)
            t2 = time.perf_counter()
            sense_s += t1 - t0
            apply_s += t2 - t1
    n = min(steps, world.total_steps)
    return {"sense": sense_s / n, "apply": apply_s / n, "total": (sense_s + apply_s) / n}


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: print the time per step of each camera mode."""
    parser = argparse.ArgumentParser(prog="python -m flycam_world.pybullet.bench", description=__doc__)
    parser.add_argument("--cameras", type=int, default=DEFAULT_CAMERAS, help="number of drones N")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="control steps to time")
    args = parser.parse_args(argv)
    for mode in CAMERA_MODES:
        config = WorldConfig(n_cameras=args.cameras, camera_mode=mode, trajectory="LT")
        result = benchmark(config, args.steps)
        print(
            f"N={args.cameras} {mode:>10}: {1000 * result['total']:7.2f} ms/step "
            f"(sense {1000 * result['sense']:6.2f} ms, apply {1000 * result['apply']:6.2f} ms; "
            f"real-time budget {1000 * config.control_period:.0f} ms)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
