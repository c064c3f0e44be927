"""A reader that starts late loses nothing: the recorder started after the world and the agents are up.

Every process knows from the contract who reads each of its topics (``contract.agent_output_readers``,
``contract.world_output_readers``) and is ready only when its writers have matched that many readers, not
only the readers the graph lists at that moment. So an agent whose recorder is not there yet waits for it
(it must not say ready before the recorder has even started: on main before issue 20 it did, and a message
of step 0 written before its writer matched the recorder was lost), and the bag holds every message of step 0.
The world, the agents and the recorder are started by hand here (the launch script starts the recorder first).
"""

from __future__ import annotations

import collections
import pathlib
import re
import subprocess
import sys
import time

import pytest

from flycam_tools.bag import iter_messages

from .load import scaled
from .runs import Process, start_process, stop_processes

pytestmark = [pytest.mark.ros]

N = 4
STEPS = 30
NS_PER_STEP = 40_000_000
READY_RE = re.compile(r"\[INFO\] \[([0-9.]+)\] \[fc\d+\.agent\]: all inputs matched: ready")
AGENT_SEEN_S = 30.0  # [s] on an idle machine: every agent has started and checked its readiness
RUN_S = 120.0  # [s] on an idle machine: the recorder started, the run to its end
WAIT_LOG_S = 6.0  # [s] an agent that waits logs what for every 5 s (WAIT_LOG_PERIOD_S)
POLL_S = 0.05


def _wait(predicate: object, timeout_s: float, what: str, procs: list[Process]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return
        dead = [p.name for p in procs if p.popen.poll() is not None]
        assert not dead, f"{dead} exited while waiting for {what}"
        time.sleep(POLL_S)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


@pytest.mark.parametrize("machine", ["idle"], indirect=True)
def test_recorder_started_late_misses_nothing_of_step_0(tmp_path: pathlib.Path, fresh_ros_env: dict[str, str],
                                                       machine: float) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    params = tmp_path / "scenario.yaml"
    subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--scenario", "lt", "--n", str(N), "--camera",
                    "projection", "--trajectory", "T1", "--set", f"steps={STEPS}", "--out", str(params)],
                   env=fresh_ros_env, check=True, timeout=60)
    ros = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
    procs: list[Process] = []
    try:
        procs.append(start_process("world", [sys.executable, "-m", "flycam_world.ros.node", *ros, "-p",
                                             "backend:=kinematic"], logs, fresh_ros_env))
        for i in range(1, N + 1):
            procs.append(start_process(f"fc{i}", [sys.executable, "-m", "flycam_agent.ros.node", *ros, "-r",
                                                  f"__ns:=/fc{i}"], logs, fresh_ros_env))

        def agent_log(i: int) -> str:
            return (logs / f"fc{i}.log").read_text()

        # every agent is up and has had its inputs a while: ready already (the bug), or waiting for the recorder
        _wait(lambda: all("all inputs matched: ready" in agent_log(i) or "waiting for" in agent_log(i)
                          for i in range(1, N + 1)), scaled(AGENT_SEEN_S + WAIT_LOG_S, machine),
              "every agent to be ready or to say what it waits for", procs)
        recorder_started = time.time()
        procs.append(start_process("recorder", [sys.executable, "-m", "flycam_tools.recorder", "--out",
                                                str(tmp_path / "bag"), *ros], logs, fresh_ros_env))
        world = procs[0]
        try:
            code = world.popen.wait(timeout=scaled(RUN_S, machine))
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the run did not end: {(logs / 'world.log').read_text()[-2000:]}") from None
        assert code == 0, (logs / "world.log").read_text()[-2000:]
    finally:
        stop_processes(procs)
    texts = {p.stem: p.read_text() for p in logs.glob("*.log")}
    for i in range(1, N + 1):
        said = [float(m.group(1)) for m in READY_RE.finditer(texts[f"fc{i}"])]
        assert len(said) == 1, f"fc{i} said ready {len(said)} times"
        assert said[0] > recorder_started, (f"fc{i} said ready {recorder_started - said[0]:.2f} s before the recorder "
                                            f"started: its writers could not have matched it")
    assert f"run complete: {STEPS} steps" in texts["world"]
    assert "recording without them" not in texts["recorder"], texts["recorder"][-2000:]
    per_step: collections.Counter[int] = collections.Counter()
    for topic, _type, stamp, _msg in iter_messages(tmp_path / "bag", raw=True):
        if topic not in ("/flycam/step_ack", "/tf", "/tf_static", "/flycam/markers") and \
                not topic.endswith(("/camera/mounting", "/camera/camera_info")):
            per_step[stamp // NS_PER_STEP] += 1
    # 7 N + 2 per-step messages (the stabilised mount's per-step mounting not counted), every step, step 0 first
    assert per_step == {k: 7 * N + 2 for k in range(STEPS)}, {k: c for k, c in per_step.items() if c != 7 * N + 2}
    waited = [line for line in texts["fc1"].splitlines() if "waiting for" in line]
    print(f"recorder started late: fc1 waited ({waited[0].split(': ', 1)[1][:160] if waited else 'no wait logged'}); "
          f"step 0 holds {per_step[0]} messages, the bag {sum(per_step.values())} over {STEPS} steps")
