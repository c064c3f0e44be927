"""Target trajectories: shipped CSVs, formulas, reconstruction statistics, loader validation, plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flycam_tools.trajectories import main, plot_trajectories
from flycam_world.core.trajectories import (
    CONTROL_PERIOD_S,
    KNOWN_TRAJECTORIES,
    TRAJECTORY_SPECS,
    Trajectory,
    build_reconstructed,
    build_trajectory,
    heading_deviation_deg,
    load_trajectory,
    trajectory_path,
    write_trajectory_csv,
)

SPEC_TOLERANCE = 0.02  # 2 % of SPEC on durations and average velocities


def load_path_text(name: str) -> str:
    return trajectory_path(name).read_text()


@pytest.fixture(scope="module")
def shipped() -> dict[str, Trajectory]:
    return {name: load_trajectory(name) for name in KNOWN_TRAJECTORIES}


def test_all_four_load_with_spec_lengths(shipped: dict[str, Trajectory]) -> None:
    for name, traj in shipped.items():
        spec = TRAJECTORY_SPECS[name]
        assert traj.name == name
        assert traj.steps == spec.steps
        assert traj.t.shape == (spec.steps + 1,)
        assert traj.position.shape == (spec.steps + 1, 3)
        assert traj.velocity.shape == (spec.steps + 1, 3)
        np.testing.assert_array_equal(traj.t, np.arange(spec.steps + 1) * CONTROL_PERIOD_S)
        np.testing.assert_array_equal(traj.position[0], [0.0, 0.0, 0.0])
        assert np.all(traj.velocity[:, 2] == 0.0)


def test_height_sets_z() -> None:
    traj = load_trajectory("LT", height=0.5)
    assert np.all(traj.position[:, 2] == 0.5)


def test_lt_matches_formula(shipped: dict[str, Trajectory]) -> None:
    lt = shipped["LT"]
    np.testing.assert_allclose(lt.velocity[:, :2], np.tile([3.0, 0.0], (201, 1)), atol=1e-9)
    np.testing.assert_allclose(lt.position[:, 0], 3.0 * lt.t, atol=1e-6)
    np.testing.assert_allclose(lt.position[:, 1], 0.0, atol=1e-9)
    assert lt.duration == pytest.approx(8.0)


def test_st_matches_formula(shipped: dict[str, Trajectory]) -> None:
    st = shipped["ST"]
    t = st.t
    np.testing.assert_allclose(st.velocity[:, 0], 2.0, atol=1e-9)
    np.testing.assert_allclose(st.velocity[:, 1], 2.0 * np.cos(0.4 * math.pi * t), atol=1e-6)
    np.testing.assert_allclose(st.position[:, 0], 2.0 * t, atol=1e-6)
    np.testing.assert_allclose(st.position[:, 1], 5.0 / math.pi * np.sin(0.4 * math.pi * t), atol=1e-6)


@pytest.mark.parametrize("name", KNOWN_TRAJECTORIES)
def test_positions_integrate_velocities(shipped: dict[str, Trajectory], name: str) -> None:
    """Each step moves by the trapezoid of its end velocities (positions and velocities agree)."""
    traj = shipped[name]
    step = np.diff(traj.position[:, :2], axis=0)
    trapezoid = 0.5 * (traj.velocity[1:, :2] + traj.velocity[:-1, :2]) * CONTROL_PERIOD_S
    # ST's exact sine positions differ from the trapezoid by O(dk^3) per step
    np.testing.assert_allclose(step, trapezoid, atol=2e-5)


@pytest.mark.parametrize("name", ["T1", "T2"])
def test_reconstructed_match_spec(shipped: dict[str, Trajectory], name: str) -> None:
    traj = shipped[name]
    spec = TRAJECTORY_SPECS[name]
    assert traj.duration == pytest.approx(spec.duration, rel=SPEC_TOLERANCE)
    target = np.asarray(spec.average_velocity)
    for measured in (traj.average_velocity[:2], traj.mean_velocity[:2]):
        assert np.linalg.norm(measured - target) <= SPEC_TOLERANCE * np.linalg.norm(target)
    deviation = heading_deviation_deg(traj)
    assert np.max(np.abs(deviation)) < 90.0


def test_t1_has_two_clear_turns_before_step_1000(shipped: dict[str, Trajectory]) -> None:
    dev = heading_deviation_deg(shipped["T1"])
    # first turn: left by more than 45 deg, second turn: right to below -30 deg, both before step 1000
    first = int(np.argmax(dev[:1000] > 45.0))
    assert 0 < first < 1000
    assert np.any(dev[first:1000] < -30.0)
    # afterwards no turn of that size: the heading changes by less than 60 deg over steps 1000..2000
    assert np.ptp(dev[1000:]) < 60.0


def test_t2_is_noisier_with_curves_between_1500_and_3000(shipped: dict[str, Trajectory]) -> None:
    dev1 = heading_deviation_deg(shipped["T1"])
    dev2 = heading_deviation_deg(shipped["T2"])

    # wiggles: the turn rate changes sign many times on T2 (small noise ignored), rarely on T1
    def reversals(dev: np.ndarray) -> int:
        rate = np.diff(dev)
        rate = rate[np.abs(rate) > 0.05]  # deg per step
        return int(np.sum(np.signbit(rate[1:]) != np.signbit(rate[:-1])))

    assert reversals(dev1) <= 4
    assert reversals(dev2) > 50  # measured 104 (T1: 2)
    # curves: the heading is on one side (> 35 deg) in 1500..2500 and the other (< -35 deg) in 2500..3000+
    assert np.any(dev2[1500:2600] > 35.0)
    assert np.any(dev2[2600:3100] < -35.0)
    assert np.all(np.abs(dev2[:1500]) < 35.0)


@pytest.mark.parametrize("name", KNOWN_TRAJECTORIES)
def test_rebuild_reproduces_shipped_file(shipped: dict[str, Trajectory], name: str, tmp_path: Path) -> None:
    """The seeded builders regenerate the shipped CSVs (to the 1e-6 of the file format)."""
    path = tmp_path / f"{name}.csv"
    write_trajectory_csv(build_trajectory(name), path)
    assert path.read_text() == load_path_text(name)
    rebuilt = load_trajectory(path)
    np.testing.assert_allclose(rebuilt.position, shipped[name].position, atol=1e-12)


def test_reconstruction_depends_on_seed() -> None:
    a = build_reconstructed("T2", seed=1)
    b = build_reconstructed("T2", seed=2)
    assert not np.allclose(a.position, b.position)
    # ... but every seed keeps the exact average velocity
    np.testing.assert_allclose(a.average_velocity[:2], TRAJECTORY_SPECS["T2"].average_velocity, atol=1e-12)


def _write(tmp_path: Path, text: str, name: str = "bad.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD_HEADER = "t,x,y,vx,vy\n"


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("0.00,0,0,1,0\n0.04,nan,0,1,0\n", r"non-finite value 'nan'"),
        ("0.00,0,0,1,0\n0.04,0.04,0,inf,0\n", r"non-finite value 'inf'"),
        ("0.00,0,0,1,0\n0.08,0.04,0,1,0\n0.04,0.08,0,1,0\n", r"strictly increasing"),
        ("0.00,0,0,1,0\n0.04,0.04,0,1,0\n0.04,0.08,0,1,0\n", r"strictly increasing"),
        ("0.00,0,0,1,0\n", r"at least 2 rows, got 1"),
        ("0.00,0,0,1,0\n0.05,0.04,0,1,0\n", r"spacing must be uniform 0.04 s"),
        ("0.04,0,0,1,0\n0.08,0.04,0,1,0\n", r"start at 0 s"),
        ("0.00,1,0,1,0\n0.04,1.04,0,1,0\n", r"start at the origin"),
        ("0.00,0,0,1,0\n0.04,abc,0,1,0\n", r"'abc' is not a number"),
        ("0.00,0,0,1,0\n0.04,0.04,0\n", r"no value for column vx"),
    ],
)
def test_bad_files_raise_naming_problem_and_file(tmp_path: Path, body: str, match: str) -> None:
    path = _write(tmp_path, GOOD_HEADER + body)
    with pytest.raises(ValueError, match=match) as info:
        load_trajectory(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_column(tmp_path: Path) -> None:
    path = _write(tmp_path, "t,x,y,vx\n0,0,0,1\n0.04,0.04,0,1\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) vy"):
        load_trajectory(path)


def test_empty_and_nonexistent_files(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="empty file"):
        load_trajectory(_write(tmp_path, ""))
    with pytest.raises(ValueError, match="does not exist"):
        load_trajectory(tmp_path / "nope.csv")
    with pytest.raises(ValueError, match="does not exist"):
        load_trajectory(str(tmp_path / "nope.csv"))


def test_unknown_name_lists_known() -> None:
    with pytest.raises(ValueError, match=r"unknown trajectory 'T3'.*LT, ST, T1, T2"):
        load_trajectory("T3")


def test_extra_columns_and_string_path_are_accepted(tmp_path: Path) -> None:
    path = _write(tmp_path, "t,x,y,vx,vy,note\n0,0,0,1,0,a\n0.04,0.04,0,1,0,b\n0.08,0.08,0,1,0,c\n", "ok.csv")
    traj = load_trajectory(str(path))
    assert traj.name == "ok"
    assert traj.steps == 2
    np.testing.assert_allclose(traj.average_velocity, [1.0, 0.0, 0.0])


def test_plot_writes_png(tmp_path: Path) -> None:
    out = plot_trajectories(tmp_path / "fig" / "trajectories.png", [build_trajectory("LT"), build_trajectory("ST")])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_rebuild_into_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rebuild", "--data-dir", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{n}.csv" for n in KNOWN_TRAJECTORIES]
    assert (tmp_path / "T1.csv").read_text() == load_path_text("T1")
    assert "wrote" in capsys.readouterr().out
