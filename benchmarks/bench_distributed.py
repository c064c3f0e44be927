"""Benchmark of the distributed system: steps/s, real-time factor, start-up time and CPU per process.

Runs ``launch_scripts/run_formation.sh`` (world, recorder, N agents; lockstep, rendered, recording
on) and reads the world's log: ``all N processes ready after X s`` (start-up to all matched),
``run complete: S steps in T s (R steps/s, F x real time)`` and the world's per-phase profile
line. While the run steps it also reads the CPU time of every process of the run from /proc
(world, its render workers, the agents, the recorder), so the report says where the CPU goes.

    source launch_scripts/env.sh
    python benchmarks/bench_distributed.py                       # N = 6 and 12, LT (200 steps), 3 runs each
    python benchmarks/bench_distributed.py --n 12 --workers 0 1 2 3 --repeats 2
    python benchmarks/bench_distributed.py --startup 10          # N = 12, steps=5, 10 start-ups: p95
    python benchmarks/bench_distributed.py --reference           # and the reference loop after every run
    python benchmarks/bench_distributed.py --transport udp shm   # the project's transport against shared memory

``--reference`` runs the single-process reference loop (:func:`flycam_tools.reference.run_reference`,
the same scenario: LT, rendered, N drones, the same steps) right after every distributed run, in a
process of its own, so that both see the same machine load; the report gives the reference loop's
steps/s and the ratio of the best distributed run to the best reference run.

Render workers are chosen through ``FLYCAM_RENDER_WORKERS`` (read by the world node when its
``render_workers`` parameter is left at -1); ``--workers default`` leaves the machine default.
``--transport``: ``udp`` is the project's Fast DDS profile (launch_scripts/fastdds_profile.xml: user data
over UDPv4 on 127.0.0.1); ``shm`` is the same profile without its unicast locator, so that Fast DDS sends
local data through shared memory (the transport before issue 20), given to the run through
``FLYCAM_FASTDDS_PROFILE``. The runs of the transports alternate, so that both see the same load. The
machine is shared: repeat the runs and read the best and the median. Each run's directory
(bag included, ~70 MB at N = 12) is deleted after it is read unless ``--keep``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

__all__ = ["RunResult", "main", "run_once"]

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUN_FORMATION = ROOT / "launch_scripts" / "run_formation.sh"
FASTDDS_PROFILE = ROOT / "launch_scripts" / "fastdds_profile.xml"
FASTDDS_NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"
TRANSPORTS = ("udp", "shm")
DEFAULT_CAMERAS = (6, 12)
DEFAULT_STEPS = 200
DEFAULT_REPEATS = 3
STARTUP_STEPS = 5
STARTUP_CAMERAS = 12
#: targets of issue 12: steps/s for N = 6 and N = 12 (2.6x and 1.3x real time at 25 Hz)
TARGETS = {6: 65.0, 12: 32.0}
POLL_S = 0.02
CPU_SAMPLE_S = 0.1
RUN_TIMEOUT_S = 900.0
#: seconds the launch script gets after the world's "run complete" (stopping the processes, the judge) before
#: the benchmark stops it; a process that hangs in DDS shutdown is then killed by the script's trap
STOP_GRACE_S = 60.0
P95 = 0.95
_CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
_MS_PER_S = 1000.0

READY_RE = re.compile(r"all (\d+) processes ready after ([0-9.]+) s")
COMPLETE_RE = re.compile(
    r"run complete: (\d+) steps in ([0-9.]+) s \(([0-9.]+) steps/s, ([0-9.]+)x real time\), (\d+) step timeouts"
)
PROFILE_RE = re.compile(
    r"profile, ms per step over \d+ steps: (.*) \(sum ([0-9.]+)\); node thread CPU: (.*) \(sum ([0-9.]+)\)"
)
WORKERS_RE = re.compile(r"render workers: (\d+)")


REFERENCE_SCRIPT = """
import sys, time
from flycam_agent.common.scenario import load_scenario
from flycam_tools.reference import run_reference
n, steps = int(sys.argv[1]), int(sys.argv[2])
scenario = load_scenario("lt", overrides={"n_cameras": n, "steps": steps, "camera_mode": "rendered"})
start = time.perf_counter()
run_reference(scenario)
print(steps / (time.perf_counter() - start))
"""


def reference_rate(n: int, steps: int) -> float:
    """Steps/s of the single-process reference loop on LT, rendered, N drones (a process of its own)."""
    done = subprocess.run([sys.executable, "-c", REFERENCE_SCRIPT, str(n), str(steps)], capture_output=True,
                          text=True, timeout=RUN_TIMEOUT_S, check=False)
    if done.returncode != 0:
        print(f"reference loop failed: {done.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
        return math.nan
    return float(done.stdout.strip().splitlines()[-1])


@dataclass
class RunResult:
    """One run_formation.sh run. Times in seconds; CPU in ms per step and per role."""

    n: int
    steps: int
    workers: str
    ok: bool
    transport: str = "udp"
    ready_s: float = math.nan
    wall_s: float = math.nan
    steps_per_s: float = math.nan
    real_time_factor: float = math.nan
    timeouts: int = 0
    render_workers: int = -1
    phases_ms: dict[str, float] = field(default_factory=dict)
    phases_cpu_ms: dict[str, float] = field(default_factory=dict)
    launch_to_ready_s: float = math.nan
    load_average: float = math.nan
    cpu_ms_per_step: dict[str, float] = field(default_factory=dict)
    cores_used: float = math.nan
    clean_exit: bool = False
    error: str = ""
    reference_steps_per_s: float = math.nan


def _proc_table() -> dict[int, tuple[int, str, float]]:
    """``{pid: (ppid, cmdline, cpu seconds)}`` of every process (user + system time)."""
    table: dict[int, tuple[int, str, float]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = pathlib.Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = pathlib.Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        table[int(entry)] = (int(fields[1]), cmd, (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS)
    return table


def _roles(root: int, table: dict[int, tuple[int, str, float]]) -> dict[int, str]:
    """Role of every process below ``root``: world, render (the world's children), agents, recorder, other."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    roles: dict[int, str] = {}
    stack = [(root, "other")]
    while stack:
        pid, inherited = stack.pop()
        cmd = table[pid][1] if pid in table else ""
        if inherited == "render" or inherited == "world":
            role = "render"  # the forkserver and the workers it forks
        elif "flycam_world.ros.node" in cmd:
            role = "world"
        elif "flycam_tools.recorder" in cmd:
            role = "recorder"
        elif "flycam_agent.ros.node" in cmd:
            role = "agents"
        else:
            role = "other"
        if pid != root:
            roles[pid] = role
        stack.extend((child, role) for child in children.get(pid, []))
    return roles


def _cpu_by_pid(pids: Sequence[int]) -> dict[int, float]:
    out = {}
    for pid in pids:
        try:
            fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[pid] = (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS
    return out


_Sample = tuple[float, dict[int, float]]


def _follow(
    proc: subprocess.Popen[str], log: pathlib.Path
) -> tuple[_Sample | None, _Sample | None, dict[int, str]] | None:
    """Watch a run until it exits: CPU of its processes when the world starts and when it completes.

    None when the world did not complete within RUN_TIMEOUT_S. A launch script still running
    STOP_GRACE_S after the world completed is stopped with SIGTERM (its trap stops every child;
    SIGINT would be ignored by a script started from a background job).
    """
    started: _Sample | None = None
    ended: _Sample | None = None
    latest: dict[int, float] = {}
    roles: dict[int, str] = {}
    next_sample = 0.0
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while proc.poll() is None:
        if time.monotonic() > deadline:
            if ended is None:
                return None
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)
            break
        text = log.read_text() if log.exists() else ""
        now = time.monotonic()
        if started is None and READY_RE.search(text):
            roles = _roles(proc.pid, _proc_table())
            started = (now, _cpu_by_pid(list(roles)))
            latest = dict(started[1])
        elif started is not None and ended is None:
            if now >= next_sample:
                latest.update(_cpu_by_pid(list(roles)))
                next_sample = now + CPU_SAMPLE_S
            if COMPLETE_RE.search(text):
                latest.update(_cpu_by_pid(list(roles)))
                ended = (now, dict(latest))
                deadline = now + STOP_GRACE_S
        time.sleep(POLL_S)
    return started, ended, roles


def shm_profile(path: pathlib.Path) -> pathlib.Path:
    """Write the project's Fast DDS profile without its ``defaultUnicastLocatorList`` to ``path``: local user data
    then goes through shared memory, the transport before issue 20. Returns ``path``."""
    ET.register_namespace("", FASTDDS_NS)
    tree = ET.parse(FASTDDS_PROFILE)
    for rtps in tree.getroot().iter(f"{{{FASTDDS_NS}}}rtps"):
        for locators in rtps.findall(f"{{{FASTDDS_NS}}}defaultUnicastLocatorList"):
            rtps.remove(locators)
    tree.write(path, encoding="UTF-8", xml_declaration=True)
    return path


def run_once(n: int, steps: int, workers: str, out: pathlib.Path, *, extra: Sequence[str] = (),
             transport: str = "udp") -> RunResult:
    """One rendered lockstep LT run with recording; ``workers`` is a count or "default", ``transport`` one of
    :data:`TRANSPORTS` (``shm``: the profile of :func:`shm_profile`, written into ``out``'s parent)."""
    result = RunResult(n=n, steps=steps, workers=workers, ok=False, transport=transport)
    env = dict(os.environ)
    if transport == "shm":
        env["FLYCAM_FASTDDS_PROFILE"] = str(shm_profile(out.parent / "fastdds_profile_shm.xml"))
    else:
        env.pop("FLYCAM_FASTDDS_PROFILE", None)
    if workers == "default":
        env.pop("FLYCAM_RENDER_WORKERS", None)
    else:
        env["FLYCAM_RENDER_WORKERS"] = workers
    command = ["bash", str(RUN_FORMATION), "--scenario", "lt", "--n", str(n), "--camera", "rendered", "--lockstep",
               "--set", f"steps={steps}", "--out", str(out), *extra]
    log = out / "logs" / "world.log"
    result.load_average = os.getloadavg()[0]
    with tempfile.TemporaryFile(mode="w+") as errors:  # a file, not a pipe: nobody reads it during the run
        launched = time.monotonic()
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=errors, text=True, env=env)
        try:
            sampled = _follow(proc, log)
        finally:
            if proc.poll() is None:  # timeout or Ctrl-C: the launch script stops its children in its TERM trap
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=30)
        errors.seek(0)
        stderr = errors.read()
    if sampled is None:
        result.error = f"timeout after {RUN_TIMEOUT_S:.0f} s"
        return result
    started, ended, roles = sampled
    if started is not None:
        result.launch_to_ready_s = started[0] - launched
    text = log.read_text() if log.exists() else ""
    ready = READY_RE.search(text)
    complete = COMPLETE_RE.search(text)
    profile = PROFILE_RE.search(text)
    pool = WORKERS_RE.search(text)
    if ready:
        result.ready_s = float(ready.group(2))
    if pool:
        result.render_workers = int(pool.group(1))
    if complete:
        result.wall_s = float(complete.group(2))
        result.steps_per_s = float(complete.group(3))
        result.real_time_factor = float(complete.group(4))
        result.timeouts = int(complete.group(5))
    if profile:
        for target, group in ((result.phases_ms, 1), (result.phases_cpu_ms, 3)):
            for part in profile.group(group).split(", "):
                name, value = part.rsplit(" ", 1)
                target[name] = float(value)
    if started is not None and ended is not None:
        elapsed = ended[0] - started[0]
        totals: dict[str, float] = {}
        for pid, cpu in ended[1].items():
            role = roles.get(pid, "other")
            totals[role] = totals.get(role, 0.0) + cpu - started[1].get(pid, 0.0)
        result.cpu_ms_per_step = {role: _MS_PER_S * value / steps for role, value in sorted(totals.items())}
        result.cores_used = sum(totals.values()) / max(elapsed, 1e-9)
    result.ok = complete is not None  # the world's figures are in (the stop afterwards may still have failed)
    result.clean_exit = proc.returncode == 0
    if not result.clean_exit:
        last = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        result.error = f"launch script exit {proc.returncode}: {last}"
    return result


