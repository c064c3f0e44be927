"""Rendering without DDS: per image, per step through a RenderPool, and a whole world step.

The cameras are those of a real run: an N-drone world flying LT on its start velocity (the goals
of :mod:`flycam_world.pybullet.bench`), so the views, the ground coverage and the drones in view are
the ones the distributed system renders. Per configuration it prints the median and the best
(minimum) wall time per step of rendering the N images, the images per second, and the median
and best time of a whole world step as the world node runs it (``World.apply``, which hands the
next step to the pool, then every image of the step): the world's own step rate without any
agent. On a shared machine the best is the figure of an idle machine, the median that of the
moment.

    source launch_scripts/env.sh
    python benchmarks/bench_render.py --n 6 12 --workers 0 1 2 3 --steps 40
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence

import numpy as np

from flycam_world.core.world import DroneGoal, WorldConfig
from flycam_world.pybullet.cameras import render_rgb
from flycam_world.pybullet.render_pool import RenderPool
from flycam_world.pybullet.world import World

__all__ = ["main", "time_rendering", "time_world_steps"]

DEFAULT_CAMERAS = (6, 12)
DEFAULT_WORKERS = (0, 1, 2, 3)
DEFAULT_STEPS = 40
_MS_PER_S = 1000.0


def time_rendering(n: int, workers: int, steps: int) -> list[float]:
    """Seconds per step to render the N images of each of ``steps`` LT steps (0 workers: in this process)."""
    config = WorldConfig(n_cameras=n, steps=steps)
    velocity = np.array([config.start_speed, 0.0, 0.0])
    times = []
    with World(config) as world:
        pool = RenderPool(world.visual_scene, world.camera, workers) if workers else None
        try:
            if pool is not None:
                pool.wait_ready()
            for _ in range(steps):
                truth = world.sense(images=False).ground_truth
                poses = list(zip(truth.drone_positions, truth.camera_rotations, strict=True))
                start = time.perf_counter()
                if pool is None:
                    for eye, rotation in poses:
                        render_rgb(world.client_id, eye, rotation, world.camera)
                else:
                    pool.render(world.scene_pose(), poses)
                times.append(time.perf_counter() - start)
                goals = {
                    i: DroneGoal(position=seen.odometry.position + velocity * config.control_period,
                                 velocity=velocity, heading=world.goal(i).heading)
                    for i, seen in world.sense(images=False).agents.items()
                }
                world.apply(goals)
        finally:
            if pool is not None:
                pool.close()
    return times


def time_world_steps(n: int, workers: int, steps: int) -> list[float]:
    """Seconds per world step: fly the goals (the pool starts on the next images), then take every image."""
    config = WorldConfig(n_cameras=n, steps=steps)
    velocity = np.array([config.start_speed, 0.0, 0.0])
    times = []
    with World(config, render_workers=workers) as world:
        while not world.render_ready():
            time.sleep(0.01)
        for _ in world.images_as_ready():
            pass
        for _ in range(steps):
            start = time.perf_counter()
            goals = {
                i: DroneGoal(position=seen.odometry.position + velocity * config.control_period,
                             velocity=velocity, heading=world.goal(i).heading)
                for i, seen in world.sense(images=False).agents.items()
            }
            world.apply(goals)
            for _ in world.images_as_ready():
                pass
            times.append(time.perf_counter() - start)
    return times


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="bench_render.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=list(DEFAULT_CAMERAS), help="numbers of drones")
    parser.add_argument("--workers", type=int, nargs="+", default=list(DEFAULT_WORKERS), help="pool sizes")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="steps to time per configuration")
    args = parser.parse_args(argv)
    if args.steps < 1 or any(w < 0 for w in args.workers):
        parser.error("--steps must be >= 1 and --workers >= 0")
    print("N   workers  render ms/step median / best  ms/image (best)  images/s (best)  world step ms median / best")
    for n in args.n:
        for workers in args.workers:
            times = time_rendering(n, workers, args.steps)
            world = time_world_steps(n, workers, args.steps)
            best = min(times)
            print(f"{n:<3} {workers:<8} {_MS_PER_S * statistics.median(times):6.2f} / {_MS_PER_S * best:<21.2f} "
                  f"{_MS_PER_S * best / n:<16.2f} {n / best:<16.0f} "
                  f"{_MS_PER_S * statistics.median(world):6.2f} / {_MS_PER_S * min(world):.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
