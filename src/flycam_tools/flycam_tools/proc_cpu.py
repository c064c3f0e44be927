"""CPU time per role of a multi-process run, from /proc (Linux): what each kind of process costs per step.

A launch script samples the cumulative CPU time of its children at the start of the run and at its end
and prints the difference per role::

    python -m flycam_tools.proc_cpu watch --start-file PROGRESS --until PID --start START.json \
        --end END.json agent/fc1=PID bridge/fc1=PID px4/1=PID ...
    python -m flycam_tools.proc_cpu report --start START.json --end END.json --steps K [--json OUT]

``watch`` takes the start sample once ``--start-file`` exists (the recorder's progress file: the first
step is stored) and an end sample every second until process ``--until`` (the world) has exited, so the
last one is at most a second before the end and still holds every process (``sample`` takes one now).

A process counts with all its live descendants (render workers, PX4's threads are in the process
already). ``ROLE/NAME`` names a process; the report sums each role, and gives its share of one core
over the wall time between the samples and its milliseconds per step and per process.

Pure Python: no rclpy.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from flycam_tools.cli import OneLineParser
from flycam_tools.progress import process_alive

__all__ = ["RoleCost", "main", "process_cpu_seconds", "role_costs", "sample"]

_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_MS_PER_S = 1000.0
WATCH_POLL_S = 0.05
WATCH_PERIOD_S = 1.0


def _stat_fields(pid: int, proc: Path) -> list[str] | None:
    try:
        text = (proc / str(pid) / "stat").read_text()
    except OSError:
        return None
    # the command name (field 2) is in parentheses and may hold spaces: split after its last ')'
    return text[text.rindex(")") + 2:].split()


def process_cpu_seconds(pid: int, *, proc: Path = Path("/proc")) -> float:
    """User + system CPU seconds of process ``pid`` and of its live descendants (0 when it is gone)."""
    children: dict[int, list[int]] = {}
    for entry in proc.iterdir():
        if entry.name.isdigit():
            fields = _stat_fields(int(entry.name), proc)
            if fields is not None:
                children.setdefault(int(fields[1]), []).append(int(entry.name))  # fields[1]: ppid
    total = 0.0
    stack = [pid]
    seen: set[int] = set()
    while stack:
        current = stack.pop()
        if current in seen:
            continue
        seen.add(current)
        fields = _stat_fields(current, proc)
        if fields is None:
            continue
        total += (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS  # utime, stime (fields 14, 15 of stat)
        stack.extend(children.get(current, []))
    return total


def sample(named_pids: Mapping[str, int]) -> dict[str, object]:
    """``{"time": monotonic s, "cpu": {name: CPU s}}`` of every named process now."""
    return {"time": time.monotonic(), "cpu": {name: process_cpu_seconds(pid) for name, pid in named_pids.items()}}


@dataclass(frozen=True)
class RoleCost:
    """CPU of one role between two samples.

    Attributes:
        role: the part of the name before ``/``.
        processes: how many processes of that role.
        cpu_seconds: their CPU seconds summed.
        core_share: ``cpu_seconds`` / wall seconds: fraction of one core.
        ms_per_step: milliseconds of CPU per step, all processes of the role.
        ms_per_step_each: the same per process.
    """

    role: str
    processes: int
    cpu_seconds: float
    core_share: float
    ms_per_step: float
    ms_per_step_each: float


def role_costs(start: Mapping[str, object], end: Mapping[str, object], steps: int) -> list[RoleCost]:
    """Per-role CPU between two :func:`sample` results over ``steps`` steps (roles in first-seen order)."""
    wall = max(float(end["time"]) - float(start["time"]), 1e-9)  # type: ignore[arg-type]
    begin: dict[str, float] = dict(start["cpu"])  # type: ignore[call-overload]
    finish: dict[str, float] = dict(end["cpu"])  # type: ignore[call-overload]
    roles: dict[str, list[float]] = {}
    for name, cpu in finish.items():
        roles.setdefault(name.split("/", 1)[0], []).append(max(0.0, cpu - begin.get(name, 0.0)))
    out = []
    for role, spent in roles.items():
        total = sum(spent)
        per_step = _MS_PER_S * total / max(steps, 1)
        out.append(RoleCost(role=role, processes=len(spent), cpu_seconds=total, core_share=total / wall,
                            ms_per_step=per_step, ms_per_step_each=per_step / len(spent)))
    return out


def _write(path: Path, data: Mapping[str, object]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)


def _watch(start_file: Path, until: int, start: Path, end: Path, named: Mapping[str, int]) -> int:
    while not start_file.exists():
        if not process_alive(until):
            return 0
        time.sleep(WATCH_POLL_S)
    _write(start, sample(named))
    while process_alive(until):
        taken = sample(named)
        if process_alive(until):  # else a process may have gone while it was read: keep the previous sample
            _write(end, taken)
        time.sleep(WATCH_PERIOD_S)
    return 0


def _named_pids(items: Sequence[str], parser: argparse.ArgumentParser) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in items:
        name, _, pid = item.partition("=")
        if not name or not pid.isdigit():
            parser.error(f"{item!r} is not ROLE/NAME=PID")
        out[name] = int(pid)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="flycam-proc-cpu", description="CPU time per role of a multi-process run")
    sub = parser.add_subparsers(dest="command", required=True)
    take = sub.add_parser("sample", help="write the cumulative CPU seconds of named processes")
    take.add_argument("--out", required=True, type=Path)
    take.add_argument("processes", nargs="+", help="ROLE/NAME=PID")
    watch = sub.add_parser("watch", help="start sample once a file exists, end samples until a process exits")
    watch.add_argument("--start-file", required=True, type=Path)
    watch.add_argument("--until", required=True, type=int, help="PID whose end ends the watch")
    watch.add_argument("--start", required=True, type=Path)
    watch.add_argument("--end", required=True, type=Path)
    watch.add_argument("processes", nargs="+", help="ROLE/NAME=PID")
    report = sub.add_parser("report", help="print per-role CPU between two samples")
    report.add_argument("--start", required=True, type=Path)
    report.add_argument("--end", required=True, type=Path)
    report.add_argument("--steps", required=True, type=int)
    report.add_argument("--json", type=Path, help="also write the table as JSON")
    args = parser.parse_args(argv)
    if args.command == "sample":
        args.out.write_text(json.dumps(sample(_named_pids(args.processes, parser))))
        return 0
    if args.command == "watch":
        return _watch(args.start_file, args.until, args.start, args.end, _named_pids(args.processes, parser))
    try:
        start, end = json.loads(args.start.read_text()), json.loads(args.end.read_text())
    except (OSError, ValueError) as err:
        print(f"flycam-proc-cpu: error: cannot read the samples: {err}", file=sys.stderr)
        return 2
    costs = role_costs(start, end, args.steps)
    wall = float(end["time"]) - float(start["time"])
    print(f"CPU per role over {args.steps} steps, {wall:.1f} s of wall time (1.0 core = 100 %):")
    for cost in costs:
        print(f"  {cost.role:<9} x{cost.processes:<2} {100 * cost.core_share:6.1f} % of a core, "
              f"{cost.ms_per_step:7.2f} ms CPU per step ({cost.ms_per_step_each:.2f} each)")
    total = sum(c.core_share for c in costs)
    print(f"  {'all':<12} {100 * total:6.1f} % of a core (the machine has {os.cpu_count()} cores)")
    if args.json is not None:
        args.json.write_text(json.dumps({"wall_s": wall, "steps": args.steps,
                                         "roles": [c.__dict__ for c in costs]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
