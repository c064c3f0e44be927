"""flycam_px4's command line: the nodes' --help and their one line without px4_msgs; the SIH homes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flycam_px4 import cli
from flycam_px4.core.homes import project

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("entry", "prog"), [(cli.bridge, "flycam-px4-bridge"), (cli.scene, "flycam-px4-scene")])
def test_help_needs_no_px4(entry: object, prog: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert entry(["--help"]) == 0  # type: ignore[operator]
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {prog} --ros-args --params-file SCENARIO.yaml") and "docs/PX4.md" in out


def test_without_px4_msgs_the_nodes_say_so_in_one_line(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    real = cli.importlib.util.find_spec
    monkeypatch.setattr(cli.importlib.util, "find_spec", lambda name: None if name == "px4_msgs" else real(name))
    assert cli.bridge(["--ros-args"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["flycam-px4-bridge: error: px4_msgs is not importable: install PX4 and source "
                   "launch_scripts/px4_env.sh (make px4 says what is missing)"]


def test_homes_are_float32_lines_per_drone(tmp_path: Path) -> None:
    scenario = tmp_path / "s.yaml"
    subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--scenario", "lt", "--n", "4", "--out", str(scenario)],
                   check=True, timeout=60)
    done = subprocess.run([sys.executable, "-m", "flycam_px4.cli", "homes", "--scenario", str(scenario)],
                          capture_output=True, text=True, timeout=60, check=True)
    rows = [line.split() for line in done.stdout.splitlines()]
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4]
    for i, lat, lon in rows:
        assert float(np.float32(float(lat))) == float(lat) and float(np.float32(float(lon))) == float(lon)
        north, east = project(float(lat), float(lon))
        angle = 2 * np.pi * (int(i) - 1) / 4
        assert np.allclose((east, north), (15 * np.cos(angle), 15 * np.sin(angle)), atol=0.25)  # Eq. 11 xy
    bad = subprocess.run([sys.executable, "-m", "flycam_px4.cli", "homes", "--scenario", str(tmp_path / "no.yaml")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1 and "flycam-px4-homes: error:" in bad.stderr
