"""From flycam goals to PX4 trajectory setpoints, and what a bridge streams between goals (pure numpy).

A flycam goal (``flycam_msgs/Goal``, :class:`~flycam_world.core.world.DroneGoal`) is a position in the
drone's odometry frame (ENU, origin at take-off), a feed-forward velocity (ENU) and a desired body x
axis. PX4's ``TrajectorySetpoint`` takes the same three in its local NED frame: position, velocity,
yaw. :func:`setpoint_of_goal` converts one into the other; the take-off point ``origin_ned`` is where
the odometry frame sits in PX4's local frame.

Between goals (:class:`GoalStream`): the bridge streams the freshest goal the way the simulated worlds
fly a goal that is not renewed (docs/DESIGN.md, "Goals"; :func:`~flycam_world.core.world.kept_goal`):
a goal of step j, ``age`` control periods after its step, is moved on along its feed-forward velocity
(``x_g + v age dk``) for at most 0.5 s, then held with velocity 0. A goal's step is placed in wall
time when it arrives: the goal of step j that arrives while the mission clock is at step c is due at
``arrival - (c - j) dk``, so a goal that is already late when it comes is moved on from its own step.

Geofence (:func:`fenced`): no setpoint further than ``radius`` [m] horizontally from the take-off point
(clamped onto the fence, velocity 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_px4.core.frames import enu_to_ned, yaw_ned_of_heading
from flycam_world.core.world import DroneGoal, kept_goal

__all__ = ["GoalStream", "Setpoint", "fenced", "hold_setpoint", "setpoint_of_goal"]

_AGE_EPS = 1e-9  # a goal exactly one period old is one step old


@dataclass(frozen=True)
class Setpoint:
    """One PX4 trajectory setpoint (``px4_msgs/TrajectorySetpoint``).

    Attributes:
        position_ned: [m], PX4 local NED frame.
        velocity_ned: feed-forward velocity [m/s], NED axes.
        yaw: [rad], from north towards east, in [-pi, pi).
    """

    position_ned: FloatArray
    velocity_ned: FloatArray
    yaw: float


def setpoint_of_goal(goal: DroneGoal, origin_ned: FloatArray, fallback_yaw: float) -> Setpoint:
    """The PX4 setpoint of a flycam goal (odometry frame of a drone whose take-off point is ``origin_ned``
    [m, PX4 local NED]); a goal without a horizontal heading keeps ``fallback_yaw`` [rad, NED]."""
    return Setpoint(
        position_ned=np.asarray(origin_ned, dtype=float) + enu_to_ned(goal.position),
        velocity_ned=enu_to_ned(goal.velocity),
        yaw=yaw_ned_of_heading(goal.heading, fallback_yaw),
    )


def hold_setpoint(position_ned: FloatArray, yaw: float) -> Setpoint:
    """Hold ``position_ned`` [m, PX4 local NED] at yaw ``yaw`` [rad]: velocity 0."""
    return Setpoint(position_ned=np.asarray(position_ned, dtype=float).copy(), velocity_ned=np.zeros(3), yaw=float(yaw))


def fenced(setpoint: Setpoint, origin_ned: FloatArray, radius: float) -> tuple[Setpoint, bool]:
    """``setpoint`` kept within ``radius`` [m] horizontally of ``origin_ned``: (the setpoint, whether it was
    clamped). A clamped setpoint sits on the fence with velocity 0; ``radius`` <= 0 means no fence."""
    if radius <= 0.0:
        return setpoint, False
    origin = np.asarray(origin_ned, dtype=float)
    offset = setpoint.position_ned[:2] - origin[:2]
    distance = float(math.hypot(offset[0], offset[1]))
    if distance <= radius:
        return setpoint, False
    position = setpoint.position_ned.copy()
    position[:2] = origin[:2] + offset * (radius / distance)
    return Setpoint(position_ned=position, velocity_ned=np.zeros(3), yaw=setpoint.yaw), True


class GoalStream:
    """The freshest goal of one drone and the goal it stands for at any later time (module docstring).

    Args:
        control_period: dk [s].
    """

    def __init__(self, control_period: float) -> None:
        if not control_period > 0.0:
            raise ValueError(f"GoalStream: control_period must be > 0 s, got {control_period!r}")
        self.control_period = control_period
        self.goal: DroneGoal | None = None
        self.step = -1  # the freshest goal's step
        self.due = 0.0  # [s] wall time at which that goal's step began
        self.received = -math.inf  # [s] wall time the freshest goal arrived
        self.goals = 0
        self.stale = 0  # goals older than the freshest one (dropped)

    def on_goal(self, goal: DroneGoal, step: int, clock_step: int, now: float) -> bool:
        """Take the goal of ``step`` arriving at wall time ``now`` [s] while the mission clock is at
        ``clock_step``; False (dropped) when a goal of a later step is already in."""
        self.received = now  # whatever its step: the agent is alive
        if step < self.step:
            self.stale += 1
            return False
        self.goal = goal
        self.step = step
        self.due = now - max(0, clock_step - step) * self.control_period
        self.goals += 1
        return True

    def age_steps(self, now: float) -> int:
        """Whole control periods from the freshest goal's step to wall time ``now`` [s] (0 without a goal)."""
        if self.goal is None:
            return 0
        return max(0, math.floor((now - self.due) / self.control_period + _AGE_EPS))

    def current(self, now: float) -> DroneGoal | None:
        """The goal to fly at wall time ``now`` [s]: the freshest one, moved on (:func:`kept_goal`); None before
        the first goal."""
        if self.goal is None:
            return None
        return kept_goal(self.goal, self.age_steps(now), self.control_period)

    def silence(self, now: float) -> float:
        """[s] since the last goal arrived (inf before the first)."""
        return now - self.received
