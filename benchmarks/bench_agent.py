"""Benchmark: one agent's CPU per step in a distributed run, split into what it spends it on.

    source launch_scripts/env.sh
    python benchmarks/bench_agent.py [--n 12] [--steps 200] [--camera rendered] [--repeats 1]

Starts a run itself (recorder, agents fc2..fcN as ``python -m flycam_agent.ros.node``, the world;
lockstep, LT, the scenario's camera), with agent fc1 run by this file (``--agent``): the same
:class:`~flycam_agent.ros.node.AgentNode`, with timers around its parts, all in the thread that
spins (``time.thread_time``):

- control law: :class:`~flycam_agent.core.agent.FlyingCamera`'s ``predict`` (detector included),
  ``consensus``, ``decide``, ``skip``;
- scheduler: :class:`~flycam_agent.core.scheduler.AgentScheduler`'s entry points, less the control law;
- decoding: ``flycam_agent.ros.cdr.decode_*``;
- publish: encoding and ``Publisher.publish`` of the shares, the detection and the goal;
- callbacks, rest: the node's callbacks less the above (checks, conversions);
- executor + DDS: the process's CPU (``time.process_time``: every thread, Fast DDS's included) less
  all the callbacks, i.e. rclpy's executor, taking the messages, and the middleware's threads.

From the first odometry message to the end of the run; per step = divided by the goals published.
The profiled agent's total is printed next to fc2's (not instrumented, from /proc) so the timers'
own cost shows. Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[1]
PARTS = ("control law", "scheduler", "decoding", "publish", "callbacks, rest", "executor + DDS")
RUN_TIMEOUT_S = 900.0
STOP_TIMEOUT_S = 20.0
MS = 1e3
POLL_S = 0.05


# ------------------------------------------------------------------------------ the profiled agent
class Clock:
    """Inclusive thread CPU time [s] per label; nested labels are counted in each of their enclosing ones."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self.started = 0.0
        self.process_start: float | None = None
        self.goals = 0

    def wrap(self, label: str, inner: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.spent[label] = self.spent.get(label, 0.0) + time.thread_time() - start
        return timed


def run_profiled_agent(out: pathlib.Path, ros_args: list[str]) -> int:
    """Run AgentNode with the timers of the module docstring; write the totals to ``out`` at exit."""
    from flycam_agent.core import agent as core_agent
    from flycam_agent.core import scheduler as core_scheduler
    from flycam_agent.ros import cdr, node

    clock = Clock()
    for name in ("predict", "consensus", "decide", "skip"):
        setattr(core_agent.FlyingCamera, name, clock.wrap("control law", getattr(core_agent.FlyingCamera, name)))
    for name in ("on_mounting", "on_image", "on_odometry", "on_neighbours", "on_share", "take_outputs",
                 "check_silence", "reject"):
        setattr(core_scheduler.AgentScheduler, name,
                clock.wrap("scheduler+control", getattr(core_scheduler.AgentScheduler, name)))
    for name in dir(cdr):
        if name.startswith("decode_"):
            setattr(cdr, name, clock.wrap("decoding", getattr(cdr, name)))
    for name in ("_publish_share", "_publish_detection", "_publish_goal"):
        setattr(node.AgentNode, name, clock.wrap("publish", getattr(node.AgentNode, name)))
    goal = node.AgentNode._publish_goal

    def counted_goal(self: Any, *args: Any) -> None:
        clock.goals += 1
        goal(self, *args)

    node.AgentNode._publish_goal = counted_goal  # type: ignore[method-assign]
    odom = node.AgentNode._on_odom

    def first_odom(self: Any, data: bytes) -> None:
        if clock.process_start is None:  # start of the run: everything before is start-up
            clock.process_start = time.process_time()
            clock.spent.clear()
        odom(self, data)

    node.AgentNode._on_odom = first_odom  # type: ignore[method-assign]
    for name in ("_on_mounting", "_on_camera_info", "_on_image", "_on_projection", "_on_odom", "_on_neighbours",
                 "_check_silence", "_check_ready"):
        setattr(node.AgentNode, name, clock.wrap("callbacks", getattr(node.AgentNode, name)))
    handler = node.AgentNode._share_handler
    node.AgentNode._share_handler = lambda self, j: clock.wrap("callbacks", handler(self, j))  # type: ignore
    try:
        return node.main([sys.argv[0], *ros_args])
    finally:
        total = time.process_time() - (clock.process_start or 0.0)
        out.write_text(json.dumps({"total": total, "goals": clock.goals, "spent": clock.spent}))


# ------------------------------------------------------------------------------ the driver
def _split(profile: dict[str, Any]) -> dict[str, float]:
    """ms per step of each part (PARTS) and the total, from a profiled agent's JSON."""
    spent, steps = profile["spent"], max(1, profile["goals"])
    control = spent.get("control law", 0.0)
    scheduler = spent.get("scheduler+control", 0.0) - control
    decoding, publish, callbacks = spent.get("decoding", 0.0), spent.get("publish", 0.0), spent.get("callbacks", 0.0)
    parts = {"control law": control, "scheduler": scheduler, "decoding": decoding, "publish": publish,
             "callbacks, rest": callbacks - control - scheduler - decoding - publish,
             "executor + DDS": profile["total"] - callbacks, "total": profile["total"]}
    return {k: v / steps * MS for k, v in parts.items()}


def run_once(n: int, steps: int, camera: str, folder: pathlib.Path) -> tuple[dict[str, float], float, int]:
    """One run; returns (fc1's split [ms per step], fc2's total [ms per step, /proc], goals of fc1)."""
    from flycam_tools.proc_cpu import process_cpu_seconds

    folder.mkdir(parents=True)
    params = folder / "scenario.yaml"
    subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--scenario", "lt", "--n", str(n), "--camera", camera,
                    "--set", f"steps={steps}", "--out", str(params)], check=True, capture_output=True)
    ros = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(name: str, argv: list[str]) -> None:
        with (folder / f"{name}.log").open("wb") as log:
            procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)

    profile_json = folder / "fc1-profile.json"
    try:
        start("recorder", [sys.executable, "-m", "flycam_tools.recorder", "--out", str(folder / "bag"), *ros])
        start("fc1", [sys.executable, __file__, "--agent", str(profile_json), *ros, "-r", "__ns:=/fc1"])
        for i in range(2, n + 1):
            start(f"fc{i}", [sys.executable, "-m", "flycam_agent.ros.node", *ros, "-r", f"__ns:=/fc{i}"])
        start("world", [sys.executable, "-m", "flycam_world.ros.node", *ros, "-p", "start_timeout:=120.0"])
        log = folder / "world.log"
        while "ready after" not in log.read_text(errors="replace"):
            if procs["world"].poll() is not None:
                raise SystemExit(f"the world exited: {log.read_text(errors='replace')[-500:]}")
            time.sleep(POLL_S)
        fc2_start = process_cpu_seconds(procs["fc2"].pid)
        procs["world"].wait(timeout=RUN_TIMEOUT_S)
        fc2_total = process_cpu_seconds(procs["fc2"].pid) - fc2_start
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    profile = json.loads(profile_json.read_text())
    return _split(profile), fc2_total / max(1, profile["goals"]) * MS, int(profile["goals"])


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--agent":
        return run_profiled_agent(pathlib.Path(sys.argv[2]), sys.argv[3:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[12])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--camera", default="rendered", choices=("rendered", "projection"))
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    print(f"one agent's CPU per step [ms], LT, {args.steps} steps, {args.camera}, lockstep, recording on; "
          f"1-min load {os.getloadavg()[0]:.1f}")
    print("  " + " ".join(f"{h:>15s}" for h in ("N", *PARTS, "total", "fc2 (plain)")))
    with tempfile.TemporaryDirectory(prefix="flycam-bench-agent-") as tmp:
        for n in args.n:
            for repeat in range(args.repeats):
                split, plain, goals = run_once(n, args.steps, args.camera, pathlib.Path(tmp) / f"n{n}-{repeat}")
                cells = [f"{n:>15d}", *(f"{split[p]:15.3f}" for p in (*PARTS, "total")), f"{plain:15.3f}"]
                print("  " + " ".join(cells) + f"   ({goals} goals)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
