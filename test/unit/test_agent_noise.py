"""Detection noise and missed-detection model (flycam_agent.core.noise)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.noise import DetectionNoise, DetectionStatus, NoisyDetection

W = 100
SEED = 1234
DRAWS = 2000
SEEN = TargetDetection(detected=True, u=3.0, v=-7.0, pixel_count=42)


def model(pn: float = 0.0, pm: float = 0.0, agent_id: int = 1, seed: int = SEED) -> DetectionNoise:
    return DetectionNoise(noise_pn=pn, miss_pm=pm, image_size=W, seed=seed, agent_id=agent_id)


def sequence(noise: DetectionNoise, n: int = 50) -> list[NoisyDetection]:
    return [noise.apply(SEEN) for _ in range(n)]


def test_no_noise_is_exact() -> None:
    for out in sequence(model()):
        assert out.status == DetectionStatus.DETECTED
        assert (out.u, out.v, out.pixel_count) == (3.0, -7.0, 42)


def test_pm_one_always_drops() -> None:
    for out in sequence(model(pm=1.0), DRAWS):
        assert out.status == DetectionStatus.DROPPED
        assert math.isnan(out.u) and math.isnan(out.v)
        assert out.pixel_count == 42


def test_not_visible_stays_not_visible() -> None:
    noise = model(pn=0.05, pm=0.5)
    for _ in range(20):
        out = noise.apply(TargetDetection.not_detected())
        assert out.status == DetectionStatus.NOT_VISIBLE
        assert out.pixel_count == 0


def test_drop_rate_matches_pm() -> None:
    outs = sequence(model(pm=0.3), DRAWS)
    rate = sum(o.status == DetectionStatus.DROPPED for o in outs) / DRAWS
    assert rate == pytest.approx(0.3, abs=0.04)


@pytest.mark.parametrize("pn", [0.01, 0.05, 0.1])
def test_noise_std_is_pn_times_width(pn: float) -> None:
    noise = model(pn=pn)
    outs = sequence(noise, DRAWS)
    du = np.array([o.u for o in outs]) - SEEN.u
    dv = np.array([o.v for o in outs]) - SEEN.v
    assert noise.sigma_px == pytest.approx(pn * W)
    assert np.std(du) == pytest.approx(pn * W, rel=0.1)
    assert np.std(dv) == pytest.approx(pn * W, rel=0.1)
    assert abs(float(np.mean(du))) < 4 * pn * W / math.sqrt(DRAWS)
    assert abs(float(np.corrcoef(du, dv)[0, 1])) < 0.1  # independent axes


def _as_array(outs: list[NoisyDetection]) -> np.ndarray:
    return np.array([(o.u, o.v, float(o.status)) for o in outs])


def test_same_seed_same_sequence_and_different_agents_differ() -> None:
    a = _as_array(sequence(model(pn=0.05, pm=0.2, agent_id=3)))
    b = _as_array(sequence(model(pn=0.05, pm=0.2, agent_id=3)))
    c = _as_array(sequence(model(pn=0.05, pm=0.2, agent_id=4)))
    d = _as_array(sequence(model(pn=0.05, pm=0.2, agent_id=3, seed=SEED + 1)))
    assert np.isnan(a).any()  # some drops happened, so the NaN-aware comparison matters
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)
    assert not np.array_equal(a, d, equal_nan=True)


def test_draws_are_fixed_whatever_the_outcome() -> None:
    """The noise on a detection at step k does not depend on p_m or on earlier lost frames."""
    clean = model(pn=0.05, pm=0.0)
    lossy = model(pn=0.05, pm=0.0)
    for k in range(30):
        out_clean = clean.apply(SEEN)
        out_lossy = lossy.apply(SEEN if k % 3 else TargetDetection.not_detected())
        if k % 3:
            assert (out_lossy.u, out_lossy.v) == (out_clean.u, out_clean.v)
    kept_low = model(pn=0.05, pm=0.1)
    kept_high = model(pn=0.05, pm=0.6)
    for _ in range(200):
        low, high = kept_low.apply(SEEN), kept_high.apply(SEEN)
        if high.detected:  # kept at p_m = 0.6 implies kept at p_m = 0.1, with the same noise
            assert low.detected
            assert (low.u, low.v) == (high.u, high.v)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"noise_pn": -0.1}, "noise_pn"),
        ({"noise_pn": 1.5}, "noise_pn"),
        ({"miss_pm": 1.5}, "miss_pm"),
        ({"miss_pm": math.nan}, "miss_pm"),
        ({"image_size": 0}, "image_size"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_parameters_raise(kwargs: dict[str, float], match: str) -> None:
    params: dict[str, float] = {"noise_pn": 0.0, "miss_pm": 0.0, "image_size": W, "seed": 0, "agent_id": 1}
    params.update(kwargs)
    with pytest.raises(ValueError, match=match):
        DetectionNoise(**params)  # type: ignore[arg-type]
