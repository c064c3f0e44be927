"""``tracking: robust`` (flycam_agent/core/robust.py) and the generated paths (flycam_world/core/generated.py).

- ``tracking: paper`` is bit for bit what main gave before the key existed: a short run's arrays hash to
  the values stored in test/data/paper_tracking_reference.json (produced from main before the change).
- The robust terms: exact values on synthetic offsets, telescoping, no push without a detection.
- A short held-out-like case where the paper's law loses the target and the robust mode keeps it.
- The key goes through the one parameter table (one-line error naming it).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from flycam_agent.common.scenario import Scenario, ScenarioError, load_scenario
from flycam_agent.core.agent import AgentConfig
from flycam_agent.core.config import agent_config
from flycam_agent.core.robust import RobustTracking, centre_return, ground_offset, offset_rate_feedforward
from flycam_tools.metrics import view_ratio
from flycam_tools.reference import run_reference
from flycam_world.core.generated import GENERATED_PATHS, HELDOUT_PATHS, TRAINING_PATHS, build_generated
from flycam_world.core.trajectories import CONTROL_PERIOD_S, heading_deviation_deg, load_trajectory

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "paper_tracking_reference.json"
H_X = np.array([1.0, 0.0, 0.0])
H_Y = np.array([0.0, -1.0, 0.0])


def test_paper_tracking_is_bit_identical_to_main_before_the_key() -> None:
    stored = json.loads(REFERENCE.read_text(encoding="utf-8"))
    overrides = {k: v for k, v in stored["scenario"].items() if k != "preset"}
    scenario = load_scenario(stored["scenario"]["preset"], overrides=overrides)
    assert scenario.tracking == "paper"
    arrays = run_reference(scenario).as_npz_dict()
    got = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in arrays.items()}
    differ = sorted(k for k in stored["sha256"] if got.get(k) != stored["sha256"][k])
    assert not differ, f"tracking: paper no longer reproduces main in {differ}"


def test_ground_offset_and_the_two_terms_exact() -> None:
    g = ground_offset(3.0, -2.0, H_X, H_Y)
    np.testing.assert_array_equal(g, [3.0, 2.0, 0.0])
    np.testing.assert_allclose(centre_return(g, 0.01), [0.03, 0.02, 0.0])
    np.testing.assert_allclose(offset_rate_feedforward(g, np.array([1.0, 1.0, 0.0]), 0.5), [1.0, 0.5, 0.0])
    with pytest.raises(ValueError, match="finite"):
        ground_offset(float("nan"), 0.0, H_X, H_Y)


def test_rate_term_telescopes_and_nothing_without_detection() -> None:
    robust = RobustTracking(centre_gain=0.0, rate_gain=0.1)
    offsets = [(4.0, 0.0), (9.0, 0.0), (2.0, 0.0)]
    total = np.zeros(3)
    for u, v in offsets:
        total += robust.increment(True, u, v, H_X, H_Y)
    np.testing.assert_allclose(total, [0.1 * 2.0, 0.0, 0.0])  # rate_gain * (last offset - the start's 0)
    np.testing.assert_array_equal(robust.increment(False, float("nan"), float("nan"), H_X, H_Y), np.zeros(3))
    # after a loss the rate is measured against the last detected offset
    np.testing.assert_allclose(robust.increment(True, 5.0, 0.0, H_X, H_Y), [0.1 * 3.0, 0.0, 0.0])


def test_robust_tracking_rejects_bad_gains() -> None:
    with pytest.raises(ValueError, match="centre_gain"):
        RobustTracking(centre_gain=-1.0)


def test_tracking_key_goes_through_the_parameter_table() -> None:
    assert Scenario().tracking == "paper" and AgentConfig().tracking == "paper"
    assert agent_config(Scenario(tracking="robust")).tracking == "robust"
    with pytest.raises(ScenarioError, match=r"^scenario value tracking='fast' must be one of \('paper', 'robust'\)$"):
        Scenario(tracking="fast")
    with pytest.raises(ValueError, match=r"AgentConfig.tracking must be one of"):
        AgentConfig(tracking="fast")


def test_generated_paths_are_split_in_halves_and_well_formed() -> None:
    assert set(TRAINING_PATHS) | set(HELDOUT_PATHS) == set(GENERATED_PATHS)
    assert not set(TRAINING_PATHS) & set(HELDOUT_PATHS) and len(TRAINING_PATHS) == len(HELDOUT_PATHS)
    for name in GENERATED_PATHS:
        path = load_trajectory(name, height=0.5)
        assert path.name == name and path.steps >= 400
        np.testing.assert_array_equal(path.position[0], [0.0, 0.0, 0.5])
        np.testing.assert_array_equal(path.t, np.arange(path.steps + 1) * CONTROL_PERIOD_S)
        step = np.diff(path.position[:, :2], axis=0)
        mean_v = 0.5 * (path.velocity[1:, :2] + path.velocity[:-1, :2]) * CONTROL_PERIOD_S
        np.testing.assert_allclose(step, mean_v, atol=1e-12)  # positions integrate the velocities
        np.testing.assert_array_equal(build_generated(name).velocity, path.velocity)  # seeded: same every time


def test_turn_rate_and_ramp_are_what_they_say() -> None:
    turn = load_trajectory("turn_r18")
    rate = np.diff(heading_deviation_deg(turn)) / CONTROL_PERIOD_S
    assert np.median(rate[100:550]) == pytest.approx(-18.0, abs=1e-6)
    ramp = load_trajectory("ramp12")
    speed = np.linalg.norm(ramp.velocity[:, :2], axis=1)
    assert speed[0] == pytest.approx(1.0) and speed[-1] == pytest.approx(4.0)


def test_robust_keeps_the_target_where_the_paper_loses_it() -> None:
    """A held-out-like slow turn (kinematic world, 300 steps): the paper's offset creeps out of the image."""
    base = load_scenario("lt", overrides={"trajectory": "turn_l12", "steps": 300, "camera_mode": "projection"})
    paper = view_ratio(run_reference(base, backend="kinematic", lag_time_constant=0.2).ground_truth_series())
    robust = view_ratio(run_reference(base.replace(tracking="robust"), backend="kinematic",
                                      lag_time_constant=0.2).ground_truth_series())
    assert paper.min() < 1.0
    assert robust.min() == 1.0
