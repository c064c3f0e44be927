"""The unchanged agents on PX4 SITL (``launch_scripts/run_px4.sh``), beside the pybullet world's results.

For every run asked for (``TRAJECTORY:N``, default LT:3 ST:3 LT:6 ST:6 T1:3) this runs the whole PX4
stack (XRCE agent, N PX4 SIH instances, N bridges, the scene node, the recorder, N agents; free-running,
real time), judges its bag and prints per run: the view ratio (mean / min), the formation error
(mean / max), the late goals per drone (the scene's count: a goal of step k not in when step k+1
began), the take-off time (start of the processes to every vehicle ready at its take-off point), the
step rate, and the CPU per role during the run (% of one core; the machine's total is 100 % x cores).
With ``--compare`` the same scenario also runs in the pybullet world: the single-process reference
loop (lockstep, the SE(3) controller of the paper; ``test_equivalence`` shows it equals a distributed
lockstep run bit for bit) and a distributed free-running run (``run_formation.sh --free-running``).

    source launch_scripts/env.sh
    python benchmarks/bench_px4.py                                   # LT:3 ST:3 LT:6 ST:6 T1:3, projection
    python benchmarks/bench_px4.py --runs T1:3 --compare --camera rendered --repeats 2 --json t1.json

Needs PX4 (``launch_scripts/px4_env.sh``); without it, it says what is missing and exits 2.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from flycam_agent.common.scenario import load_scenario, parse_assignment
from flycam_tools.reference import run_reference
from flycam_tools.sim import summary_of

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUN_PX4 = ROOT / "launch_scripts" / "run_px4.sh"
RUN_FORMATION = ROOT / "launch_scripts" / "run_formation.sh"
DEFAULT_RUNS = ("LT:3", "ST:3", "LT:6", "ST:6", "T1:3")
RUN_TIMEOUT_S = 3600.0
READY_RE = re.compile(r"all (\d+) processes ready after ([0-9.]+) s")
COMPLETE_RE = re.compile(r"run complete: (\d+) steps in ([0-9.]+) s \(([0-9.]+) steps/s")
LATE_RE = re.compile(r"free-running: late goals at (\d+) of (\d+) steps, (\d+) of (\d+) drone-steps "
                     r"\((\d+) arrived after their step\); per drone ([^;]*);")
BRIDGE_RE = re.compile(r"bridge of drone (\d+): (\w+)(?: \(([^)]*)\))?; late goals at (\d+) of (\d+) steps")


@dataclass
class Px4Run:
    """One PX4 SITL run and what it measured."""

    trajectory: str
    n: int
    camera: str
    status: str
    view: tuple[float, float] = (float("nan"), float("nan"))
    formation_error: tuple[float, float] = (float("nan"), float("nan"))
    steps: int = 0
    steps_per_s: float = float("nan")
    ready_s: float = float("nan")
    late_drone_steps: int = 0
    drone_steps: int = 0
    late_per_drone: str = ""
    bridges: list[str] = field(default_factory=list)
    cpu: dict[str, float] = field(default_factory=dict)  # role -> % of one core
    reference: tuple[float, float] | None = None
    sim_free: tuple[float, float] | None = None
    out: str = ""


def _pair(summary: dict[str, Any], key: str, other: str) -> tuple[float, float]:
    return float(summary[f"{key}_mean"]), float(summary[f"{key}_{other}"])


def _scenario_args(trajectory: str, n: int, camera: str, extra: Sequence[str]) -> list[str]:
    args = ["--trajectory", trajectory, "--n", str(n), "--camera", camera]
    for item in extra:
        args += ["--set", item]
    return args


def px4_run(trajectory: str, n: int, camera: str, extra: Sequence[str], out: pathlib.Path, *,
            render_workers: int = 0) -> Px4Run:
    """One ``run_px4.sh`` run, judged and read back from its outputs."""
    command = [str(RUN_PX4), *_scenario_args(trajectory, n, camera, extra), "--out", str(out),
               "--render-workers", str(render_workers)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    run = Px4Run(trajectory=trajectory, n=n, camera=camera, status=f"exit {done.returncode}", out=str(out))
    scene_log = (out / "logs" / "scene.log").read_text(encoding="utf-8") if (out / "logs" / "scene.log").exists() \
        else ""
    if (ready := READY_RE.search(scene_log)) is not None:
        run.ready_s = float(ready.group(2))
    if (complete := COMPLETE_RE.search(scene_log)) is not None:
        run.steps_per_s = float(complete.group(3))
    if (late := LATE_RE.search(scene_log)) is not None:
        run.late_drone_steps, run.drone_steps = int(late.group(3)), int(late.group(4))
        run.late_per_drone = late.group(6)
    for path in sorted((out / "logs").glob("bridge*.log")):
        found = BRIDGE_RE.findall(path.read_text(encoding="utf-8"))
        if found:
            drone, phase, why, late_steps, steps = found[-1]
            run.bridges.append(f"{drone}: {phase}{' (' + why + ')' if why else ''}, late {late_steps}/{steps}")
    cpu_path = out / "logs" / "cpu.json"
    if cpu_path.exists():
        roles = json.loads(cpu_path.read_text(encoding="utf-8"))["roles"]
        run.cpu = {r["role"]: 100.0 * float(r["core_share"]) for r in roles}
    summary_path = out / "summary.json"
    if done.returncode == 0 and summary_path.exists():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        run.status = str(summary.get("run_status", "complete"))
        run.view = _pair(summary, "view_ratio", "min")
        run.formation_error = _pair(summary, "formation_error", "max")
        run.steps = int(summary["steps"])
    else:
        tail = " | ".join(done.stderr.strip().splitlines()[-4:]) or "(no output)"
        print(f"bench_px4: {trajectory} N={n}: run_px4.sh exit {done.returncode}: {tail}", file=sys.stderr)
    return run


def reference_view(trajectory: str, n: int, camera: str, extra: Sequence[str]) -> tuple[float, float]:
    """The pybullet world's lockstep view ratio (mean, min) of the same scenario (reference loop)."""
    overrides: dict[str, Any] = {"trajectory": trajectory, "n_cameras": n, "camera_mode": camera, "lockstep": True}
    overrides.update(parse_assignment(item) for item in extra)
    scenario = load_scenario(None, overrides=overrides)
    summary = summary_of(run_reference(scenario), scenario)
    return float(summary["view_ratio_mean"]), float(summary["view_ratio_min"])


