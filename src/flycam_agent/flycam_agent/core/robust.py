"""``tracking: robust``: one fixed set of extensions of the paper's Eq. 4-5, for one agent (docs/EXPERIMENTS.md (d)).

The paper's push (Eq. 3-4) acts only while |a| grows. The failure mechanisms it answers, measured
(pybullet, projection camera; before -> after are in docs/EXPERIMENTS.md, "Beyond the paper (d)"):

1. **Offset creep.** Once the target sits still off the image centre (|a| constant), nothing pushes it
   back: on T2 N = 10 the median offset grows from 3 px to 28 px while the ratio is still 1.0, and the
   second curve takes the target out of every image for good (mean 0.59).
2. **No braking.** The push accelerates the formation while the offset grows and stops when it shrinks;
   nothing slows the formation once it has caught up, so its speed swings around the target's (T2:
   0.9-4.1 m/s around 2.2-2.8 m/s) and a growing gain (``gain_schedule: drift``) overshoots more.
3. **Lag in long turns.** A turning target keeps drifting off centre until new pushes turn the
   velocity: a constant 12 deg/s turn loses views with the paper's law.
4. **Noise piling up in the consensus** (found on the way, with 1 and 2 answered): Eq. 5 averages the
   neighbours only; on a ring with an even N that average has an eigenvalue -1 (the alternating mode
   v_i = -v_(i+1)), which nothing damps. A term fed with a noisy offset every step drives that mode
   like a random walk: with the two terms below and the paper's Eq. 5, T1 N = 6 at p_n = 0.1 flies
   apart (view ratio mean 0.02, formation speed error 60 m/s rms).

The robust mode keeps Eq. 1-4 and adds, to v'_i(k) of each step, from the agent's own image only (no
ground truth, no global position):

- :func:`offset_rate_feedforward`: ``RATE_GAIN * (g(k) - g(k_prev))``, the target's image velocity fed
  forward. Its increments telescope: their sum is RATE_GAIN * g(k), a term on the offset itself, which
  centres the target and brakes the formation when the offset shrinks (answers 1 and 2: T2 N = 10,
  first 1500 steps, median offset 12.5 -> 1.7 px); it is also the damping of the integral below
  (without it the integral alone loses T2 N = 10: 0.29). Its noise does not pile up in the
  formation's mean velocity.
- :func:`centre_return`: ``CENTRE_GAIN * g(k)``, an integral action on the image offset: a velocity
  increment along the offset's ground direction for as long as the target is off centre; it removes
  the steady offset a sustained turn leaves to the rate term (answers 3: turn_l12 N = 6, median
  offset 8.1 -> 1.8 px).

and, for Eq. 5, :func:`self_weighted_consensus`: the agent's own v'_i(k) joins the mean with weight
``SELF_WEIGHT`` (1: the plain mean over i and its neighbours). Every mode of the ring but the common one
then decays (eigenvalues (1 + 2 cos theta) / 3 in [-1/3, 1]) (answers 4).

g = u h_x + v h_y [px along ENU ground directions] (:func:`ground_offset`), (u, v) the detected
target position [px, centred image coordinates, u right, v down] and h_x, h_y the ground directions
of the image axes (Eq. 4's). Without a detection both terms are zero and the last offset is kept, so
the next detection's rate term is measured against it.

Linearised (g ~ e / s, s ~ 0.12-0.21 m/px the ground size of a pixel at 18 m, e [m] the target's offset
from the camera's aim point on the ground), the formation's mean velocity obeys
e'' + (RATE_GAIN / s) e' + (CENTRE_GAIN / (s dk)) e = the target's acceleration: a damped second-order
loop (natural frequency ~1.3 rad/s, damping ratio ~0.4 at s = 0.15 m/px), on top of the paper's push.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math

import numpy as np

from flycam_agent.common.geometry import FloatArray

__all__ = [
    "CENTRE_GAIN",
    "RATE_GAIN",
    "SELF_WEIGHT",
    "RobustTracking",
    "centre_return",
    "ground_offset",
    "offset_rate_feedforward",
    "self_weighted_consensus",
]

CENTRE_GAIN = 0.01
"""Integral (centre-return) gain [m/s per step per px]: velocity increment per step per pixel of offset."""

RATE_GAIN = 0.15
"""Image-velocity feed-forward gain [m/s per px]: velocity increment per pixel of offset change."""

SELF_WEIGHT = 1.0
"""Eq. 5 with the agent's own v'_i(k) in the mean: its weight against each neighbour's (0 = the paper's Eq. 5)."""


def ground_offset(u: float, v: float, h_x: FloatArray, h_y: FloatArray) -> FloatArray:
    """g = u h_x + v h_y [px along ENU ground directions], shape (3,), z = 0.

    Args:
        u, v: target position [px], centred image coordinates (u right, v down).
        h_x, h_y: unit ground directions (ENU, z = 0) of the image axes (Eq. 4).
    """
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ValueError(f"target position must be finite, got ({u}, {v}) px")
    return np.asarray(u * np.asarray(h_x, dtype=float) + v * np.asarray(h_y, dtype=float), dtype=float)


def centre_return(offset: FloatArray, gain: float = CENTRE_GAIN) -> FloatArray:
    """Integral action on the offset: ``gain * offset`` [m/s] for offset [px] and gain [m/s per step per px]."""
    return np.asarray(gain * np.asarray(offset, dtype=float), dtype=float)


def offset_rate_feedforward(offset: FloatArray, previous: FloatArray, gain: float = RATE_GAIN) -> FloatArray:
    """Image-velocity feed-forward: ``gain * (offset - previous)`` [m/s] for offsets [px], gain [m/s per px]."""
    return np.asarray(gain * (np.asarray(offset, dtype=float) - np.asarray(previous, dtype=float)), dtype=float)


def self_weighted_consensus(neighbours: list[FloatArray], own: FloatArray, self_weight: float) -> FloatArray:
    """Eq. 5 with the agent's own v'_i(k): (self_weight v'_i + sum_j v'_j) / (self_weight + |D_i|) [m/s, ENU].

    Args:
        neighbours: the v'_j(k) [m/s, ENU] received (at least one).
        own: v'_i(k) [m/s, ENU].
        self_weight: weight of ``own`` against each neighbour's (0 gives the paper's Eq. 5), >= 0.
    """
    total = self_weight * np.asarray(own, dtype=float) + np.sum(np.asarray(neighbours, dtype=float), axis=0)
    out = np.asarray(total / (self_weight + len(neighbours)), dtype=float)
    out[2] = 0.0
    return out


class RobustTracking:
    """The robust mode's state of one agent: the last detected ground offset.

    Args:
        centre_gain: gain of :func:`centre_return` [m/s per step per px], >= 0.
        rate_gain: gain of :func:`offset_rate_feedforward` [m/s per px], >= 0.
    """

    def __init__(self, *, centre_gain: float = CENTRE_GAIN, rate_gain: float = RATE_GAIN,
                 self_weight: float = SELF_WEIGHT) -> None:
        for name, value in (("centre_gain", centre_gain), ("rate_gain", rate_gain), ("self_weight", self_weight)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"RobustTracking.{name} must be finite and >= 0, got {value!r}")
        self._centre_gain = float(centre_gain)
        self._rate_gain = float(rate_gain)
        self.self_weight = float(self_weight)
        self._previous = np.zeros(3)  # the target starts at the image centre

    def increment(self, detected: bool, u: float, v: float, h_x: FloatArray, h_y: FloatArray) -> FloatArray:
        """Velocity increment [m/s, ENU, z = 0] of this step, added to Eq. 4's v'_i(k).

        Args:
            detected: whether the target was detected at this step (after the noise model).
            u, v: its position [px, centred] (ignored without a detection).
            h_x, h_y: ground directions of the image axes (ENU, z = 0).
        """
        if not detected:
            return np.zeros(3)
        offset = ground_offset(u, v, h_x, h_y)
        out = centre_return(offset, self._centre_gain) + offset_rate_feedforward(offset, self._previous,
                                                                                 self._rate_gain)
        self._previous = offset
        out[2] = 0.0
        return out
