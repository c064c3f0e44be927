"""``tracking: robust``: one fixed set of extensions of the paper's Eq. 4, for one agent (docs/EXPERIMENTS.md).

The paper's push (Eq. 3-4) acts only while |a| grows. Measured failure mechanisms (docs/EXPERIMENTS.md,
"Beyond the paper (d)"):

1. **Offset creep.** Once the target sits still off the image centre (|a| constant), nothing pushes it
   back: on T2 N = 10 the median offset grows from 3 px to 28 px while the ratio is still 1.0, and the
   next curve takes the target out of the image.
2. **No braking.** The push accelerates the formation while the offset grows and stops when it shrinks,
   so nothing slows the formation down when it has caught up: the formation speed swings between 0.9
   and 4.1 m/s around the target's 2.2-2.8 m/s (T2), and a growing gain (``gain_schedule: drift``)
   overshoots more.
3. **Lag in long turns.** The velocity follows a turning target only through new pushes; in a
   sustained turn the target drifts off centre until the push catches up.

The robust mode keeps Eq. 4 and adds, per step, to v'_i(k) (all from the agent's own image; no
ground truth, no global position):

- :func:`centre_return`: ``CENTRE_GAIN * g(k)``, an integral action on the image offset: a velocity
  increment along the offset's ground direction that acts as long as the target is off centre
  (answers 1 and, with the integral's memory of the turn, 3).
- :func:`offset_rate_feedforward`: ``RATE_GAIN * (g(k) - g(k_prev))``, the target's image velocity
  fed forward: its increments telescope, so its contribution to the velocity is proportional to the
  offset itself (a proportional term, the damping of the integral loop) and its noise never
  accumulates. It brakes when the offset shrinks (answers 2).

with g = u h_x + v h_y [px along ENU ground directions] (:func:`ground_offset`), (u, v) the detected
target position [px, centred image coordinates] and h_x, h_y the ground directions of the image axes
(Eq. 4's). Without a detection both terms are zero and the last offset is kept, so the next detection's
rate term is measured against it.

Linearised (g ~ e / s, s ~ 0.12-0.21 m/px the ground size of a pixel, e the target's offset from the
camera's aim point on the ground [m]), the formation velocity obeys
e'' + (RATE_GAIN / s) e' + (CENTRE_GAIN / (s dk)) e = target acceleration: a damped second-order loop.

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
