"""flycam-sweep: grid expansion, the result cache, resuming, the table."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from flycam_tools.sweep import SweepError, cache_key, load_sweep

TINY = """
name: tiny
scenario: lt
set: {camera_mode: projection, steps: 15}
grid:
  n_cameras: [3, 4]
  seed: [0, 1]
"""


def _sweep(tmp_path: pathlib.Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flycam_tools.sweep", str(tmp_path / "tiny.yaml"), "--cache", str(tmp_path / "cache"),
         "--out", str(tmp_path / "tiny.csv"), "--jobs", "2", *extra],
        env={k: v for k, v in os.environ.items() if k != "FLYCAM_SCHEDULER"},
        capture_output=True, text=True, timeout=300, check=False,
    )


def test_grid_and_keys(tmp_path: pathlib.Path) -> None:
    (tmp_path / "tiny.yaml").write_text(TINY)
    sweep = load_sweep(tmp_path / "tiny.yaml")
    assert [values for values, _ in sweep.runs] == [
        {"n_cameras": 3, "seed": 0}, {"n_cameras": 3, "seed": 1}, {"n_cameras": 4, "seed": 0},
        {"n_cameras": 4, "seed": 1}]
    keys = {cache_key(scenario) for _, scenario in sweep.runs}
    assert len(keys) == 4
    assert all(scenario.steps == 15 and scenario.camera_mode == "projection" for _, scenario in sweep.runs)


def test_a_list_of_grids_is_their_union_and_fills_missing_axes(tmp_path: pathlib.Path) -> None:
    (tmp_path / "blocks.yaml").write_text("""
name: blocks
scenario: lt
set: {camera_mode: projection, steps: 15}
grid:
  - {n_cameras: [3, 4]}
  - {trajectory: [ST], seed: [2]}
""")
    sweep = load_sweep(tmp_path / "blocks.yaml")
    assert sweep.axes == ("n_cameras", "trajectory", "seed")
    assert [values for values, _ in sweep.runs] == [
        {"n_cameras": 3, "trajectory": "LT", "seed": 0}, {"n_cameras": 4, "trajectory": "LT", "seed": 0},
        {"n_cameras": 6, "trajectory": "ST", "seed": 2}]
    assert [s.trajectory for _, s in sweep.runs] == ["LT", "LT", "ST"]
    (tmp_path / "bad.yaml").write_text("grid: [{n_cameras: [3]}, {}]\n")
    with pytest.raises(SweepError, match="list of such maps"):
        load_sweep(tmp_path / "bad.yaml")


def test_the_shipped_robust_sweeps_load() -> None:
    for name in ("robust_vs_paper", "robust_loss", "robust_rendered"):
        sweep = load_sweep(name)
        assert sweep.runs and all(s.tracking in ("paper", "robust") for _, s in sweep.runs)
    pairs = load_sweep("robust_vs_paper").runs
    assert sum(s.tracking == "robust" for _, s in pairs) == sum(s.tracking == "paper" for _, s in pairs)


def test_cache_resume_and_no_rerun(tmp_path: pathlib.Path) -> None:
    (tmp_path / "tiny.yaml").write_text(TINY)
    first = _sweep(tmp_path)
    assert first.returncode == 0, first.stderr
    assert "4 runs, 0 cached, 4 to run" in first.stderr
    results = sorted((tmp_path / "cache").glob("*.json"))
    assert len(results) == 4
    stamps = {p: p.stat().st_mtime_ns for p in results}
    # a finished sweep does no simulation
    again = _sweep(tmp_path)
    assert "4 runs, 4 cached, 0 to run" in again.stderr
    assert {p: p.stat().st_mtime_ns for p in results} == stamps
    # an interrupted sweep (one result missing, one half-written) runs only what is missing
    results[0].unlink()
    (tmp_path / "cache" / (results[1].name + ".123.partial")).write_text("{")
    resumed = _sweep(tmp_path)
    assert "4 runs, 3 cached, 1 to run" in resumed.stderr
    assert results[0].is_file()
    assert results[1].stat().st_mtime_ns == stamps[results[1]]
    with (tmp_path / "tiny.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["n_cameras"], r["seed"]) for r in rows] == [("3", "0"), ("3", "1"), ("4", "0"), ("4", "1")]
    assert all(r["steps"] == "15" and 0.0 <= float(r["view_ratio_mean"]) <= 1.0 for r in rows)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("grid: {alpah: [1]}\n", "unknown scenario key 'alpah'"),
        ("grid: {alpha: []}\n", "non-empty lists"),
        ("grid: {alpha: [0.1]}\nextra: 1\n", "unknown sweep keys"),
        ("grid: {n_cameras: [2]}\n", "n_cameras=2 must be >= 3"),
    ],
)
def test_bad_sweep_files(tmp_path: pathlib.Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SweepError, match=message):
        load_sweep(path)


FAILING = """
name: tiny
scenario: lt
set: {camera_mode: projection, steps: 15, n_cameras: 3}
grid:
  trajectory: [LT, no_such_trajectory.csv, ST]
