"""CPU per role of a multi-process run (flycam_tools.proc_cpu): /proc readings and the per-role sums."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flycam_tools.proc_cpu import main, process_cpu_seconds, role_costs


def test_role_costs_sum_each_role_over_the_window() -> None:
    start = {"time": 10.0, "cpu": {"px4/px4_1": 1.0, "px4/px4_2": 2.0, "agent/fc1": 0.5, "scene/scene": 3.0}}
    end = {"time": 20.0, "cpu": {"px4/px4_1": 3.0, "px4/px4_2": 5.0, "agent/fc1": 1.5, "scene/scene": 3.0}}
    costs = {c.role: c for c in role_costs(start, end, steps=250)}
    assert list(costs) == ["px4", "agent", "scene"]
    assert costs["px4"].processes == 2 and costs["px4"].cpu_seconds == pytest.approx(5.0)
    assert costs["px4"].core_share == pytest.approx(0.5)
    assert costs["px4"].ms_per_step == pytest.approx(20.0) and costs["px4"].ms_per_step_each == pytest.approx(10.0)
    assert costs["agent"].core_share == pytest.approx(0.1) and costs["scene"].cpu_seconds == 0.0


def test_a_process_counts_with_its_children() -> None:
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.6: pass\ntime.sleep(30)\n"
    parent = subprocess.Popen([sys.executable, "-c",
                               f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {burn!r}]); "
                               "time.sleep(30)"])
    try:
        deadline = time.monotonic() + 20.0
        while process_cpu_seconds(parent.pid) < 0.6 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert process_cpu_seconds(parent.pid) >= 0.6  # the child's burn, counted for the parent
    finally:
        for child in Path(f"/proc/{parent.pid}/task/{parent.pid}/children").read_text().split():
            os.kill(int(child), 9)
        parent.kill()
        parent.wait()
    assert process_cpu_seconds(parent.pid) == 0.0  # gone


def test_the_cli_samples_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    start, end, out = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "cpu.json"
    assert main(["sample", "--out", str(start), f"tester/me={os.getpid()}"]) == 0
    t = time.process_time()
    while time.process_time() - t < 0.2:
        pass
    assert main(["sample", "--out", str(end), f"tester/me={os.getpid()}"]) == 0
    assert main(["report", "--start", str(start), "--end", str(end), "--steps", "10", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tester" in text and "% of a core" in text
    assert json.loads(out.read_text())["roles"][0]["cpu_seconds"] >= 0.15
    with pytest.raises(SystemExit):
        main(["sample", "--out", str(start), "no-pid-here"])
    assert main(["report", "--start", str(tmp_path / "missing.json"), "--end", str(end), "--steps", "1"]) == 2
