"""Helpers for integration tests that start real distributed runs through launch_scripts/."""

from __future__ import annotations

import os
import pathlib
import signal
import struct
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO

import numpy as np

from flycam_tools.bag import iter_messages

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
RUN_FORMATION = REPO_ROOT / "launch_scripts" / "run_formation.sh"


STOP_GRACE_S = 30.0  # the launch script's own stop path: SIGTERM, 15 s grace, SIGKILL
PROCESS_STOP_S = 10.0  # [s] a process started by start_process gets after SIGINT, then SIGKILL


@dataclass
class Process:
    """One process a test started by hand (without a launch script), with its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes]


def start_process(name: str, command: list[str], logs: pathlib.Path, env: dict[str, str]) -> Process:
    """Start ``command`` with its output in ``logs/NAME.log``."""
    log = (logs / f"{name}.log").open("wb")
    return Process(name, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env), log)


def stop_processes(processes: list[Process]) -> None:
    """SIGINT every process still running (by its PID), then wait; SIGKILL what does not stop."""
    for proc in processes:
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGINT)
    for proc in processes:
        try:
            proc.popen.wait(timeout=PROCESS_STOP_S)
        except subprocess.TimeoutExpired:
            proc.popen.kill()
            proc.popen.wait()
        proc.log.close()


def stop_script(proc: subprocess.Popen[str]) -> None:
    """Stop a launch script started with ``start_new_session=True`` that is still running: SIGTERM (its trap
    stops the children it started, by PID), then after STOP_GRACE_S SIGKILL to its process group."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the group of the script we started
        proc.communicate()


def run_formation(out: pathlib.Path, args: Sequence[str], *, timeout_s: float = 300.0,
                  env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run launch_scripts/run_formation.sh --out OUT ARGS; the script stops its own children.

    On a timeout the script gets SIGTERM (its trap stops the children it started, by PID); if it
    is still there after STOP_GRACE_S, its whole process group (the script and everything it
    started, in a session of its own) is killed, so a hung run never leaves processes behind.
    """
    proc = subprocess.Popen(["bash", str(RUN_FORMATION), "--out", str(out), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop_script(proc)
        raise
    result = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    if result.returncode != 0:
        logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted((out / "logs").glob("*.log")))
        raise AssertionError(f"run_formation failed ({result.returncode}):\n{result.stdout}\n{result.stderr}\n{logs}")
    return result


def agent_outputs(bag: pathlib.Path, n: int) -> dict[str, np.ndarray]:
    """Per-step agent outputs of a bag as (K, N, ...) arrays, drone axis in id order 1..N."""
    rows: dict[str, dict[tuple[int, int], object]] = {
        "goal_position": {}, "goal_heading": {}, "goal_branch": {}, "predicted_velocity": {},
        "consensus_velocity": {}, "detection_status": {}, "detection_uv": {},
    }
    for topic, _type, _stamp, msg in iter_messages(bag):
        parts = topic.split("/")
        if len(parts) < 3 or not parts[1].startswith("fc"):
            continue
        key = (int(msg.step), int(parts[1][2:]) - 1) if hasattr(msg, "step") else None
        suffix = "/".join(parts[2:])
        if suffix == "goal":
            rows["goal_position"][key] = (msg.position.x, msg.position.y, msg.position.z)
            rows["goal_heading"][key] = (msg.heading.x, msg.heading.y, msg.heading.z)
            rows["goal_branch"][key] = msg.branch
        elif suffix in ("velocity/predicted", "velocity/consensus"):
            name = "predicted_velocity" if suffix.endswith("predicted") else "consensus_velocity"
            rows[name][key] = (msg.velocity.x, msg.velocity.y, msg.velocity.z)
        elif suffix == "detection":
            rows["detection_status"][key] = msg.status
            rows["detection_uv"][key] = (msg.u, msg.v)
    steps = 1 + max(k for k, _ in rows["goal_position"])
    out = {}
    for name, values in rows.items():
        assert len(values) == steps * n, f"{name}: {len(values)} messages for {steps} steps x {n} drones"
        out[name] = np.array([[values[(k, i)] for i in range(n)] for k in range(steps)])
    return out


def _comparable(value: object) -> object:
    """A value of a decoded rosbags message as nested plain data; floats by their bytes (NaN == NaN)."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, list | tuple):
        return [_comparable(v) for v in value]
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    fields = getattr(value, "__dataclass_fields__", None)
    if fields is not None:
        return {name: _comparable(getattr(value, name)) for name in fields}
    return value


def decoded_messages(bag: pathlib.Path) -> list[tuple[str, int, object]]:
    """Every message of a bag in record order as (topic, record time [ns], comparable content)."""
    return [(topic, stamp, _comparable(msg)) for topic, _type, stamp, msg in iter_messages(bag)]
