"""The allowed values of every scenario parameter, in one table: what the Scenario, the agent's
:class:`~flycam_agent.core.agent.AgentConfig` and the world's
:class:`~flycam_world.core.world.WorldConfig` check, each with its own message prefix.

:func:`problem` says what is wrong with a value (``"must be >= 0 [m/s per step]"``) or returns
None; :func:`check` raises ``ValueError("Owner.name <problem>, got <value>")``. The checks that
involve two values (``neighbours`` against ``n_cameras``, ``gain_alpha_max`` against ``alpha``,
``altitude`` against ``target_size``) are functions here too, so no rule is written twice.

Pure Python: no numpy, no rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flycam_agent.common.contract import (
    CAMERA_MODES,
    CAMERA_MOUNTS,
    GAIN_SCHEDULES,
    HEADING_MODES,
    LOST_STRATEGIES,
    MIN_RING_SIZE,
    TAKEOFF_YAWS,
    TRACKING_MODES,
)

__all__ = ["BOUNDS", "Bound", "altitude_problem", "check", "gain_alpha_max_problem", "neighbours_problem", "problem"]


@dataclass(frozen=True)
class Bound:
    """The allowed values of one parameter.

    Attributes:
        kind: ``int``, ``float`` or ``str``.
        low, high: inclusive bounds (None: unbounded); ``low_open``/``high_open`` make them strict.
        choices: the allowed strings (``kind`` str).
        unit: shown after the bound, e.g. "m/s per step".
        note: why, shown after the unit.
    """

    kind: type
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    note: str = ""

    def describe(self, *, wrong_type: bool = False) -> str:
        """``must be ...`` of this bound ("an integer" when an int parameter got something else)."""
        if self.kind is str:
            return f"must be one of {self.choices}"
        what = "an integer " if self.kind is int and wrong_type else ""
        if self.low is not None and self.high is not None:
            text = (f"must be {what}in {'(' if self.low_open else '['}{_num(self.low)}, "
                    f"{_num(self.high)}{')' if self.high_open else ']'}")
        elif self.low is not None:
            text = f"must be {what}{'>' if self.low_open else '>='} {_num(self.low)}"
        elif self.high is not None:
            text = f"must be {what}{'<' if self.high_open else '<='} {_num(self.high)}"
        else:
            text = f"must be {what or 'a finite number'}".rstrip()
        if self.unit:
            text += f" [{self.unit}]"
        if self.note:
            text += f" ({self.note})"
        return text


def _num(value: float) -> str:
    if value == math.pi:
        return "pi"
    return str(int(value)) if float(value).is_integer() else str(value)


def _unit_interval() -> Bound:
    return Bound(float, low=0.0, high=1.0)


BOUNDS: dict[str, Bound] = {
    "n_cameras": Bound(int, low=MIN_RING_SIZE, note="the circle rule needs two neighbours"),
    "formation_radius": Bound(float, low=0.0, low_open=True, unit="m"),
    "altitude": Bound(float, low=0.0, low_open=True, unit="m"),
    "start_speed": Bound(float, low=0.0, unit="m/s"),
    "alpha": Bound(float, low=0.0, unit="m/s per step"),
    "tau_a": Bound(int, low=1, unit="steps"),
    "epsilon": Bound(float, low=0.0, unit="m"),
    "sigma_m": Bound(float, low=0.0, low_open=True, unit="px^2"),
    "noise_pn": _unit_interval(),
    "miss_pm": _unit_interval(),
    "seed": Bound(int, low=0),
    "camera_mode": Bound(str, choices=CAMERA_MODES),
    "heading_mode": Bound(str, choices=HEADING_MODES),
    "camera_mount": Bound(str, choices=CAMERA_MOUNTS),
    "takeoff_yaw": Bound(str, choices=TAKEOFF_YAWS),
    "gain_schedule": Bound(str, choices=GAIN_SCHEDULES),
    "lost_strategy": Bound(str, choices=LOST_STRATEGIES),
    "tracking": Bound(str, choices=TRACKING_MODES),
    "image_size": Bound(int, low=1, unit="px"),
    "angle_of_view": Bound(float, low=0.0, high=math.pi, low_open=True, high_open=True, unit="rad"),
    "control_period": Bound(float, low=0.0, low_open=True, unit="s"),
    "physics_substeps": Bound(int, low=1),
    "neighbours": Bound(int, low=2),
    "proximity_noise": Bound(float, low=0.0, unit="m"),
    "odometry_drift": Bound(float, low=0.0, unit="m/sqrt(s)"),
    "target_size": Bound(float, low=0.0, low_open=True, unit="m"),
    "steps": Bound(int, low=0, note="0 = the whole trajectory"),
    "step_timeout": Bound(float, low=0.0, low_open=True, unit="s"),
    "share_timeout": Bound(float, low=0.0, low_open=True, unit="s"),
    "share_loss": _unit_interval(),
    "image_loss": _unit_interval(),
    "gain_alpha_max": Bound(float, low=0.0, unit="m/s per step"),
    "gain_drift_steps": Bound(int, low=1),
    "lost_push_steps": Bound(int, low=1),
    "blackout_start": Bound(int, low=0),
    "blackout_steps": Bound(int, low=0),
    "blackout_agents": Bound(int, low=0),
}
"""Parameter name -> its allowed values (the Scenario's fields that have a range or a set of values)."""


def problem(name: str, value: Any) -> str | None:
    """What is wrong with ``value`` for parameter ``name`` (``"must be ..."``), or None if it is allowed."""
    bound = BOUNDS[name]
    if bound.kind is str:
        return None if isinstance(value, str) and value in bound.choices else bound.describe()
    if bound.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return bound.describe(wrong_type=True)
        number = float(value)
    else:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be a number" + (f" [{bound.unit}]" if bound.unit else "")
        number = float(value)
        if not math.isfinite(number):
            return "must be a finite number"
    if bound.low is not None and (number <= bound.low if bound.low_open else number < bound.low):
        return bound.describe()
    if bound.high is not None and (number >= bound.high if bound.high_open else number > bound.high):
        return bound.describe()
    return None


def check(owner: str, name: str, value: Any) -> None:
    """Raise ``ValueError("<owner>.<name> <problem>, got <value>")`` when ``value`` is not allowed."""
    text = problem(name, value)
    if text is not None:
        raise ValueError(f"{owner}.{name} {text}, got {value!r}")


def neighbours_problem(neighbours: int, n_cameras: int) -> str | None:
    """The neighbour graph: k nearest on the ring, k even, 2 <= k < N."""
    if neighbours % 2 or neighbours < 2 or neighbours >= n_cameras:
        return f"must be even, >= 2 and < n_cameras ({n_cameras})"
    return None


def gain_alpha_max_problem(gain_alpha_max: float, alpha: float) -> str | None:
    """The gain schedule's largest gain is at least the paper's alpha."""
    return None if gain_alpha_max >= alpha else f"must be >= alpha ({alpha}) [m/s per step]"


def altitude_problem(altitude: float, target_size: float) -> str | None:
    """The drones fly above the target."""
    return None if altitude > target_size else f"must be above the target (size {target_size!r} m)"
