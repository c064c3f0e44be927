"""The whole test suite a few times in a row with both cores kept busy: does load change an outcome?

    python benchmarks/suite_under_load.py [--runs 3] [--no-hog] [--out DIR] [--minutes M] [-- PYTEST ARGS]

Each run is the README's test command (``launch_scripts/run_tests.sh``, which sources env.sh: loopback DDS and a
ROS_DOMAIN_ID of its own) under a CPU hog: one busy loop per core at the tests' own priority (``nice`` 0), the
hog of ``test/integration/load.py`` with a hard limit of ``--hog-limit`` seconds, stopped by PID after the run.
Its PIDs are in ``$FLYCAM_CPU_HOG_PIDS``, so the tests that start a hog of their own (``machine="hog"``) start
no second one. Run ``make setup`` first (the runs time the suite, not the set-up).

Prints one line per run (wall time, load average at its start, measured slowdown, passed / failed / skipped,
exit status), the failing tests of every run, and exits 0 only when every run passed. Every run's junit XML
and output are kept in ``--out`` (default: a new temp dir). Not part of the suite.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import pathlib
import sys
import tempfile
import time
from collections.abc import Sequence

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "benchmarks"))
from integration.load import CpuHog, slowdown  # noqa: E402  (the tests' own hog)
from pytest_runs import run_pytest  # noqa: E402

__all__ = ["main"]

RUN_TIMEOUT_S = 3 * 3600.0
"""[s] a run killed after this (the suite takes ~20 min alone, about twice that under the hog)."""


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="suite_under_load.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="whole-suite runs, one after the other")
    parser.add_argument("--no-hog", action="store_true", help="no CPU hog: the machine as it is")
    parser.add_argument("--hog-limit", type=float, default=RUN_TIMEOUT_S,
                        help="[s] hard limit of each hog process (wall and CPU time)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="keep every run's log and junit XML here")
    parser.add_argument("--minutes", type=float, default=math.inf, help="start no new run after this many minutes")
    parser.add_argument("pytest_args", nargs="*", help="after --: passed to pytest (default: the whole suite)")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if not (ROOT / ".venv" / "bin" / "python").is_file():
        print("suite_under_load: no .venv here: run `make setup` first", file=sys.stderr)
        return 2
    base = args.out or pathlib.Path(tempfile.mkdtemp(prefix="flycam_suite_load_"))
    command = ["bash", str(ROOT / "launch_scripts" / "run_tests.sh"), "-p", "no:cacheprovider", *args.pytest_args]
    stop_at = time.monotonic() + 60.0 * args.minutes
    green = 0
    done = 0
    for index in range(args.runs):
        if time.monotonic() > stop_at:
            print(f"--minutes {args.minutes:g} reached: {index} of {args.runs} runs done")
            break
        out = base / f"run{index:02d}"
        load = os.getloadavg()[0]
        if args.no_hog:
            factor = slowdown()
            outcomes, wall, status = run_pytest(command, ROOT, out, RUN_TIMEOUT_S)
        else:
            with CpuHog(limit_s=args.hog_limit):
                factor = slowdown()
                outcomes, wall, status = run_pytest(command, ROOT, out, RUN_TIMEOUT_S)
        counts = collections.Counter(outcomes.values())
        done += 1
        green += status == 0 and counts["failed"] + counts["error"] == 0 and counts["passed"] > 0
        print(f"[{index + 1}/{args.runs}] {wall / 60:.1f} min, load {load:.1f}, slowdown {factor:.2f}: "
              f"{counts['passed']} passed, {counts['failed']} failed, {counts['error']} errors, "
              f"{counts['skipped']} skipped, exit {status}", flush=True)
        for name, outcome in sorted(outcomes.items()):
            if outcome in ("failed", "error"):
                print(f"    {outcome}: {name}", flush=True)
    print(f"\n{'no hog' if args.no_hog else 'CPU hog, one busy loop per core'}; logs in {base}")
    print(f"green: {green}/{done} runs")
    return 0 if done and green == done else 1


if __name__ == "__main__":
    raise SystemExit(main())
