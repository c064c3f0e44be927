"""The killed-agent test many times in a row under load: does a restarted agent rejoin in every run?

Runs ``test/integration/test_agent_killed.py::test_killed_agent_is_tolerated_and_rejoins`` (both worlds) ``--runs``
times, each pytest run under a CPU hog (one busy loop per core, ``nice`` 0, a hard time limit; the hog of
``test/integration/load.py``, stopped by PID after each run; ``--no-hog`` for the machine as it is), and prints
one line per run and the count of passes per world, k/n. Not part of the suite (about 2 minutes a run).

    source launch_scripts/env.sh
    python benchmarks/loop_agent_killed.py --runs 30 [--no-hog] [--world both|pybullet|kinematic] [--out DIR]
        [--minutes M]

``--minutes M``: start no new run after M minutes (the run in progress ends normally); the report counts the
runs done.

Every run's junit XML and output are kept in ``--out`` (default: a new temp dir). Exit status 0 when every
test of every run passed.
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
from integration.load import CpuHog, slowdown  # noqa: E402  (the test's own hog)
from pytest_runs import run_pytest  # noqa: E402

__all__ = ["main", "run_once"]

TEST = "test/integration/test_agent_killed.py::test_killed_agent_is_tolerated_and_rejoins"
RUN_TIMEOUT_S = 1800.0


def run_once(out: pathlib.Path, world: str = "both") -> tuple[dict[str, str], float]:
    """One pytest run of :data:`TEST` (``world``: both parametrisations, or the one of that world);
    ``({test name: "passed" | "failed" | "skipped" | "error"}, wall [s])``."""
    select = [] if world == "both" else ["-k", world]
    outcomes, wall, _status = run_pytest([sys.executable, "-m", "pytest", TEST, *select, "-q", "-s",
                                          "-p", "no:cacheprovider"], ROOT, out, RUN_TIMEOUT_S)
    return {name.split("::")[-1]: outcome for name, outcome in outcomes.items()}, wall


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="loop_agent_killed.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=30, help="pytest runs (each runs both worlds)")
    parser.add_argument("--no-hog", action="store_true", help="no CPU hog: the machine as it is")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="keep every run's log here")
    parser.add_argument("--world", choices=("both", "pybullet", "kinematic"), default="both",
                        help="both parametrisations per run (default), or one")
    parser.add_argument("--minutes", type=float, default=math.inf, help="start no new run after this many minutes")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("loop_agent_killed: source launch_scripts/env.sh first (DDS must stay on this machine)", file=sys.stderr)
        return 2
    base = args.out or pathlib.Path(tempfile.mkdtemp(prefix="flycam_killed_loop_"))
    passed: collections.Counter[str] = collections.Counter()
    seen: collections.Counter[str] = collections.Counter()
    stop_at = time.monotonic() + 60.0 * args.minutes
    for index in range(args.runs):
        if time.monotonic() > stop_at:
            print(f"--minutes {args.minutes:g} reached: {index} of {args.runs} runs done")
            break
        out = base / f"run{index:03d}"
        out.mkdir(parents=True, exist_ok=True)
        load = os.getloadavg()[0]
        if args.no_hog:
            factor = slowdown()
            outcomes, wall = run_once(out, args.world)
        else:
            with CpuHog():
                factor = slowdown()
                outcomes, wall = run_once(out, args.world)
        for name, outcome in outcomes.items():
            seen[name] += 1
            passed[name] += outcome == "passed"
        results = ", ".join(f"{name} {outcome}" for name, outcome in sorted(outcomes.items())) or "no result"
        print(f"[{index + 1}/{args.runs}] {wall:.0f} s, load {load:.1f}, slowdown {factor:.2f}: {results}", flush=True)
    print(f"\n{'no hog' if args.no_hog else 'CPU hog, one busy loop per core'}; logs in {base}")
    for name in sorted(seen):
        print(f"{name}: {passed[name]}/{seen[name]} passed")
    total = sum(seen.values())
    print(f"all: {sum(passed.values())}/{total} passed")
    return 0 if total and sum(passed.values()) == total else 1


if __name__ == "__main__":
    raise SystemExit(main())
