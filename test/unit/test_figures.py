"""flycam-figures on a synthetic sweep cache, its helpers, and the beyond-the-paper agent options."""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import numpy as np
import pytest

import flycam_tools
from flycam_agent.common.geometry import look_at_optical
from flycam_agent.common.scenario import Scenario
from flycam_agent.core.agent import AgentConfig, FlyingCamera
from flycam_agent.core.config import agent_config
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.extensions import (
    CENTRE_GAIN_M,
    DRIFT_GAIN_M,
    GAIN_GROWTH,
    GainSchedule,
    LostTargetMemory,
    blackout_active,
)
from flycam_agent.core.formation import ring_neighbours
from flycam_agent.core.noise import DetectionStatus
from flycam_tools import figures, metrics
from flycam_tools.sweep import cache_key, load_sweep, sweep_file

SHORT_STEPS = 40
LEVEL = (0.0, 0.0, 0.0, 1.0)
FAR_PX = 20.0  # m = 1 - exp(-400/100) ~ 0.98 >= DRIFT_GAIN_M
CENTRE_PX = 1.0  # m ~ 0.01 < CENTRE_GAIN_M


# ----------------------------------------------------------------------------- synthetic cache
def _fake_result(scenario: Scenario, rng: np.random.Generator) -> dict[str, Any]:
    steps = scenario.steps or SHORT_STEPS
    if scenario.blackout_steps:
        steps = max(steps, scenario.blackout_start + scenario.blackout_steps + 1)
    levels = np.arange(scenario.n_cameras + 1) / scenario.n_cameras
    ratio = rng.choice(levels, size=steps).tolist()
    series = {
        "step": list(range(steps)),
        "time": [k * 0.04 for k in range(steps)],
        "view_ratio": ratio,
        "detection_ratio": ratio,
        "formation_error": rng.random(steps).tolist(),
        "centre_distance": rng.random(steps).tolist(),
        "formation_speed": (scenario.start_speed + rng.random(steps)).tolist(),
        "target_speed": np.full(steps, 3.0).tolist(),
    }
    return {
        "view_ratio_mean": float(np.mean(ratio)), "view_ratio_min": float(np.min(ratio)), "steps": steps,
        "n_cameras": scenario.n_cameras, "detection_ratio_mean": float(np.mean(ratio)),
        "detection_ratio_min": float(np.min(ratio)), "formation_error_mean": 0.1, "formation_error_max": 0.2,
        "centre_distance_mean": 1.0, "centre_distance_max": 2.0, "formation_speed_mean": 2.5,
        "target_speed_mean": 3.0, "first_step_below_one": None, "series": series, "scenario": scenario.as_dict(),
    }


