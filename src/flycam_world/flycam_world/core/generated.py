"""Generated target paths beyond the paper's four: the training and held-out sets of ``tracking: robust``.

Every path is built by code from a heading profile psi(t) [deg, ENU, 0 = +x] and a speed profile
s(t) [m/s], integrated with the trapezoid rule from the origin (the same file format and sampling as
:mod:`flycam_world.core.trajectories`: one row per control step, dk = 0.04 s). The random ones use
fixed generator seeds, so a name always gives the same path. A scenario names them like the shipped
ones (``trajectory: turn_r18``); :func:`flycam_world.core.trajectories.load_trajectory` builds them.

Seven families, each with one *training* member (the robust mode's parameters were chosen on these
and on LT, ST, T1, T2) and one *held-out* member (never used to choose anything; reported apart):

- constant-rate turn: ``turn_l12`` (2.5 m/s, 12 deg/s left for 20 s) | held-out ``turn_r18``
  (3 m/s, 18 deg/s right for 20 s);
- slow S-curve: ``s_slow24`` (50 deg sin(2 pi t / 24 s), 2.5 m/s) | ``s_slow30`` (60 deg, 30 s, 2 m/s);
- fast S-curve: ``s_fast6`` (35 deg sin(2 pi t / 6 s), 3 m/s) | ``s_fast4`` (40 deg, 4 s, 2.5 m/s);
- sharp corners: ``corners60`` (+-60/120 deg corners every 7 s, 2.5 m/s) | ``corners90`` (90 deg
  corners L, L, R, R every 8 s, 2 m/s);
- stop-and-go: ``stopgo_a`` (3 m/s, two 3 s stops) | ``stopgo_b`` (2.5 m/s, stops of 2 and 4 s, a
  45 deg turn during the second);
- speed ramp: ``ramp20`` (1 -> 4 m/s in 20 s, straight) | ``ramp12`` (1 -> 4 m/s in 12 s, 20 deg
  heading drift);
- random smooth: ``random1`` | ``random2`` (seeds 1 and 2: heading 35 deg std, speed 2.5 +- 0.5 m/s,
  both smoothed over 1.5 s).

Corners are blended over ``CORNER_BLEND_S`` (a tanh step), stops over ``STOP_BLEND_S``.

Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_world.core.trajectory_base import CONTROL_PERIOD_S, Trajectory, filtered_noise

__all__ = [
    "GENERATED_PATHS",
    "HELDOUT_PATHS",
    "TRAINING_PATHS",
    "build_generated",
    "build_path",
]

CORNER_BLEND_S = 0.5
"""Half-width [s] of the tanh heading step of a sharp corner."""
STOP_BLEND_S = 0.5
"""Half-width [s] of the tanh speed step of a stop or a start."""
RANDOM_SEED_BASE = 20240618
"""Base of the random paths' generator seeds: ``default_rng([RANDOM_SEED_BASE, seed])``."""

Profile = Callable[[FloatArray], FloatArray]


