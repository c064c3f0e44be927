"""Free-running mode (``lockstep: false``, the mode of a real deployment) against lockstep.

For every trajectory and N asked for (default LT, ST, T1 and N = 6, 12; rendered cameras, goal
heading, locked mount: the presets): one distributed run through ``launch_scripts/run_formation.sh
--free-running`` (the world flies a step every 40 ms of wall time whatever has arrived; recording
on), judged from its bag; and the lockstep result of the same scenario from the single-process
reference loop, which ``test/integration/test_equivalence.py`` shows equals a distributed lockstep
run bit for bit (taken from ``--cache``, the sweep cache, when that run is in it).

Per run it prints the view ratio (mean / min) in both modes, the step rate the free-running world
reached, and the late goals the world counted: a drone whose goal of step k was not in when step k
was flown (it flew its last goal), as steps with a late drone, drone-steps, and the first steps.

    source launch_scripts/env.sh
    python benchmarks/bench_free_running.py                               # LT, ST, T1 x N = 6, 12
    python benchmarks/bench_free_running.py --trajectory lt st --n 6 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from flycam_agent.common.scenario import Scenario, load_scenario
from flycam_tools.reference import run_reference
from flycam_tools.sim import summary_of
from flycam_tools.sweep import cache_key

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUN_FORMATION = ROOT / "launch_scripts" / "run_formation.sh"
DEFAULT_TRAJECTORIES = ("lt", "st", "t1")
DEFAULT_N = (6, 12)
RUN_TIMEOUT_S = 1800.0
COMPLETE_RE = re.compile(r"run complete: (\d+) steps in ([0-9.]+) s \(([0-9.]+) steps/s, ([0-9.]+)x real time\)")
LATE_RE = re.compile(
    r"free-running: late goals at (\d+) of (\d+) steps, (\d+) of (\d+) drone-steps \((\d+) arrived after their step\); "
    r"per drone (.*); steps (.*)$"
)
FIRST_LATE_SHOWN = 60  # characters of the late steps' ranges shown in the table


@dataclass
class FreeRun:
    """One trajectory and N: lockstep and free-running results."""

    preset: str
    n: int
    steps: int
    lockstep: dict[str, Any]
    free: dict[str, Any]
    steps_per_s: float
    late_steps: int
    late_drone_steps: int
    drone_steps: int
    late_arrivals: int
    late_ranges: str
    per_drone: str
    load: float


def scenario_of(preset: str, n: int, *, lockstep: bool) -> Scenario:
    """The preset with N drones, in lockstep or free-running mode."""
    return load_scenario(preset, overrides={"n_cameras": n, "lockstep": lockstep})


def lockstep_summary(preset: str, n: int, cache: pathlib.Path | None) -> dict[str, Any]:
    """The judge's summary of the lockstep run (reference loop), from the sweep cache when it is there."""
    scenario = scenario_of(preset, n, lockstep=True)
    if cache is not None:
        path = cache / f"{cache_key(scenario)}.json"
        if path.is_file():
            cached: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
            return cached
    return summary_of(run_reference(scenario), scenario)


def free_run(preset: str, n: int, out: pathlib.Path) -> tuple[dict[str, Any], str]:
    """One distributed free-running run; its summary.json and the world log."""
    command = [str(RUN_FORMATION), "--scenario", preset, "--n", str(n), "--free-running", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    log_path = out / "logs" / "world.log"
    world_log = log_path.read_text(encoding="utf-8") if log_path.exists() else ""
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"{preset} N={n}: run_formation.sh exit {done.returncode}: {tail}")
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return summary, world_log


