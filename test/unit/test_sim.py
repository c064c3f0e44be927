"""flycam-sim: outputs, determinism, one-line errors."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from flycam_agent.common.scenario import load_scenario
from flycam_tools import sim


def test_same_scenario_and_seed_give_identical_files(tmp_path: pathlib.Path) -> None:
    scenario = load_scenario("st", assignments=["steps=40", "noise_pn=0.05", "miss_pm=0.2", "seed=11",
                                                "camera_mode=rendered"])
    first = sim.run(scenario, tmp_path / "a")
    second = sim.run(scenario, tmp_path / "b")
    assert first == second
    for name in ("run.npz", "summary.json", "scenario.yaml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    other = sim.run(scenario.replace(seed=12), tmp_path / "c")
    a = np.load(tmp_path / "a" / "run.npz")
    c = np.load(tmp_path / "c" / "run.npz")
    # the seed drives the detection noise: another seed gives other detections
    assert not np.array_equal(a["detection_uv"], c["detection_uv"], equal_nan=True)
    assert other["steps"] == first["steps"] == 40


def test_summary_keys_and_arrays(tmp_path: pathlib.Path) -> None:
    summary = sim.run(load_scenario("lt", assignments=["steps=25", "camera_mode=projection", "n_cameras=8"]),
                      tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    for key in ("view_ratio_mean", "view_ratio_min", "steps", "n_cameras", "scenario"):
        assert key in summary
    assert summary["steps"] == 25 and summary["n_cameras"] == 8
    assert summary["scenario"]["n_cameras"] == 8
    arrays = np.load(tmp_path / "run.npz")
    assert arrays["goal_position"].shape == (25, 8, 3)
    assert arrays["detection_status"].shape == (25, 8)
    assert not list(tmp_path.glob("*.partial"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--trajectory", "XX"], "unknown trajectory 'XX'"),
        (["--n", "2"], "n_cameras=2 must be >= 3"),
        (["--set", "alpha=-1"], "alpha=-1.0 must be >= 0"),
        (["--set", "steps=999999"], "exceeds the 200 steps"),
        (["--scenario", "/no/such.yaml"], "cannot read scenario file"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path: pathlib.Path, args: list[str], message: str) -> None:
    result = subprocess.run([sys.executable, "-m", "flycam_tools.sim", *args, "--out", str(tmp_path / "o")],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert result.stderr.strip().count("\n") == 0 and "Traceback" not in result.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


def test_non_empty_out_is_refused_unless_overwrite(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    args = [sys.executable, "-m", "flycam_tools.sim", "--camera", "projection", "--set", "steps=5", "--out", str(out)]
    refused = subprocess.run(args, capture_output=True, text=True, timeout=120, check=False)
    assert refused.returncode == 2
    assert refused.stderr.splitlines() == [f"flycam-sim: error: --out {out}: directory is not empty; choose another "
                                           "--out DIR, or pass --overwrite to replace the results in it"]
    assert (out / "summary.json").read_text() == "{}"
    done = subprocess.run([*args, "--overwrite"], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["steps"] == 5
    assert sorted(p.name for p in out.iterdir()) == ["run.npz", "scenario.yaml", "summary.json"]


def test_help_has_no_markup() -> None:
    out = subprocess.run([sys.executable, "-m", "flycam_tools.sim", "--help"], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert "``" not in out and "flycam-sim: run one scenario in a single process" in " ".join(out.split())