def build_path(
    name: str, duration_s: float, heading_deg: Profile, speed_m_s: Profile, height: float = 0.0
) -> Trajectory:
    """Integrate a heading profile [deg, ENU] and a speed profile [m/s] from the origin (trapezoid rule).

    Args:
        name: the trajectory's name.
        duration_s: length [s]; the path has round(duration / dk) steps.
        heading_deg: psi(t) [deg] of the velocity, t the (n,) times [s].
        speed_m_s: s(t) >= 0 [m/s].
        height: z [m] of every position (the target centre's height above the ground).
    """
    steps = round(duration_s / CONTROL_PERIOD_S)
    t = np.arange(steps + 1, dtype=float) * CONTROL_PERIOD_S
    psi = np.radians(heading_deg(t))
    speed = speed_m_s(t)
    if np.any(speed < 0.0) or not np.all(np.isfinite(speed)) or not np.all(np.isfinite(psi)):
        raise ValueError(f"generated path {name!r}: speeds must be finite and >= 0, headings finite")
    vxy = speed[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
    xy = np.vstack([np.zeros((1, 2)), np.cumsum(0.5 * (vxy[1:] + vxy[:-1]) * CONTROL_PERIOD_S, axis=0)])
    n = t.shape[0]
    return Trajectory(name=name, t=t, position=np.column_stack([xy, np.full(n, float(height))]),
                      velocity=np.column_stack([vxy, np.zeros(n)]))


def _step(t: FloatArray, at: float, width: float) -> FloatArray:
    """Smooth 0 -> 1 step centred at ``at`` [s] with half-width ``width`` [s]."""
    return np.asarray(0.5 * (1.0 + np.tanh((t - at) / width)), dtype=float)


def _constant(value: float) -> Profile:
    return lambda t: np.full_like(t, value)


def _turn(speed: float, rate_deg_s: float, start_s: float, turn_s: float) -> tuple[Profile, Profile]:
    """Straight, then a constant-rate turn for ``turn_s`` seconds, then straight."""
    def heading(t: FloatArray) -> FloatArray:
        return np.asarray(rate_deg_s * np.clip(t - start_s, 0.0, turn_s), dtype=float)
    return heading, _constant(speed)


def _s_curve(speed: float, amplitude_deg: float, period_s: float) -> tuple[Profile, Profile]:
    def heading(t: FloatArray) -> FloatArray:
        return np.asarray(amplitude_deg * np.sin(2.0 * math.pi * t / period_s), dtype=float)
    return heading, _constant(speed)


def _corners(speed: float, corners: tuple[tuple[float, float], ...]) -> tuple[Profile, Profile]:
    """Sharp heading changes: (time [s], change [deg]) each, blended over CORNER_BLEND_S."""
    def heading(t: FloatArray) -> FloatArray:
        out = np.zeros_like(t)
        for at, delta in corners:
            out += delta * _step(t, at, CORNER_BLEND_S)
        return out - out[0]
    return heading, _constant(speed)


def _stop_go(speed: float, stops: tuple[tuple[float, float], ...],
             turns: tuple[tuple[float, float], ...] = ()) -> tuple[Profile, Profile]:
    """Stops (start [s], length [s]) blended over STOP_BLEND_S; heading changes (time, deg) while stopped."""
    def speed_profile(t: FloatArray) -> FloatArray:
        factor = np.ones_like(t)
        for at, length in stops:
            factor -= _step(t, at, STOP_BLEND_S) - _step(t, at + length, STOP_BLEND_S)
        return np.asarray(speed * np.clip(factor, 0.0, 1.0), dtype=float)

    def heading(t: FloatArray) -> FloatArray:
        out = np.zeros_like(t)
        for at, delta in turns:
            out += delta * _step(t, at, CORNER_BLEND_S)
        return out - out[0]
    return heading, speed_profile


def _ramp(start: float, end: float, ramp_s: float, hold_s: float, drift_deg: float) -> tuple[Profile, Profile]:
    """Speed from ``start`` to ``end`` linearly over ``ramp_s`` after ``hold_s``; heading drifting by ``drift_deg``."""
    def speed_profile(t: FloatArray) -> FloatArray:
        return np.asarray(start + (end - start) * np.clip((t - hold_s) / ramp_s, 0.0, 1.0), dtype=float)

    def heading(t: FloatArray) -> FloatArray:
        return np.asarray(drift_deg * np.clip((t - hold_s) / ramp_s, 0.0, 1.0), dtype=float)
    return heading, speed_profile


def _random(seed: int, duration_s: float) -> tuple[Profile, Profile]:
    """Smooth random path: heading 35 deg std, speed 2.5 m/s +- 0.5 std, both smoothed over 1.5 s."""
    n = round(duration_s / CONTROL_PERIOD_S) + 1
    rng = np.random.default_rng([RANDOM_SEED_BASE, seed])
    kernel_steps = 1.5 / CONTROL_PERIOD_S
    psi = 35.0 * filtered_noise(rng, n, kernel_steps)
    psi -= psi[0]
    speed = np.clip(2.5 + 0.5 * filtered_noise(rng, n, kernel_steps), 0.5, None)
    return (lambda t: psi[: t.shape[0]]), (lambda t: speed[: t.shape[0]])


_DESIGNS: dict[str, tuple[float, Callable[[], tuple[Profile, Profile]]]] = {
    # name: (duration [s], profiles)
    "turn_l12": (28.0, lambda: _turn(2.5, 12.0, 3.0, 20.0)),
    "turn_r18": (28.0, lambda: _turn(3.0, -18.0, 3.0, 20.0)),
    "s_slow24": (36.0, lambda: _s_curve(2.5, 50.0, 24.0)),
    "s_slow30": (40.0, lambda: _s_curve(2.0, 60.0, 30.0)),
    "s_fast6": (24.0, lambda: _s_curve(3.0, 35.0, 6.0)),
    "s_fast4": (20.0, lambda: _s_curve(2.5, 40.0, 4.0)),
    "corners60": (30.0, lambda: _corners(2.5, ((5.0, 60.0), (12.0, -120.0), (19.0, 120.0), (26.0, -60.0)))),
    "corners90": (36.0, lambda: _corners(2.0, ((6.0, 90.0), (14.0, 90.0), (22.0, -90.0), (30.0, -90.0)))),
    "stopgo_a": (30.0, lambda: _stop_go(3.0, ((6.0, 3.0), (17.0, 3.0)))),
    "stopgo_b": (30.0, lambda: _stop_go(2.5, ((5.0, 2.0), (15.0, 4.0)), ((17.0, 45.0),))),
    "ramp20": (28.0, lambda: _ramp(1.0, 4.0, 20.0, 3.0, 0.0)),
    "ramp12": (22.0, lambda: _ramp(1.0, 4.0, 12.0, 3.0, 20.0)),
    "random1": (40.0, lambda: _random(1, 40.0)),
    "random2": (40.0, lambda: _random(2, 40.0)),
}

GENERATED_PATHS = tuple(_DESIGNS)
"""Every generated path's name."""
TRAINING_PATHS = ("turn_l12", "s_slow24", "s_fast6", "corners60", "stopgo_a", "ramp20", "random1")
"""The members the robust parameters may be chosen on (with LT, ST, T1, T2)."""
HELDOUT_PATHS = ("turn_r18", "s_slow30", "s_fast4", "corners90", "stopgo_b", "ramp12", "random2")
"""The held-out members: never used to choose a parameter."""


def build_generated(name: str, height: float = 0.0) -> Trajectory:
    """The generated path ``name`` (one of :data:`GENERATED_PATHS`) at target height ``height`` [m]."""
    if name not in _DESIGNS:
        raise ValueError(f"unknown generated path {name!r}; known: {', '.join(GENERATED_PATHS)}")
    duration, profiles = _DESIGNS[name]
    heading, speed = profiles()
    return build_path(name, duration, heading, speed, height)
