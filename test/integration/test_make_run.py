"""`make run`, as the README says, into a fresh output directory: exit 0, a summary, no process left.

``make run RUN_ARGS="--out DIR"`` runs the setup check and the default formation run (N = 6, LT,
lockstep, rendered, the pybullet world). Afterwards DIR/summary.json holds the judge's report, and
no process of the run remains: no process on the machine has the run's scenario file (which every
node of the run gets as ``--params-file DIR/scenario.yaml``) or DIR in its command line. While the
run is going the same scan must find its processes, so the scan is known to work.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import subprocess
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
MAKE_TIMEOUT_S = 300.0
POLL_S = 0.1
EXPECTED_STEPS = 200  # LT, the whole trajectory
EXPECTED_N = 6


def processes_mentioning(text: str) -> dict[int, str]:
    """PID -> command line of every process (other than this one) whose command line contains ``text``."""
    found = {}
    for entry in pathlib.Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # the process ended while we looked
            continue
        if text in cmdline:
            found[int(entry.name)] = cmdline.strip()
    return found


def test_make_run_into_a_fresh_directory(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    readme = (REPO_ROOT / "README.md").read_text()
    assert "make run" in readme and "RUN_ARGS ?=" in (REPO_ROOT / "Makefile").read_text()
    out = tmp_path / "make_run"
    scenario = str(out / "scenario.yaml")
    log = tmp_path / "make.log"
    with log.open("w") as log_stream:
        make = subprocess.Popen(["make", "run", f"RUN_ARGS=--out {out}"], cwd=REPO_ROOT, env=ros_env,
                                stdout=log_stream, stderr=subprocess.STDOUT)
        seen_running: dict[int, str] = {}
        deadline = time.monotonic() + MAKE_TIMEOUT_S
        while make.poll() is None and time.monotonic() < deadline:
            seen_running |= processes_mentioning(scenario)
            time.sleep(POLL_S)
        if make.poll() is None:
            make.kill()
            make.wait()
            pytest.fail(f"make run did not finish in {MAKE_TIMEOUT_S} s")
    output = log.read_text()
    assert make.returncode == 0, f"make run exited with {make.returncode}:\n{output[-3000:]}"
    nodes = [cmd for cmd in seen_running.values() if "--params-file" in cmd]
    # the scan works: it saw the world, the recorder and every agent while they ran
    assert len(nodes) >= EXPECTED_N + 2, f"the /proc scan saw only {nodes} while the run ran"

    summary = json.loads((out / "summary.json").read_text())
    assert isinstance(summary["view_ratio_mean"], float) and math.isfinite(summary["view_ratio_mean"])
    assert 0.0 <= summary["view_ratio_min"] <= summary["view_ratio_mean"] <= 1.0
    assert summary["steps"] == EXPECTED_STEPS and summary["n_cameras"] == EXPECTED_N
    assert (out / "bag" / "metadata.yaml").is_file()
    assert {p.name for p in (out / "logs").glob("*.log")} >= {"world.log", "recorder.log", "judge.log",
                                                             *(f"fc{i}.log" for i in range(1, EXPECTED_N + 1))}
    assert "view ratio" in output

    left = processes_mentioning(scenario) | processes_mentioning(str(out))
    assert not left, f"processes of the run are still alive: {left}"
    print(f"make run: view ratio mean {summary['view_ratio_mean']:.3f} min {summary['view_ratio_min']:.3f}; "
          f"the scan saw {len(nodes)} node processes while it ran, none after")
