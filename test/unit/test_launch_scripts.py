"""launch_scripts: options and output folders of run_formation.sh / run_agent.sh that fail before any
ROS process starts (so no DDS is needed), and the setup's progress display (stage.sh).

Full runs (progress lines, Ctrl-C, --overwrite of a real run, folders of the same second) are in
test/integration/test_first_contact.py.
"""

from __future__ import annotations

import os
import pty
import re
import subprocess
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
RUN_FORMATION = REPO_ROOT / "launch_scripts" / "run_formation.sh"
RUN_AGENT = REPO_ROOT / "launch_scripts" / "run_agent.sh"
RUN_PX4 = REPO_ROOT / "launch_scripts" / "run_px4.sh"
STAGE_SH = REPO_ROOT / "launch_scripts" / "stage.sh"
RUNS = REPO_ROOT / "runs"
TIMEOUT_S = 120


def run_script(script: Path, *args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "TMPDIR": str(tmp)}  # so that a temporary file left behind would be seen
    return subprocess.run([str(script), *args], capture_output=True, text=True, timeout=TIMEOUT_S, env=env,
                          check=False)


def runs_listing() -> set[str]:
    return {p.name for p in RUNS.iterdir()} if RUNS.is_dir() else set()


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (["--set", "alpah=0.1"], "run_formation: error: --set alpah=0.1: unknown scenario key 'alpah'"),
        (["--n=2"], "run_formation: error: --n 2: scenario value n_cameras=2 must be >= 3"),
        (["--set=alpah=0.1"], "run_formation: error: --set alpah=0.1: unknown scenario key 'alpah'"),
        (["--camera", "render"], "run_formation: error: argument --camera: invalid choice: 'render'"),
        (["--bogus"], "run_formation: error: unknown option --bogus"),
        (["--live-port", "web"], "run_formation: error: --live-port must be a port number (0..65535), got web"),
        (["--live-port=70000"], "run_formation: error: --live-port must be a port number (0..65535), got 70000"),
    ],
)
def test_bad_options_are_one_line_and_leave_nothing_behind(tmp_path: Path, args: list[str], error: str) -> None:
    before = runs_listing()
    result = run_script(RUN_FORMATION, *args, tmp=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(error), result.stderr
    assert "flycam-scenario" not in result.stderr and "usage" not in result.stderr.lower()
    assert runs_listing() == before  # the default --out: no runs/<date-time>/logs/scenario.log left
    assert list(tmp_path.iterdir()) == []  # nor a temporary scenario file


def test_non_empty_out_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    result = run_script(RUN_FORMATION, "--out", str(out), "--set", "steps=5", tmp=tmp_path)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [f"run_formation: error: --out {out} is not empty: choose another --out, "
                                          "or pass --overwrite to replace the run in it"]
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    result = run_script(RUN_FORMATION, f"--out={a_file}", tmp=tmp_path)
    assert result.returncode == 2 and "exists and is not a directory" in result.stderr


def test_run_agent_takes_both_option_forms(tmp_path: Path) -> None:
    result = run_script(RUN_AGENT, "--id=1", "--set=alpah=0.1", tmp=tmp_path)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        "run_agent: error: --set alpah=0.1: unknown scenario key 'alpah' (did you mean 'alpha'?)"]
    result = run_script(RUN_AGENT, "--id=x", tmp=tmp_path)
    assert result.returncode == 2 and "--id must be a drone id" in result.stderr


def _stage(command: str, tmp: Path) -> str:
    return (f'source "{STAGE_SH}"; STAGE_POLL_S=0.05; STAGE_LOG_EVERY_S=1; '
            f'run_stage "testing" "{tmp}/stage.log" bash -c "{command}"; echo "status $?"')


SLOW_COMMAND = "echo step one; sleep 1.3; echo step two; sleep 1.3"


