"""Scenario files: presets, overrides, and one-line errors for every kind of bad value."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from flycam_agent.common.scenario import PRESETS, Scenario, ScenarioError, load_scenario, scenario_to_yaml


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_load_with_paper_defaults(preset: str) -> None:
    scenario = load_scenario(preset)
    assert scenario.trajectory == preset.upper()
    assert (scenario.n_cameras, scenario.formation_radius, scenario.altitude) == (6, 15.0, 10.0)
    assert (scenario.alpha, scenario.tau_a, scenario.epsilon, scenario.sigma_m) == (0.05, 4, 0.1, 50.0)
    assert scenario.heading_mode == "goal"


def test_flags_and_assignments_override_the_file() -> None:
    scenario = load_scenario("st", overrides={"n_cameras": 8}, assignments=["alpha=0.1", "lockstep=false"])
    assert (scenario.n_cameras, scenario.alpha, scenario.lockstep, scenario.trajectory) == (8, 0.1, False, "ST")


def test_resolved_yaml_round_trips(tmp_path: pathlib.Path) -> None:
    scenario = load_scenario("t1", assignments=["seed=7", "heading_mode=hold"])
    path = tmp_path / "s.yaml"
    path.write_text(scenario_to_yaml(scenario))
    assert load_scenario(path) == scenario


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("n_cameras=2", r"n_cameras=2 must be >= 3"),
        ("alpha=-0.1", r"alpha must be >= 0"),
        ("formation_radius=0", r"formation_radius=0.0 must be > 0"),
        ("image_size=0", r"image_size=0 must be > 0"),
        ("epsilon=-1", r"epsilon must be >= 0"),
        ("heading_mode=sideways", r"heading_mode='sideways' must be one of"),
        ("camera_mode=fisheye", r"camera_mode='fisheye' must be one of"),
        ("alpha=fast", r"alpha='fast' has type str, expected float"),
        ("n_cameras=6.5", r"n_cameras=6.5 has type float, expected int"),
        ("lockstep=3", r"lockstep=3 has type int, expected bool"),
        ("alpah=0.1", r"unknown scenario key 'alpah' \(did you mean 'alpha'\?\)"),
        ("miss_pm=1.5", r"miss_pm"),
        ("neighbours=3", r"neighbours=3 must be even"),
        ("alpha=.nan", r"alpha=nan must be a finite number"),
    ],
)
def test_bad_values_are_rejected_with_one_line(assignment: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario("lt", assignments=[assignment])
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("alpha: 0.1\n", r"expected a ROS 2 params file"),
        ("/**:\n  ros__parameters:\n    alpha: [1\n", r"not valid YAML at line"),
        ("/**:\n  ros__parameters:\n    alpha: 0.1\nworld:\n  ros__parameters: {}\n", r"only the '/\*\*' section"),
        ("/**:\n  something: {}\n", r"must hold a 'ros__parameters' mapping"),
    ],
)
def test_bad_files_are_rejected(tmp_path: pathlib.Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_missing_file() -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario("/nonexistent/scenario.yaml")


def test_replace_validates() -> None:
    with pytest.raises(ScenarioError, match="n_cameras"):
        Scenario().replace(n_cameras=1)


def test_cli_prints_one_line_and_exits_2() -> None:
    result = subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--set", "alpha=-1"],
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("flycam-scenario: error:")
    assert "Traceback" not in result.stderr


def test_cli_rejects_unknown_trajectory() -> None:
    result = subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--trajectory", "ZZ"],
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert "trajectory" in result.stderr and result.stderr.count("\n") == 1
