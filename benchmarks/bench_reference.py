"""Benchmark: steps per second of the single-process reference loop (flycam-sim's core).

    python benchmarks/bench_reference.py [--n 12] [--steps 200] [--repeat 3]

Runs LT for each camera mode and prints steps/s and the real-time factor (25 steps/s = 1x),
best and median over the repeats. Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

from flycam_agent.scenario import load_scenario
from flycam_tools.reference import run_reference

CONTROL_RATE_HZ = 25.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=12)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"reference loop, LT, N={args.n}, {args.steps} steps, {args.repeat} repeats")
    for camera in ("rendered", "projection"):
        scenario = load_scenario("lt", overrides={"n_cameras": args.n, "steps": args.steps, "camera_mode": camera})
        rates = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            run_reference(scenario)
            rates.append(args.steps / (time.perf_counter() - start))
        best, median = max(rates), statistics.median(rates)
        print(f"  {camera:10s}: best {best:6.1f} steps/s ({best / CONTROL_RATE_HZ:4.2f}x real time), "
              f"median {median:6.1f} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
