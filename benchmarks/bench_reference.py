"""Benchmark: steps per second of the single-process reference loop (flycam-sim's core).

    python benchmarks/bench_reference.py [--n 12] [--steps 200] [--repeat 3] [--compare-control]

Runs LT for each camera mode and prints steps/s and the real-time factor (25 steps/s = 1x),
best and median over the repeats. ``--compare-control`` runs every repeat twice, with the
SE(3) controllers of all drones vectorised (the default) and drone by drone
(``flycam_world.core.quadrotor.VECTORISED_CONTROL = False``, the code before the vectorised
controller), interleaved so that both see the same machine load; both give the same numbers
bit for bit. Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

from flycam_agent.scenario import load_scenario
from flycam_tools.reference import run_reference
from flycam_world.core import quadrotor

CONTROL_RATE_HZ = 25.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=12)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--compare-control", action="store_true",
                        help="also time the per-drone SE(3) controller, interleaved with the vectorised one")
    args = parser.parse_args()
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
