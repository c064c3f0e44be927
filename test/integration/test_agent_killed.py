"""A flying camera killed mid-run (SIGKILL): the world waits at most step_timeout once, then flies
without it (that drone keeps its last goal); its neighbours go on with the neighbour they still
hear; the recorder records without it; the run ends normally and the judge reports the ratio.
The agent, restarted with run_agent.sh, rejoins: its goals are back in the bag, in every run (user data goes
over UDP on loopback, launch_scripts/fastdds_profile.xml; on Fast DDS shared memory a restarted process could
be matched and never fed). One run is on an idle machine, one under a CPU hog (one busy loop per core);
the wall-clock limits scale with the measured slowdown. benchmarks/loop_agent_killed.py runs it many times.
"""

from __future__ import annotations

import collections
import json
import os
import pathlib
import signal
import subprocess
import time

import pytest

from flycam_tools.bag import iter_messages

from .load import scaled
from .runs import REPO_ROOT, RUN_FORMATION

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N = 6
VICTIM = 3
STEPS = 400
TIMEOUT_S = 240.0


def _pids_of(*needles: str) -> list[int]:
    found = []
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if all(needle in cmdline for needle in needles) and "bash" not in cmdline.split()[0]:
            found.append(int(proc.name))
    return found


def _wait_for(predicate: object, timeout_s: float, what: str, script: subprocess.Popen[str] | None = None) -> None:
    """Poll ``predicate`` until true; AssertionError after ``timeout_s`` [s], or at once when ``script`` has exited."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return
        if script is not None and script.poll() is not None:
            raise AssertionError(f"the launch script exited ({script.returncode}) while waiting for {what}")
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.parametrize(("world", "machine"), [("pybullet", "idle"), ("kinematic", "hog")], indirect=["machine"])
def test_killed_agent_is_tolerated_and_rejoins(tmp_path: pathlib.Path, fresh_ros_env: dict[str, str],
                                               world: str, machine: float) -> None:
    ros_env = fresh_ros_env
    out = tmp_path / "run"
    script = subprocess.Popen(
        ["bash", str(RUN_FORMATION), "--out", str(out), "--world", world, "--scenario", "lt", "--n", str(N),
         "--camera", "projection",
         "--trajectory", "T1", "--heading", "hold", "--set", f"steps={STEPS}", "--set", "step_timeout=2.0"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    restarted: subprocess.Popen[str] | None = None
    try:
        bag_grown = lambda: any(p.stat().st_size > 150_000 for p in (out / "bag").glob("*.mcap"))  # noqa: E731
        _wait_for(lambda: (out / "bag").is_dir() and bag_grown(), scaled(120, machine), "the run to get going",
                  script)
        victims = _pids_of("flycam_agent.ros.node", f"__ns:=/fc{VICTIM}", str(out))
        assert len(victims) == 1, victims
        os.kill(victims[0], signal.SIGKILL)
        world_log = out / "logs" / "world.log"
        _wait_for(lambda: f"no goal from drones [{VICTIM}]" in world_log.read_text(), scaled(60, machine),
                  "the world's timeout", script)
        restarted = subprocess.Popen(
            ["bash", str(REPO_ROOT / "launch_scripts" / "run_agent.sh"), "--id", str(VICTIM),
             "--scenario", str(out / "scenario.yaml"), "--log", str(tmp_path / "restarted.log")],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        stdout, stderr = script.communicate(timeout=scaled(TIMEOUT_S, machine))
        assert script.returncode == 0, stdout + stderr
    finally:
        for proc in (script, restarted):
            if proc is not None and proc.poll() is None:
                # SIGTERM, not SIGINT: a bash started from a background job ignores SIGINT and cannot trap it,
                # so its agent would outlive it and sit on the next test's domain (seen: "duplicate agent ids")
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    assert "run complete" in logs["world"]
    neighbours = [f"fc{VICTIM - 1}", f"fc{VICTIM + 1}"]
    for name in neighbours:
        assert f"drones [{VICTIM}]" in logs[name] and "going on without them" in logs[name], logs[name][-2000:]
    assert "recording without them" in logs["recorder"]
    goals: dict[int, set[int]] = collections.defaultdict(set)
    for topic, _type, _stamp, msg in iter_messages(out / "bag", topics=[f"/fc{i}/goal" for i in range(1, N + 1)]):
        goals[int(topic.split("/")[1][2:])].add(int(msg.step))
    steps_seen = set(range(STEPS))
    for i in range(1, N + 1):
        if i != VICTIM:
            assert goals[i] == steps_seen, f"drone {i} missed goals"
    gap = sorted(steps_seen - goals[VICTIM])
    assert gap, "the victim never went silent"
    restarted_log = (tmp_path / "restarted.log").read_text()
    assert max(goals[VICTIM]) > gap[-1], f"the restarted agent did not rejoin:\n{restarted_log[-3000:]}"
    assert "joined the run at step" in restarted_log
    summary = json.loads((out / "summary.json").read_text())
    print(f"{world}, slowdown {machine:.2f}: killed fc{VICTIM}: silent for {len(gap)} steps ({gap[0]}..{gap[-1]}), "
          f"rejoined at step "
          f"{min(s for s in goals[VICTIM] if s > gap[0])}; view ratio mean {summary['view_ratio_mean']:.3f} "
          f"min {summary['view_ratio_min']:.3f} over {summary['steps']} steps")
    assert summary["steps"] == STEPS


@pytest.mark.parametrize("world", ["pybullet", "kinematic"])
def test_duplicate_agent_id_refuses_to_start(tmp_path: pathlib.Path, fresh_ros_env: dict[str, str],
                                             world: str) -> None:
    ros_env = fresh_ros_env
    """A second process claiming drone 2 (already on the domain when the run starts): the world refuses."""
    scenario = tmp_path / "rogue.yaml"
    subprocess.run(["bash", "-c", f'source "{REPO_ROOT}/launch_scripts/env.sh" && python -m flycam_tools.cli '
                    f'--scenario lt --camera projection --out "{scenario}"'], env=ros_env, check=True, timeout=60)
    rogue = subprocess.Popen(
        ["bash", str(REPO_ROOT / "launch_scripts" / "run_agent.sh"), "--id", "2", "--scenario", str(scenario),
         "--log", str(tmp_path / "rogue.log")], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        rogue_log = tmp_path / "rogue.log"
        _wait_for(lambda: rogue_log.is_file() and "flying camera 2" in rogue_log.read_text(), 60, "the rogue agent")
        out = tmp_path / "run"
        result = subprocess.run(["bash", str(RUN_FORMATION), "--out", str(out), "--world", world, "--camera",
                                 "projection"],
                                env=ros_env, capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
        assert result.returncode == 1, result.stdout + result.stderr
        assert "duplicate agent ids [2]" in (out / "logs" / "world.log").read_text()
        assert "Traceback" not in result.stderr
    finally:
        rogue.send_signal(signal.SIGINT)
        try:
            rogue.wait(timeout=20)
        except subprocess.TimeoutExpired:
            rogue.kill()
            rogue.wait()
