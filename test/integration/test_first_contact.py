"""First contact (issue 13), on real distributed runs through launch_scripts/run_formation.sh:

- ``--name=value`` options, the progress lines of a run in a log (not a terminal), the recorder's
  closing line (what its count counts; nothing about rosout), the bag marked ``complete``;
- ``--out`` of an earlier run refused, then replaced with ``--overwrite``;
- Ctrl-C during the run: exit 130, the bag marked ``stopped at step k of K``, and the judge says so;
- Ctrl-C during the judge stage: one line, no judge/ folder, no summary.json;
- two runs in the same second get two folders.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import time

import pytest

from flycam_tools.bag import read_run

from .runs import REPO_ROOT, RUN_FORMATION, run_formation

pytestmark = [pytest.mark.ros]

FAST = ["--camera=projection", "--n=4"]  # projection mode: ~30 steps/s here
TIMEOUT_S = 300.0
POLL_S = 0.05
STOP_TIMEOUT_S = 60.0


def _bag_status(bag: pathlib.Path) -> str | None:
    return read_run(bag).run_status


def test_a_run_in_a_log_shows_progress_and_says_what_it_counted(tmp_path: pathlib.Path,
                                                                ros_env: dict[str, str]) -> None:
    out = tmp_path / "run"
    result = run_formation(out, [*FAST, "--set=steps=40"], env=ros_env)
    progress = [line for line in result.stdout.splitlines() if line.startswith("run_formation: step ")]
    assert "\r" not in result.stdout  # not a terminal: plain lines
    assert 3 <= len(progress) <= 11, progress
    assert progress[-1].startswith("run_formation: step 40/40 (100%)")
    assert re.search(r"\d+\.\d steps/s  view ratio \d\.\d\d", progress[-1]), progress[-1]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_cameras"] == 4 and summary["steps"] == 40 and summary["run_status"] == "complete"
    assert _bag_status(out / "bag") == "complete"
    log = (out / "logs" / "recorder.log").read_text()
    assert "Failed to publish log message to rosout" not in log
    closing = [line for line in log.splitlines() if "bag closed" in line][-1]
    match = re.search(r"bag closed \(complete\): (\d+) messages received from the run's topics, plus what the "
                      r"recorder wrote itself: (\d+) step acks and (\d+) of the 3D scene \(/tf, /tf_static, "
                      r"/flycam/markers\) = (\d+) messages in the bag", closing)
    assert match, closing
    received, acks, scene, in_bag = (int(g) for g in match.groups())
    counts = read_run(out / "bag").message_counts
    assert in_bag == sum(counts.values())
    assert acks == counts["/flycam/step_ack"] == 40
    assert scene == counts["/tf"] + counts["/tf_static"] + counts["/flycam/markers"] == 40 + 1 + 40
    # 7 N + 2 per step, the camera mounting per step for the default (stabilised) mount, the camera infos once
    assert received == 40 * (8 * 4 + 2) + 4
    assert received + acks + scene == in_bag
    assert "what these are" in result.stdout  # the judge explains its numbers


def test_out_of_an_earlier_run_is_refused_then_replaced_with_overwrite(tmp_path: pathlib.Path,
                                                                        ros_env: dict[str, str]) -> None:
    out = tmp_path / "run"
    run_formation(out, [*FAST, "--set=steps=6"], env=ros_env)
    first = (out / "bag" / "metadata.yaml").read_text()
    again = subprocess.run(["bash", str(RUN_FORMATION), "--out", str(out), *FAST, "--set=steps=8"],
                           capture_output=True, text=True, timeout=TIMEOUT_S, env=ros_env, check=False)
    assert again.returncode == 2 and len(again.stderr.splitlines()) == 1 and "--overwrite" in again.stderr
    assert (out / "bag" / "metadata.yaml").read_text() == first
    run_formation(out, [*FAST, "--set=steps=8", "--overwrite"], env=ros_env)
    assert json.loads((out / "summary.json").read_text())["steps"] == 8
    assert read_run(out / "bag").ground_truth.n_steps == 8  # type: ignore[union-attr]


def _processes_with(text: str) -> list[int]:
    found = []
    for entry in pathlib.Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def _start(out: pathlib.Path, args: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    """run_formation.sh in a process group of its own, as a terminal's Ctrl-C would reach it."""
    return subprocess.Popen(["bash", str(RUN_FORMATION), "--out", str(out), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def _wait_for(condition: object, proc: subprocess.Popen[str], what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not condition() and proc.poll() is None:  # type: ignore[operator]
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(POLL_S)
    assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()}"


def test_ctrl_c_during_the_run_marks_the_bag(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / "run"
    # T1, 1000 steps: long enough that the run is still going when the signal comes, even on a fast machine
    proc = _start(out, [*FAST, "--trajectory=T1", "--set=steps=1000"], ros_env)
    progress = out / "logs" / "progress.json"

    def twenty_steps_done() -> bool:
        try:
            return int(json.loads(progress.read_text())["step"]) >= 20
        except (OSError, ValueError, KeyError):
            return False

    _wait_for(twenty_steps_done, proc, "step 20")
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=STOP_TIMEOUT_S)
    assert proc.returncode == 130, stderr
    status = _bag_status(out / "bag")
    assert status is not None
    match = re.fullmatch(r"stopped at step (\d+) of 1000", status)
    assert match and 20 <= int(match.group(1)) < 1000, status
    assert f"the bag {out / 'bag'} is marked '{status}'" in stderr
    assert not (out / "summary.json").exists()
    judged = subprocess.run(["bash", "-c", f'source "{REPO_ROOT}/launch_scripts/env.sh" && flycam-judge '
                             f'"{out / "bag"}" --no-figures'], capture_output=True, text=True, timeout=TIMEOUT_S,
                            env=ros_env, check=False)
    assert judged.returncode == 0, judged.stderr
    assert judged.stdout.splitlines()[0].startswith(f"run {status}")
    report = json.loads((out / "bag_judge" / "report.json").read_text())
    # steps 0..k-1 are complete; the bag also keeps what had arrived of step k (nothing recorded is
    # lost), so the judge may measure k or k + 1 steps of ground truth
    assert report["run_status"] == status and report["steps"] in (int(match.group(1)), int(match.group(1)) + 1)


def test_ctrl_c_during_the_judge_stage_is_one_line_and_writes_nothing(tmp_path: pathlib.Path,
                                                                     ros_env: dict[str, str]) -> None:
    out = tmp_path / "run"
    proc = _start(out, [*FAST, "--set=steps=30"], ros_env)
    _wait_for(lambda: bool(_processes_with(f"flycam_tools.entry judge {out}/bag")), proc, "the judge")
    time.sleep(0.5)  # in the middle of its imports or of its work
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=STOP_TIMEOUT_S)
    assert proc.returncode == 130
    assert len(stderr.splitlines()) == 1 and stderr.startswith("flycam-judge: interrupted; nothing written"), stderr
    assert sorted(p.name for p in out.iterdir()) == ["bag", "logs", "scenario.yaml"]
    assert _bag_status(out / "bag") == "complete"


def test_two_runs_in_the_same_second_get_two_folders(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    """With the clock stopped at one second (a ``date`` that always answers the same), two runs with the
    default --out land in runs/<that second> and runs/<that second>-2."""
    stamp = "19990101-000000"
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "date").write_text(f"#!/bin/sh\necho {stamp}\n")
    (shim / "date").chmod(0o755)
    env = {**ros_env, "PATH": f"{shim}:{ros_env['PATH']}"}
    folders = [REPO_ROOT / "runs" / stamp, REPO_ROOT / "runs" / f"{stamp}-2"]
    assert not any(f.exists() for f in folders), "left over from an earlier test run"
    try:
        for _ in folders:
            result = subprocess.run(["bash", str(RUN_FORMATION), *FAST, "--set=steps=3"], capture_output=True,
                                    text=True, timeout=TIMEOUT_S, env=env, check=False)
            assert result.returncode == 0, result.stderr
        for folder in folders:
            assert json.loads((folder / "summary.json").read_text())["steps"] == 3
    finally:
        for folder in folders:
            subprocess.run(["rm", "-rf", str(folder)], check=False)