"""


def test_a_run_that_raises_is_recorded_not_cached_and_the_sweep_goes_on(tmp_path: pathlib.Path) -> None:
    (tmp_path / "tiny.yaml").write_text(FAILING)
    first = _sweep(tmp_path)
    assert first.returncode == 1, first.stderr
    assert "1 of 3 runs failed" in first.stderr and "Traceback" not in first.stderr
    with (tmp_path / "tiny.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["trajectory"] for r in rows] == ["LT", "no_such_trajectory.csv", "ST"]
    assert rows[0]["error"] == rows[2]["error"] == ""
    assert float(rows[0]["view_ratio_mean"]) > 0 and float(rows[2]["view_ratio_mean"]) > 0
    assert rows[1]["view_ratio_mean"] == "" and "no_such_trajectory.csv: does not exist" in rows[1]["error"]
    assert len(list((tmp_path / "cache").glob("*.json"))) == 2
    again = _sweep(tmp_path)  # the failed run is tried again, the others are cached
    assert "3 runs, 2 cached, 1 to run" in again.stderr


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--scheduler", "localhost"), "scheduler address 'localhost' is not tcp://HOST:PORT"),
        (("--scheduler", "tcp://127.0.0.1:99999"), "is not tcp://HOST:PORT"),
        (("--scheduler", "tcp://127.0.0.1:8786", "--jobs", "2"), "--jobs is for runs on this machine"),
        (("--local", "ray"), "argument --local: invalid choice"),
    ],
)
def test_bad_cluster_options_are_one_line(tmp_path: pathlib.Path, options: tuple[str, ...], message: str) -> None:
    (tmp_path / "tiny.yaml").write_text(TINY)
    args = [sys.executable, "-m", "flycam_tools.sweep", str(tmp_path / "tiny.yaml"), "--cache",
            str(tmp_path / "cache"), *options]
    result = subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert len(result.stderr.splitlines()) == 1 and message in result.stderr, result.stderr
    assert not (tmp_path / "cache").exists()


MANY = """
name: many
scenario: lt
set: {camera_mode: projection, steps: 60}
grid:
  n_cameras: [3, 4, 5, 6, 7, 8]
  alpha: [0.02, 0.05, 0.1, 0.2]
"""


@pytest.mark.parametrize("local", ["pool", "dask"])
def test_ctrl_c_keeps_the_cache_and_exits_130(tmp_path: pathlib.Path, local: str) -> None:
    (tmp_path / "many.yaml").write_text(MANY)
    cache = tmp_path / "cache"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flycam_tools.sweep", str(tmp_path / "many.yaml"), "--cache", str(cache),
         "--jobs", "2", "--local", local], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        env={k: v for k, v in os.environ.items() if k != "FLYCAM_SCHEDULER"})
    try:
        deadline = time.monotonic() + 120
        while not list(cache.glob("*.json")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends: the sweep and every process it started
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err.splitlines()[-1] == "flycam-sweep: interrupted; finished runs are cached", err
    stored = list(cache.glob("*.json"))
    assert 1 <= len(stored) < 24
    assert all(json.loads(path.read_text())["version"] for path in stored)  # whole results only
    assert not list(cache.glob("*.partial"))
    again = subprocess.run([sys.executable, "-m", "flycam_tools.sweep", str(tmp_path / "many.yaml"), "--cache",
                            str(cache), "--dry-run"], capture_output=True, text=True, timeout=60, check=False)
    assert again.stdout.count("cached ") == len(stored)
