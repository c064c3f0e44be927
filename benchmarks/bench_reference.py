"""Benchmark: steps per second of the single-process reference loop (flycam-sim's core).

    python benchmarks/bench_reference.py [--n 12] [--steps 200] [--repeat 3] [--compare-control]
    python benchmarks/bench_reference.py --scaling [--ns 6 12 24 48] [--steps 40]

Runs LT for each camera mode and prints steps/s and the real-time factor (25 steps/s = 1x),
best and median over the repeats. ``--compare-control`` runs every repeat twice, with the
SE(3) controllers of all drones vectorised (the default) and drone by drone
(``flycam_world.core.quadrotor.VECTORISED_CONTROL = False``, the code before the vectorised
controller), interleaved so that both see the same machine load; both give the same numbers
bit for bit. ``--scaling``: for each world (kinematic, pybullet) and camera mode, N = 6, 12, 24, 48:
the CPU time of the process (``time.process_time``, so other load on the machine matters less) per
drone-step, split into the world's ``sense`` (images or ideal detector, sensors), its ``apply``
(flying the goals) and the rest (the N agent schedulers and the loop carrying their shares); the
world's construction and close are left out. Not a
test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from flycam_agent.common.scenario import load_scenario
from flycam_tools import reference
from flycam_tools.reference import run_reference
from flycam_world.backends import make_world
from flycam_world.pybullet import quadrotor

CONTROL_RATE_HZ = 25.0
MS = 1e3
CAMERAS = ("projection", "rendered")
WORLDS = ("kinematic", "pybullet")


def cpu_split(backend: str, camera: str, n: int, steps: int) -> dict[str, float]:
    """CPU [s] of one reference run (LT), world construction and close left out: in the world's sense and
    apply, the rest (agents + loop), and their total."""
    spent = {"sense": 0.0, "apply": 0.0, "close": 0.0}
    setup = 0.0

    def timed_world(*args: Any, **kwargs: Any) -> Any:
        nonlocal setup
        start = time.process_time()
        world = make_world(*args, **kwargs)
        setup = time.process_time() - start
        for name in spent:
            inner = getattr(world, name)

            def wrapper(*a: Any, _inner: Any = inner, _name: str = name, **k: Any) -> Any:
                start = time.process_time()
                try:
                    return _inner(*a, **k)
                finally:
                    spent[_name] += time.process_time() - start

            setattr(world, name, wrapper)
        return world

    scenario = load_scenario("lt", overrides={"n_cameras": n, "steps": steps, "camera_mode": camera})
    reference.make_world = timed_world  # type: ignore[assignment]
    try:
        start = time.process_time()
        run_reference(scenario, backend=backend)
        total = time.process_time() - start - setup - spent["close"]
    finally:
        reference.make_world = make_world
    return {"total": total, **spent, "agents+loop": total - spent["sense"] - spent["apply"]}


def scaling(ns: list[int], steps: int) -> None:
    """Print CPU per drone-step [ms] of every world, camera mode and N (``--scaling``)."""
    print(f"reference loop, LT, {steps} steps, CPU per drone-step [ms] (process_time), "
          f"render pool off (rendering in this process)")
    print(f"  {'world':10s} {'camera':10s} {'N':>3s} {'total':>7s} {'sense':>7s} {'apply':>7s} {'agents+loop':>11s}")
    for backend in WORLDS:
        for camera in CAMERAS:
            for n in ns:
                try:
                    cpu = cpu_split(backend, camera, n, steps)
                except ValueError as err:  # a world that has no such camera mode
                    print(f"  {backend:10s} {camera:10s} {n:3d} n/a: {err}")
                    break
                per = {k: v / (steps * n) * MS for k, v in cpu.items()}
                print(f"  {backend:10s} {camera:10s} {n:3d} {per['total']:7.3f} {per['sense']:7.3f} "
                      f"{per['apply']:7.3f} {per['agents+loop']:11.3f}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=12)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--compare-control", action="store_true",
                        help="also time the per-drone SE(3) controller, interleaved with the vectorised one")
    parser.add_argument("--scaling", action="store_true", help="CPU per drone-step at N = --ns, every world")
    parser.add_argument("--ns", type=int, nargs="+", default=[6, 12, 24, 48])
    args = parser.parse_args()
    if args.scaling:
        scaling(args.ns, args.steps)
        return 0
    print(f"reference loop, LT, N={args.n}, {args.steps} steps, {args.repeat} repeats")
    paths = (True, False) if args.compare_control else (True,)
    for camera in ("rendered", "projection"):
        scenario = load_scenario("lt", overrides={"n_cameras": args.n, "steps": args.steps, "camera_mode": camera})
        rates: dict[bool, list[float]] = {path: [] for path in paths}
        for _ in range(args.repeat):
            for vectorised in paths:
                quadrotor.VECTORISED_CONTROL = vectorised
                start = time.perf_counter()
                run_reference(scenario)
                rates[vectorised].append(args.steps / (time.perf_counter() - start))
        quadrotor.VECTORISED_CONTROL = True
        for vectorised in paths:
            best, median = max(rates[vectorised]), statistics.median(rates[vectorised])
            label = camera if not args.compare_control else f"{camera}, {'vectorised' if vectorised else 'per drone'}"
            print(f"  {label:24s}: best {best:6.1f} steps/s ({best / CONTROL_RATE_HZ:4.2f}x real time), "
                  f"median {median:6.1f} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