def measure(preset: str, n: int, base: pathlib.Path, cache: pathlib.Path | None) -> FreeRun:
    """Lockstep and free-running results of one preset and N."""
    load = float(pathlib.Path("/proc/loadavg").read_text().split()[0])
    out = base / f"{preset}_n{n}_{time.strftime('%H%M%S')}"
    free, world_log = free_run(preset, n, out)
    complete = COMPLETE_RE.search(world_log)
    late = next((m for m in (LATE_RE.search(line) for line in world_log.splitlines()) if m), None)
    if complete is None or late is None:
        raise RuntimeError(f"{preset} N={n}: the world log has no 'run complete' or no late-goal line")
    lockstep = lockstep_summary(preset, n, cache)
    return FreeRun(
        preset=preset, n=n, steps=int(free["steps"]), lockstep=lockstep, free=free,
        steps_per_s=float(complete.group(3)), late_steps=int(late.group(1)), late_drone_steps=int(late.group(3)),
        drone_steps=int(late.group(4)), late_arrivals=int(late.group(5)), per_drone=late.group(6),
        late_ranges=late.group(7), load=load,
    )


def _ratio(summary: dict[str, Any]) -> str:
    return f"{summary['view_ratio_mean']:.3f} / {summary['view_ratio_min']:.3f}"


def report(runs: Sequence[FreeRun]) -> None:
    """The table, one line per run."""
    print(f"{'run':<8} {'steps':>5} {'lockstep view (mean / min)':>27} {'free view (mean / min)':>23} "
          f"{'free steps/s':>12} {'late steps':>10} {'late drone-steps':>17} {'load':>5}  first late steps")
    for r in runs:
        share = 100.0 * r.late_drone_steps / max(r.drone_steps, 1)
        ranges = r.late_ranges
        if len(ranges) > FIRST_LATE_SHOWN:
            ranges = ranges[:FIRST_LATE_SHOWN] + " ..."
        print(f"{r.preset.upper()} N={r.n:<3} {r.steps:>5} {_ratio(r.lockstep):>27} {_ratio(r.free):>23} "
              f"{r.steps_per_s:>12.1f} {r.late_steps:>10} {r.late_drone_steps:>8} ({share:4.1f} %) "
              f"{r.load:>5.1f}  {ranges}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trajectory", nargs="+", default=list(DEFAULT_TRAJECTORIES),
                        help="presets (default: lt st t1)")
    parser.add_argument("--n", nargs="+", type=int, default=list(DEFAULT_N), help="formation sizes (default: 6 12)")
    parser.add_argument("--repeats", type=int, default=1, help="free-running runs per trajectory and N")
    parser.add_argument("--cache", type=pathlib.Path, default=ROOT / "runs" / "sweep-cache",
                        help="sweep cache to take lockstep results from (default runs/sweep-cache)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="keep the runs here (default: a temp dir)")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write every run's figures here")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    base = args.out or pathlib.Path(tempfile.mkdtemp(prefix="flycam-free-"))
    base.mkdir(parents=True, exist_ok=True)
    runs: list[FreeRun] = []
    try:
        for preset in args.trajectory:
            for n in args.n:
                for _ in range(args.repeats):
                    run = measure(preset, n, base, args.cache if args.cache.is_dir() else None)
                    runs.append(run)
                    print(f"[{len(runs)}] {preset.upper()} N={n}: free {_ratio(run.free)} vs lockstep "
                          f"{_ratio(run.lockstep)}, {run.steps_per_s:.1f} steps/s, late drone-steps "
                          f"{run.late_drone_steps} of {run.drone_steps}", flush=True)
    except (RuntimeError, subprocess.TimeoutExpired) as err:
        print(f"bench_free_running: error: {err}", file=sys.stderr)
        return 1
    finally:
        if args.out is None:
            shutil.rmtree(base, ignore_errors=True)
    print()
    report(runs)
    if args.json is not None:
        rows = [{k: v for k, v in vars(r).items() if k not in ("lockstep", "free")}
                | {"lockstep_view": [r.lockstep["view_ratio_mean"], r.lockstep["view_ratio_min"]],
                   "free_view": [r.free["view_ratio_mean"], r.free["view_ratio_min"]]}
                for r in runs]
        args.json.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