def sim_free_view(trajectory: str, n: int, camera: str, extra: Sequence[str], out: pathlib.Path) -> tuple[float, float]:
    """The pybullet world's view ratio (mean, min) in a distributed free-running run of the same scenario."""
    command = [str(RUN_FORMATION), *_scenario_args(trajectory, n, camera, extra), "--free-running", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    if done.returncode != 0:
        return float("nan"), float("nan")
    return _pair(json.loads((out / "summary.json").read_text(encoding="utf-8")), "view_ratio", "min")


def _fmt(pair: tuple[float, float] | None) -> str:
    return "-" if pair is None else f"{pair[0]:.3f} / {pair[1]:.3f}"


def report(runs: Sequence[Px4Run]) -> None:
    """The tables: results, then CPU per role."""
    print(f"{'run':<10} {'camera':<10} {'status':<9} {'PX4 view':>15} {'ref lockstep':>15} {'sim free':>15} "
          f"{'form. err m':>13} {'steps/s':>7} {'ready s':>7} {'late drone-steps':>17}  late per drone")
    for r in runs:
        share = 100.0 * r.late_drone_steps / max(r.drone_steps, 1)
        print(f"{r.trajectory} N={r.n:<4} {r.camera:<10} {r.status:<9} {_fmt(r.view):>15} {_fmt(r.reference):>15} "
              f"{_fmt(r.sim_free):>15} {r.formation_error[0]:>5.2f} / {r.formation_error[1]:<5.2f} "
              f"{r.steps_per_s:>7.1f} {r.ready_s:>7.1f} {r.late_drone_steps:>7} ({share:4.1f} %)  {r.late_per_drone}")
    roles = sorted({role for r in runs for role in r.cpu})
    print(f"\nCPU per role during the run, % of one core (the machine: {os.cpu_count()} cores = "
          f"{100 * (os.cpu_count() or 1)} %)")
    print(f"{'run':<10} " + " ".join(f"{role:>9}" for role in roles) + f" {'all':>7}")
    for r in runs:
        print(f"{r.trajectory} N={r.n:<4} " + " ".join(f"{r.cpu.get(role, float('nan')):>9.1f}" for role in roles)
              + f" {sum(r.cpu.values()):>7.1f}")
    for r in runs:
        if r.bridges:
            print(f"{r.trajectory} N={r.n} bridges: " + "; ".join(r.bridges))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", default=list(DEFAULT_RUNS), help="TRAJECTORY:N (default: %(default)s)")
    parser.add_argument("--camera", choices=("projection", "rendered"), default="projection")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="scenario overrides")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--render-workers", type=int, default=0, help="the scene's render workers (run_px4.sh)")
    parser.add_argument("--compare", action="store_true", help="also the pybullet world: reference loop (lockstep) "
                                                               "and a distributed free-running run")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="keep the runs here (default: a temp dir)")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write every run's figures here")
    args = parser.parse_args(argv)
    if os.environ.get("FLYCAM_PX4_READY") != "1":
        missing = os.environ.get("FLYCAM_PX4_MISSING", "source launch_scripts/px4_env.sh")
        print(f"bench_px4: PX4 is not installed ({missing})", file=sys.stderr)
        return 2
    wanted: list[tuple[str, int]] = []
    for item in args.runs:
        trajectory, _, n = item.partition(":")
        if not n.isdigit():
            parser.error(f"--runs {item!r} is not TRAJECTORY:N")
        wanted.append((trajectory.upper(), int(n)))
    base = args.out or pathlib.Path(tempfile.mkdtemp(prefix="flycam-px4-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    runs: list[Px4Run] = []
    try:
        for trajectory, n in wanted:
            reference = reference_view(trajectory, n, args.camera, args.set) if args.compare else None
            for repeat in range(args.repeats):
                name = f"{trajectory}_n{n}_{args.camera}_{repeat}_{time.strftime('%H%M%S')}"
                run = px4_run(trajectory, n, args.camera, args.set, base / name, render_workers=args.render_workers)
                run.reference = reference
                if args.compare:
                    run.sim_free = sim_free_view(trajectory, n, args.camera, args.set, base / f"{name}_sim")
                runs.append(run)
                print(f"[{len(runs)}] {trajectory} N={n}: PX4 {_fmt(run.view)} ({run.status}), reference "
                      f"{_fmt(reference)}, sim free {_fmt(run.sim_free)}, late {run.late_drone_steps}/"
                      f"{run.drone_steps}, CPU {sum(run.cpu.values()):.0f} %", flush=True)
    finally:
        if args.out is None:
            shutil.rmtree(base, ignore_errors=True)
    print()
    report(runs)
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in runs], indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
