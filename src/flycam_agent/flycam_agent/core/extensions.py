"""Options beyond the paper for one agent (docs/EXPERIMENTS.md), all off by default.

- **Multi-phase mapping** (``gain_schedule = "drift"``), the paper's suggestion for the start-speed
  failures of its Fig. 9: "multiple mapping functions M(k), with different parameters ... more
  sensitive at initialisation and a subsequent smoother reaction for steady target tracking".
  The standard Eq. 3-4 push only acts while |a| grows, so a target that keeps sitting far from
  the image centre (the formation is too slow or too fast) gets no correction once |a| stops
  growing. :class:`GainSchedule` counts the consecutive detected steps with m >= ``DRIFT_GAIN_M``
  (Eq. 1). After ``drift_steps`` of them the agent is *drifting* and the gain alpha of Eq. 4 grows
  by ``GAIN_GROWTH`` per step up to ``alpha_max``; when the target is near the centre
  (m < ``CENTRE_GAIN_M``) the gain shrinks by the same factor back to alpha; in between it is
  kept. Eq. 3's gate stays: it is the only damping of the loop (pushing on the offset alone, without
  the gate, made the formation overshoot: LT N=6 hold, mean view ratio 0.36-0.56 against 0.97-1.0).
- **Lost-target memory** (``lost_strategy = "last_direction"``): no global position is needed, only
  the agent's own image. The agent remembers the ground direction of its last detection's push
  a_x h_x + a_y h_y (where the target was when it was last seen) and, while it does not detect the
  target, keeps pushing along it with gain alpha for at most ``lost_push_steps`` steps. (Keeping
  the formation velocity is what the paper's agent already does: without a detection
  v'_i(k) = v_i(k-1), the consensus of its neighbours.)
- **Forced loss** (``blackout_steps > 0``): for steps ``blackout_start .. blackout_start +
  blackout_steps - 1`` every detection of the affected agents is dropped (p_m = 1), to measure
  recovery.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math

import numpy as np

from flycam_agent.common.contract import GAIN_SCHEDULES, LOST_STRATEGIES
from flycam_agent.common.geometry import FloatArray

__all__ = [
    "CENTRE_GAIN_M",
    "DRIFT_GAIN_M",
    "GAIN_GROWTH",
    "GAIN_SCHEDULES",
    "LOST_STRATEGIES",
    "GainSchedule",
    "LostTargetMemory",
    "blackout_active",
    "gated_push",
    "ungated_push",
]

DRIFT_GAIN_M = 0.5
"""Eq. 1 gain m at or above which the target counts as far from the centre (|x~| >= ~8.3 px at Sigma_m = 50)."""

CENTRE_GAIN_M = 0.1
"""Eq. 1 gain m below which the target counts as centred (|x~| < ~3.2 px at Sigma_m = 50)."""

GAIN_GROWTH = 1.05
"""Factor per step by which the scheduled gain grows while drifting and shrinks near the centre."""


def gated_push(
    a_x: float, a_y: float, da_x: float, da_y: float, h_x: FloatArray, h_y: FloatArray
) -> FloatArray:
    """The bracket of Eq. 4: a_x [da_x > 0] h_x + a_y [da_y > 0] h_y, shape (3,), ENU, z = 0."""
    push = np.zeros(3)
    if da_x > 0.0:
        push += a_x * h_x
    if da_y > 0.0:
        push += a_y * h_y
    return push


def ungated_push(a_x: float, a_y: float, h_x: FloatArray, h_y: FloatArray) -> FloatArray:
    """a_x h_x + a_y h_y without the Eq. 3 gate, shape (3,), ENU, z = 0."""
    return np.asarray(a_x * h_x + a_y * h_y, dtype=float)


class GainSchedule:
    """The drift-triggered multi-phase gain of one agent (see the module docstring).

    Args:
        alpha: base gain of Eq. 4 [m/s per step], >= 0 (the gain never goes below it).
        alpha_max: largest gain [m/s per step], >= alpha.
        drift_steps: consecutive far-off-centre detections before the drift phase, integer >= 1.
    """

    def __init__(self, *, alpha: float, alpha_max: float, drift_steps: int) -> None:
        if not (math.isfinite(alpha) and alpha >= 0.0):
            raise ValueError(f"alpha must be finite and >= 0 [m/s per step], got {alpha!r}")
        if not (math.isfinite(alpha_max) and alpha_max >= alpha):
            raise ValueError(f"alpha_max must be finite and >= alpha ({alpha}) [m/s per step], got {alpha_max!r}")
        if isinstance(drift_steps, bool) or not isinstance(drift_steps, int) or drift_steps < 1:
            raise ValueError(f"drift_steps must be an integer >= 1, got {drift_steps!r}")
        self._alpha = float(alpha)
        self._alpha_max = float(alpha_max)
        self._drift_steps = drift_steps
        self._gain = float(alpha)
        self._far_count = 0

    @property
    def gain(self) -> float:
        """The current gain [m/s per step]."""
        return self._gain

    @property
    def drifting(self) -> bool:
        """True while the target has been far from the centre for ``drift_steps`` detections in a row."""
        return self._far_count >= self._drift_steps

    def update(self, detected: bool, a_x: float, a_y: float) -> float:
        """Advance one step with the Eq. 2 thrusts (a_x, a_y) of this step (0 without detection).

        Returns:
            the gain [m/s per step] for this step's Eq. 4. Without a detection the count restarts
            and the gain is kept.
        """
        if not (math.isfinite(a_x) and math.isfinite(a_y)):
            raise ValueError(f"the Eq. 2 thrusts must be finite, got ({a_x!r}, {a_y!r})")
        if not detected:
            self._far_count = 0
            return self._gain
        m = max(abs(a_x), abs(a_y))  # Eq. 2: |a_x| = |a_y| = m unless u or v is exactly 0
        if m >= DRIFT_GAIN_M:
            self._far_count += 1
        else:
            self._far_count = 0
        if self.drifting:
            self._gain = min(self._alpha_max, max(self._gain, self._alpha) * GAIN_GROWTH)
        elif m < CENTRE_GAIN_M:
            self._gain = max(self._alpha, self._gain / GAIN_GROWTH)
        return self._gain


class LostTargetMemory:
    """Where the target was last seen, as a ground direction, and how long it has been lost.

    Args:
        max_steps: steps after the loss during which :meth:`push` is non-zero, integer >= 1.
    """

    def __init__(self, *, max_steps: int) -> None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        self._max_steps = max_steps
        self._direction = np.zeros(3)
        self._lost_steps = 0

    @property
    def lost_steps(self) -> int:
        """Consecutive steps without a detection (0 while detected)."""
        return self._lost_steps

    def seen(self, push: FloatArray) -> None:
        """A detection: remember its ungated push a_x h_x + a_y h_y (ENU, z = 0) if it is non-zero."""
        if np.any(push):
            self._direction = np.asarray(push, dtype=float).copy()
        self._lost_steps = 0

    def push(self) -> FloatArray:
        """No detection at this step: the remembered push while lost for <= max_steps steps, else zero."""
        self._lost_steps += 1
        if self._lost_steps > self._max_steps:
            return np.zeros(3)
        return self._direction.copy()


def blackout_active(step: int, agent_id: int, *, start: int, steps: int, agents: int) -> bool:
    """True if the forced loss covers ``step`` for ``agent_id``.

    Args:
        step: k.
        agent_id: the agent's id (1..N in flycam).
        start: first blacked-out step.
        steps: number of blacked-out steps (0 = never).
        agents: agents 1..agents are blacked out; 0 = every agent.
    """
    if steps <= 0 or not start <= step < start + steps:
        return False
    return agents == 0 or agent_id <= agents