def test_setup_stage_in_a_log_is_plain_lines(tmp_path: Path) -> None:
    out = subprocess.run(["bash", "-c", _stage(SLOW_COMMAND, tmp_path)], capture_output=True, text=True,
                         timeout=TIMEOUT_S, check=True).stdout
    lines = out.splitlines()
    assert "\r" not in out
    assert lines[0] == "flycam setup: testing ..."
    # bash's SECONDS ticks on whole seconds from the shell's start, so which tick shows which line
    # depends on the phase; every tick shows the log's last line, and the lines come in order
    shown = [line.rsplit(", ", 1)[-1] for line in lines if re.match(r"flycam setup: testing: \d+ s, ", line)]
    assert "step one" in shown and "step two" in shown, lines
    assert shown.index("step one") < len(shown) - 1 - shown[::-1].index("step two")
    assert lines[-2].startswith("flycam setup: testing: done in ") and lines[-1] == "status 0"
    assert (tmp_path / "stage.log").read_text() == "step one\nstep two\n"
    failed = subprocess.run(["bash", "-c", _stage("echo broken; exit 3", tmp_path)], capture_output=True, text=True,
                            timeout=TIMEOUT_S, check=True).stdout
    assert failed.splitlines()[-1] == "status 3" and "done" not in failed


def test_setup_stage_on_a_terminal_is_one_line_updated_in_place(tmp_path: Path) -> None:
    pid, fd = pty.fork()
    if pid == 0:  # the child: bash on a pseudo-terminal
        os.execvp("bash", ["bash", "-c", _stage(SLOW_COMMAND, tmp_path)])
    chunks = []
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    os.waitpid(pid, 0)
    out = b"".join(chunks).decode().replace("\r\n", "\n")  # the terminal's own line ends
    updates = out.split("\r")
    assert len(updates) > 10  # rewritten many times
    assert any("[1 s] testing: step one" in u for u in updates)
    assert any("[2 s] testing: step two" in u for u in updates)
    assert "flycam setup: testing: done in " in updates[-2] + updates[-1]
    assert out.count("\n") == 2  # the done line and "status 0": nothing else scrolls


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (["--lockstep"], "run_px4: error: PX4 SITL runs in real time: a PX4 run is always free-running"),
        (["--land-timeout", "soon"], "run_px4: error: --land-timeout must be whole seconds, got soon"),
        (["--render-workers", "-1"], "run_px4: error: --render-workers must be a whole number >= 0, got -1"),
        (["--geofence", "far"], "run_px4: error: --geofence must be a number of metres, got far"),
        (["--n=2"], "run_px4: error: --n 2: scenario value n_cameras=2 must be >= 3"),
        (["--bogus"], "run_px4: error: unknown option --bogus"),
    ],
)
def test_run_px4_bad_options_are_one_line_before_anything_starts(tmp_path: Path, args: list[str],
                                                                  error: str) -> None:
    before = runs_listing()
    result = run_script(RUN_PX4, *args, tmp=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(error), result.stderr
    assert runs_listing() == before and list(tmp_path.iterdir()) == []


def test_run_px4_without_px4_says_what_is_missing(tmp_path: Path) -> None:
    env = {**os.environ, "TMPDIR": str(tmp_path), "FLYCAM_PX4_BUILD": str(tmp_path / "no-px4"),
           "FLYCAM_XRCE_AGENT": str(tmp_path / "no-agent"), "FLYCAM_PX4_MSGS": str(tmp_path / "no-msgs")}
    before = runs_listing()
    result = subprocess.run([str(RUN_PX4), "--trajectory", "ST"], capture_output=True, text=True, timeout=TIMEOUT_S,
                            env=env, check=False)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("run_px4: error: PX4 is not installed: PX4 SITL build (no "), lines
    assert "Micro XRCE-DDS Agent" in lines[0] and "px4_msgs" in lines[0]
    assert runs_listing() == before and list(tmp_path.iterdir()) == []
    check = subprocess.run([str(REPO_ROOT / "launch_scripts" / "check_px4.sh")], capture_output=True, text=True,
                           timeout=TIMEOUT_S, env=env, check=False)
    assert check.returncode == 2 and check.stdout.count("MISSING") == 3, check.stdout
