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
        ("alpha=-0.1", r"alpha=-0.1 must be >= 0 \[m/s per step\]"),
        ("formation_radius=0", r"formation_radius=0.0 must be > 0"),
        ("image_size=0", r"image_size=0 must be >= 1 \[px\]"),
        ("epsilon=-1", r"epsilon=-1.0 must be >= 0 \[m\]"),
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


# --------------------------------------------------------------------------- errors name what was typed (issue 13)


@pytest.mark.parametrize(
    ("args", "first_words"),
    [
        (["--set", "alpah=0.1"], "--set alpah=0.1: unknown scenario key 'alpah' (did you mean 'alpha'?)"),
        (["--n", "2"], "--n 2: scenario value n_cameras=2 must be >= 3"),
        (["--n=2"], "--n 2: scenario value n_cameras=2 must be >= 3"),
        (["--set", "alpha=-1"], "--set alpha=-1: scenario value alpha=-1.0 must be >= 0"),
        (["--trajectory", "XX"], "--trajectory XX: unknown trajectory 'XX'"),
        (["--set", "steps=100000"], "--set steps=100000: scenario value steps=100000 exceeds the 200 steps"),
        (["--scenario", "st", "--n", "4", "--set", "n_cameras=2"], "--set n_cameras=2: scenario value n_cameras=2"),
    ],
)
def test_errors_of_typed_values_name_the_option(
    args: list[str], first_words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from flycam_tools.cli import main

    assert main(args) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"flycam-scenario: error: {first_words}"), err[0]
    assert "lt.yaml" not in err[0] and "st.yaml" not in err[0]


def test_errors_of_file_values_name_the_file(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_tools.cli import main

    path = tmp_path / "mine.yaml"
    path.write_text("/**:\n  ros__parameters:\n    n_cameras: 2\n")
    assert main(["--scenario", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"flycam-scenario: error: {path}: scenario value n_cameras=2")
    # the same key typed on the command line fixes it: then the file's value is not an error
    assert main(["--scenario", str(path), "--n", "5", "--get", "n_cameras"]) == 0
    assert capsys.readouterr().out.strip() == "5"


def test_bad_choice_is_one_line_under_the_given_program_name(capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_tools.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--prog", "run_formation", "--camera", "render"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["run_formation: error: argument --camera: invalid choice: 'render' "
                   "(choose from 'rendered', 'projection') (see --help)"]