@pytest.fixture(scope="module")
def synthetic_cache(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """Every run of every sweep the figures read, with random short series (no simulation)."""
    cache = tmp_path_factory.mktemp("cache")
    rng = np.random.default_rng(7)
    names = {name for sweeps, _ in figures.FIGURES.values() for name in sweeps}
    for name in sorted(names):
        for _, scenario in load_sweep(sweep_file(name)).runs:
            path = cache / f"{cache_key(scenario)}.json"
            path.write_text(json.dumps(_fake_result(scenario, rng)), encoding="utf-8")
    return cache


def test_make_figures_writes_every_png_and_the_tables(synthetic_cache: pathlib.Path, tmp_path: pathlib.Path) -> None:
    paths = figures.make_figures(cache=synthetic_cache, out=tmp_path, run=False)
    assert paths == [tmp_path / p.name for p in paths]
    names = sorted(p.name for p in paths)
    assert names == sorted([
        "fig4_ratio_t1_t2.png", "fig5_alpha.png", "fig6_tau.png", "fig7_noise.png", "fig9_speed.png",
        "fig_beyond_heading.png", "fig_beyond_schedule.png", "fig_beyond_schedule_speed.png", "fig_beyond_lost.png",
        "fig_mount_heading.png", "fig_robust_vs_paper.png",
    ])
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000
    tables = (tmp_path / "tables.md").read_text(encoding="utf-8")
    for name in figures.FIGURES:
        assert f"## {name}" in tables
    # fig4 has one table row per run of its sweeps (8 projection, 4 rendered) below the header and rule
    fig4 = tables.split("## fig4")[1].split("## ")[0]
    assert sum(1 for line in fig4.splitlines() if line.startswith("| T")) == 12
    assert sum(1 for line in fig4.splitlines() if "| rendered |" in line) == 4
    # the mount x heading table: one row per run (4 trajectories x 3 mounts x 3 headings)
    mounts = tables.split("## mount_heading")[1].split("## ")[0]
    assert sum(1 for line in mounts.splitlines() if line.startswith(("| LT", "| ST", "| T1", "| T2"))) == 36
    # robust vs paper: one row per distinct robust case, each paired with its paper run (from any sweep)
    robust = [line for line in tables.split("## robust_vs_paper")[1].splitlines() if line.startswith("| ")][1:]
    cases = {(s.trajectory, s.n_cameras, s.steps, s.start_speed, s.noise_pn, s.miss_pm, s.share_loss, s.image_loss,
              s.camera_mode, s.seed)
             for name in ("robust_vs_paper", "robust_rendered", "robust_loss")
             for _, s in load_sweep(sweep_file(name)).runs if s.tracking == "robust"}
    assert len(robust) == len(cases)
    assert all(line.split(" | ")[2] != "-" for line in robust)  # the paper's mean is there for every case
    assert sum("held-out paths" in line for line in robust) == 14


def test_missing_runs_are_skipped_without_running(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = figures.make_figures(cache=tmp_path / "empty", out=tmp_path / "out", run=False, only=["fig5"])
    assert paths == []
    assert "fig5_alpha: none of its 64 runs is in" in capsys.readouterr().err
    assert not (tmp_path / "out" / "tables.md").exists()


def test_partial_sweeps_are_drawn_from_the_runs_there(
    synthetic_cache: pathlib.Path, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = tmp_path / "partial"
    cache.mkdir()
    kept = 0
    for _, scenario in load_sweep(sweep_file("fig7_noise")).runs + load_sweep(sweep_file("fig7_miss")).runs:
        if scenario.trajectory == "T1" and scenario.seed == 0:
            name = f"{cache_key(scenario)}.json"
            (cache / name).write_bytes((synthetic_cache / name).read_bytes())
            kept += 1
    paths = figures.make_figures(cache=cache, out=tmp_path / "out", run=False, only=["fig7"])
    assert [p.name for p in paths] == ["fig7_noise.png"]
    assert "drawn partially" in capsys.readouterr().err
    tables = (tmp_path / "out" / "tables.md").read_text(encoding="utf-8")
    assert sum(1 for line in tables.splitlines() if line.startswith("| T1")) == kept == 6
    assert "| T2" not in tables


def test_unknown_figure_is_an_error(tmp_path: pathlib.Path) -> None:
    with pytest.raises(figures.FlycamError, match="fig8"):
        figures.make_figures(cache=tmp_path, out=tmp_path, run=False, only=["fig8"])


def test_main_reports_wall_time(synthetic_cache: pathlib.Path, tmp_path: pathlib.Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    code = figures.main(["--cache", str(synthetic_cache), "--out", str(tmp_path), "--no-run", "--only", "fig4"])
    assert code == 0
    out = capsys.readouterr().out
    assert "fig4_ratio_t1_t2.png" in out and "wall time" in out
    assert (tmp_path / "fig4_ratio_t1_t2.png").is_file()
    assert figures.main(["--cache", str(synthetic_cache), "--out", str(tmp_path), "--no-run", "--only", "x"]) == 2


def test_result_index_matches_older_results_by_content(tmp_path: pathlib.Path) -> None:
    scenario = Scenario(trajectory="ST", n_cameras=8, camera_mode="projection")
    stored = scenario.as_dict()
    del stored["gain_schedule"]  # a result written before this field existed
    (tmp_path / "old.json").write_text(json.dumps({"scenario": stored, "version": flycam_tools.__version__}),
                                       encoding="utf-8")
    index = figures.ResultIndex(tmp_path)
    assert index.find(scenario) == tmp_path / "old.json"
    # a non-default value of the missing key must not match the old result
    assert index.find(scenario.replace(gain_schedule="drift")) is None
    # nor may a stored value that differs
    assert index.find(scenario.replace(n_cameras=6)) is None
    # nor a result of another flycam version (its models may differ: the camera mount before 0.2.0)
    (tmp_path / "old.json").write_text(json.dumps({"scenario": stored, "version": "0.1.0"}), encoding="utf-8")
    assert figures.ResultIndex(tmp_path).find(scenario) is None


# ----------------------------------------------------------------------------- helpers
def test_moving_mean_is_exact_inside_and_shorter_at_the_ends() -> None:
    out = figures.moving_mean([0.0, 0.0, 3.0, 0.0, 0.0], 3)
    np.testing.assert_allclose(out, [0.0, 1.0, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(figures.moving_mean([1.0, 2.0], 1), [1.0, 2.0])
    with pytest.raises(ValueError, match=r"window must be >= 1.*got 0"):
        figures.moving_mean([1.0], 0)


def test_lost_recovery_counts_steps_after_the_blackout() -> None:
    ratio = [1.0] * 10 + [0.5] * 8 + [1.0] * 40  # drops during the blackout 10..14, back at step 18
    rec = metrics.lost_recovery(ratio, start=10, steps=5)
    assert rec == {"before": 1.0, "min_after": 0.5, "recovery_steps": 3}
    assert metrics.lost_recovery([1.0] * 50, start=10, steps=5)["recovery_steps"] == 0
    assert metrics.lost_recovery([1.0] * 10 + [0.0] * 20, start=10, steps=5)["recovery_steps"] is None
    with pytest.raises(ValueError, match="outside the run"):
        metrics.lost_recovery([1.0] * 10, start=8, steps=5)


# ----------------------------------------------------------------------------- agent options
def test_gain_schedule_grows_after_drift_steps_and_shrinks_near_centre() -> None:
    schedule = GainSchedule(alpha=0.05, alpha_max=0.1, drift_steps=3)
    far = 1.0 - math.exp(-0.5 * FAR_PX**2 / 50.0)
    assert far >= DRIFT_GAIN_M
    gains = [schedule.update(True, far, far) for _ in range(3)]
    assert gains[:2] == [0.05, 0.05] and gains[2] == pytest.approx(0.05 * GAIN_GROWTH)
    for _ in range(100):
        gain = schedule.update(True, -far, far)
    assert gain == 0.1 and schedule.drifting
    assert schedule.update(False, 0.0, 0.0) == 0.1 and not schedule.drifting  # loss: count restarts, gain kept
    near = 1.0 - math.exp(-0.5 * CENTRE_PX**2 / 50.0)
    assert near < CENTRE_GAIN_M
    assert schedule.update(True, near, near) == pytest.approx(0.1 / GAIN_GROWTH)
    for _ in range(100):
        gain = schedule.update(True, near, -near)
    assert gain == 0.05


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"alpha": 0.05, "alpha_max": 0.01, "drift_steps": 3}, r"alpha_max.*0\.01"),
    ({"alpha": -1.0, "alpha_max": 0.1, "drift_steps": 3}, r"alpha.*-1\.0"),
    ({"alpha": 0.05, "alpha_max": 0.1, "drift_steps": 0}, r"drift_steps.*0"),
])
def test_gain_schedule_rejects_bad_values(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GainSchedule(**kwargs)


def test_lost_memory_pushes_the_last_direction_for_max_steps() -> None:
    memory = LostTargetMemory(max_steps=2)
    np.testing.assert_array_equal(memory.push(), np.zeros(3))  # never seen: nothing to push
    memory.seen(np.array([0.3, -0.4, 0.0]))
    memory.seen(np.zeros(3))  # a centred detection keeps the last non-zero direction
    np.testing.assert_array_equal(memory.push(), [0.3, -0.4, 0.0])
    np.testing.assert_array_equal(memory.push(), [0.3, -0.4, 0.0])
    np.testing.assert_array_equal(memory.push(), np.zeros(3))
    assert memory.lost_steps == 3
    memory.seen(np.array([1.0, 0.0, 0.0]))
    assert memory.lost_steps == 0
    with pytest.raises(ValueError, match=r"max_steps.*0"):
        LostTargetMemory(max_steps=0)


def test_blackout_window_and_agents() -> None:
    assert not blackout_active(5, 1, start=5, steps=0, agents=0)
    assert blackout_active(5, 9, start=5, steps=2, agents=0) and blackout_active(6, 1, start=5, steps=2, agents=0)
    assert not blackout_active(7, 1, start=5, steps=2, agents=0)
    assert not blackout_active(4, 1, start=5, steps=2, agents=0)
    assert blackout_active(5, 2, start=5, steps=2, agents=2) and not blackout_active(5, 3, start=5, steps=2, agents=2)


def _agent(config: AgentConfig, agent_id: int = 1, n: int = 6) -> FlyingCamera:
    angle = 2.0 * math.pi * (agent_id - 1) / n
    position = np.array([15.0 * math.cos(angle), 15.0 * math.sin(angle), 10.0])
    return FlyingCamera(config, agent_id, ring_neighbours(n, agent_id), look_at_optical(position, np.zeros(3)), 0)


def _predictions(config: AgentConfig, uvs: list[tuple[float, float] | None]) -> list[tuple[np.ndarray, int]]:
    """v'_i(k) [m/s] and the status of agent 1 for a detection sequence (None = not visible)."""
    agent = _agent(config)
    out = []
    for k, uv in enumerate(uvs):
        detection = TargetDetection.not_detected() if uv is None else TargetDetection.from_projection(*uv)
        result = agent.predict(k, attitude_xyzw=LEVEL, detection=detection)
        shares = {j: result.predicted_velocity for j in agent.neighbour_ids}
        agent.consensus(k, shares)
        agent.decide(k, position_odom=np.zeros(3), relative_positions={}, consensus=shares)
        out.append((result.predicted_velocity, int(result.status)))
    return out


# The target walks away from the image centre, stays far, vanishes, comes back to the centre.
SEQUENCE: list[tuple[float, float] | None] = (
    [(2.0 * k, 1.5 * k) for k in range(1, 11)] + [(FAR_PX, FAR_PX)] * 10 + [None] * 5 + [(CENTRE_PX, 0.5)] * 5
)


def test_options_at_inert_settings_are_bit_identical_to_the_paper() -> None:
    paper = _predictions(AgentConfig(), SEQUENCE)
    inert = AgentConfig(gain_schedule="drift", gain_alpha_max=0.05, blackout_start=1000, blackout_steps=5)
    for (v_paper, s_paper), (v_inert, s_inert) in zip(paper, _predictions(inert, SEQUENCE), strict=True):
        assert s_paper == s_inert
        assert v_paper.tobytes() == v_inert.tobytes()


def test_drift_schedule_changes_velocity_only_after_drift_steps() -> None:
    paper = _predictions(AgentConfig(), SEQUENCE)
    drift = _predictions(AgentConfig(gain_schedule="drift", gain_alpha_max=0.2, gain_drift_steps=3), SEQUENCE)
    far_from = next(k for k, uv in enumerate(SEQUENCE) if uv and 1 - math.exp(-(uv[0]**2 + uv[1]**2) / 100) >= 0.5)
    first_diff = next(k for k, (a, b) in enumerate(zip(paper, drift, strict=True)) if not np.array_equal(a[0], b[0]))
    assert first_diff >= far_from + 2  # the third far detection in a row is the first with a larger gain
    # the extra push is along the paper's own push (same direction, larger step)
    k = first_diff
    step_paper = paper[k][0] - paper[k - 1][0]
    step_drift = drift[k][0] - drift[k - 1][0]
    assert np.linalg.norm(step_drift) > np.linalg.norm(step_paper) > 0.0
    assert np.dot(step_paper, step_drift) == pytest.approx(np.linalg.norm(step_paper) * np.linalg.norm(step_drift))


def test_lost_memory_keeps_pushing_only_while_lost() -> None:
    paper = _predictions(AgentConfig(), SEQUENCE)
    lost = _predictions(AgentConfig(lost_strategy="last_direction", lost_push_steps=3), SEQUENCE)
    gone = [k for k, uv in enumerate(SEQUENCE) if uv is None]
    for k in range(gone[0]):
        assert np.array_equal(paper[k][0], lost[k][0])
    pushes = [np.linalg.norm(lost[k][0] - lost[k - 1][0]) for k in gone]
    assert all(p > 0.0 for p in pushes[:3]) and all(p == 0.0 for p in pushes[3:])
    assert all(np.array_equal(paper[k][0], paper[k - 1][0]) for k in gone)  # the paper: v' = v(k-1)


def test_blackout_drops_detections_only_in_its_window() -> None:
    config = AgentConfig(blackout_start=3, blackout_steps=4, blackout_agents=1)
    statuses = [s for _, s in _predictions(config, SEQUENCE)]
    assert statuses[3:7] == [int(DetectionStatus.DROPPED)] * 4
    assert all(s == int(DetectionStatus.DETECTED) for s in statuses[:3] + statuses[7:20])
    # agent 2 is not among the blacked-out agents 1..1
    agent = _agent(config, agent_id=2)
    result = agent.predict(0, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(1.0, 1.0))
    assert result.status == DetectionStatus.DETECTED


def test_scenario_passes_the_options_and_validates_them() -> None:
    scenario = Scenario(gain_schedule="drift", gain_alpha_max=0.1, lost_strategy="last_direction",
                        blackout_start=7, blackout_steps=9, blackout_agents=2)
    config = agent_config(scenario)
    assert (config.gain_schedule, config.gain_alpha_max, config.lost_strategy) == ("drift", 0.1, "last_direction")
    assert (config.blackout_start, config.blackout_steps, config.blackout_agents) == (7, 9, 2)
    defaults = agent_config(Scenario())
    assert (defaults.gain_schedule, defaults.lost_strategy, defaults.blackout_steps) == ("off", "off", 0)
    with pytest.raises(ValueError, match=r"gain_schedule.*'fast'"):
        Scenario(gain_schedule="fast")
    with pytest.raises(ValueError, match=r"gain_alpha_max.*0\.01"):
        Scenario(gain_alpha_max=0.01)
    with pytest.raises(ValueError, match=r"blackout_steps.*-1"):
        Scenario(blackout_steps=-1)