def _fmt(values: Sequence[float], digits: int = 1) -> str:
    good = [v for v in values if not math.isnan(v)]
    if not good:
        return "-"
    return f"best {max(good):.{digits}f} / median {statistics.median(good):.{digits}f}"


def _percentile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return math.nan
    rank = q * (len(ordered) - 1)
    low = math.floor(rank)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (rank - low)


def _report(results: Sequence[RunResult]) -> None:
    groups: dict[tuple[int, str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.n, r.workers, r.transport), []).append(r)
    loads = [r.load_average for r in results]
    print(f"\nload average (1 min) at the runs' starts: {min(loads):.1f} .. {max(loads):.1f} on {os.cpu_count()} cores")
    print("N   workers  transport  runs  steps/s (best / median)         real time x (best / median)   "
          "ready s (median)")
    for (n, workers, transport), runs in sorted(groups.items()):
        ok = [r for r in runs if r.ok]
        target = TARGETS.get(n)
        print(f"{n:<3} {workers:<8} {transport:<10} {len(ok)}/{len(runs):<3} {_fmt([r.steps_per_s for r in ok]):<31} "
              f"{_fmt([r.real_time_factor for r in ok], 2):<29} "
              f"{statistics.median([r.ready_s for r in ok]) if ok else math.nan:.2f}"
              + (f"   (target {target:.0f} steps/s)" if target else ""))
        reference = [r.reference_steps_per_s for r in runs if not math.isnan(r.reference_steps_per_s)]
        if reference and ok:
            best = max(r.steps_per_s for r in ok)
            print(f"      reference loop (same runs' load): {_fmt(reference)} steps/s; best distributed / best "
                  f"reference = {best / max(reference):.2f}")
        if ok:
            median_run = sorted(ok, key=lambda r: r.steps_per_s)[len(ok) // 2]
            phases = ", ".join(f"{k} {v:.1f} (cpu {median_run.phases_cpu_ms.get(k, math.nan):.1f})"
                               for k, v in median_run.phases_ms.items())
            cpu = ", ".join(f"{k} {v:.1f}" for k, v in median_run.cpu_ms_per_step.items())
            total = sum(median_run.cpu_ms_per_step.values())
            print(f"      median run: world phases ms/step: {phases}")
            print(f"      median run: CPU ms/step: {cpu}; total {total:.1f} ms/step on "
                  f"{median_run.cores_used:.2f} cores (machine: {os.cpu_count()})")
        for r in runs:
            if not r.ok:
                print(f"      failed run: {r.error}")
            elif not r.clean_exit:
                print(f"      run measured, but its processes did not stop cleanly: {r.error}")


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="bench_distributed.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=list(DEFAULT_CAMERAS), help="numbers of drones")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="steps per run (LT has 200)")
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS, help="runs per configuration")
    parser.add_argument("--workers", nargs="+", default=["default"],
                        help="render worker counts to compare (integers >= 0, or 'default')")
    parser.add_argument("--transport", nargs="+", choices=TRANSPORTS, default=["udp"],
                        help="Fast DDS transports to compare: udp (the project's profile) or shm (shared memory)")
    parser.add_argument("--startup", type=int, default=0, metavar="COUNT",
                        help=f"instead: COUNT start-ups of N={STARTUP_CAMERAS} with steps={STARTUP_STEPS}; p95")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="directory for the runs (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep every run directory (bags are large)")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write every run's numbers here")
    parser.add_argument("--reference", action="store_true",
                        help="after every run, time the single-process reference loop on the same scenario")
    args = parser.parse_args(argv)
    for workers in args.workers:
        if workers != "default" and not (workers.isdigit()):
            parser.error(f"--workers: {workers!r} is not an integer >= 0 or 'default'")
    if args.steps < 1 or args.repeats < 1 or args.startup < 0:
        parser.error("--steps and --repeats must be >= 1 and --startup >= 0")
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("bench_distributed: source launch_scripts/env.sh first (DDS must stay on this machine)", file=sys.stderr)
        return 2
    # SIGTERM ends the benchmark like Ctrl-C: the run in progress is stopped through its launch script
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    base = args.out or pathlib.Path(tempfile.mkdtemp(prefix="flycam_bench_"))
    base.mkdir(parents=True, exist_ok=True)
    plan: list[tuple[int, int, str, str]]
    if args.startup:
        plan = [(STARTUP_CAMERAS, STARTUP_STEPS, workers, transport) for workers in args.workers
                for _ in range(args.startup) for transport in args.transport]
    else:
        plan = [(n, args.steps, workers, transport) for _ in range(args.repeats) for n in args.n
                for workers in args.workers for transport in args.transport]
    results: list[RunResult] = []
    for index, (n, steps, workers, transport) in enumerate(plan):
        out = base / f"run{index:03d}_n{n}_w{workers}_{transport}"
        result = run_once(n, steps, workers, out, transport=transport)
        if args.reference and not args.startup:
            result.reference_steps_per_s = reference_rate(n, steps)
        results.append(result)
        status = (f"{result.steps_per_s:.1f} steps/s, {result.real_time_factor:.2f}x real time, ready after "
                  f"{result.ready_s:.2f} s ({result.launch_to_ready_s:.2f} s from launch), load "
                  f"{result.load_average:.1f}" if result.ok else f"FAILED: {result.error}")
        if result.ok and not result.clean_exit:
            status += f" [stop failed: {result.error}]"
        if not math.isnan(result.reference_steps_per_s):
            status += f"; reference loop {result.reference_steps_per_s:.1f} steps/s"
        print(f"[{index + 1}/{len(plan)}] N={n} workers={workers} ({result.render_workers}) {transport}: {status}",
              flush=True)
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    for transport in args.transport if args.startup else ():
        mine = [r for r in results if r.transport == transport]
        ready = [r.ready_s for r in mine if not math.isnan(r.ready_s)]
        launch = [r.launch_to_ready_s for r in mine if not math.isnan(r.launch_to_ready_s)]
        for label, values in (("world up -> all matched (world log)", ready), ("launch -> all matched", launch)):
            print(f"\nstart-up ({transport}), {label}, N={STARTUP_CAMERAS}, {len(values)} runs: median "
                  f"{statistics.median(values) if values else math.nan:.2f} s, p95 {_percentile(values, P95):.2f} s, "
                  f"max {max(values) if values else math.nan:.2f} s; all: {', '.join(f'{v:.2f}' for v in values)}")
    if not args.startup:
        _report(results)
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=2))
    if args.out is None and not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0 if all(r.ok and r.clean_exit for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
