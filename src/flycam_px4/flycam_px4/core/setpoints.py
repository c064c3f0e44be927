"""From flycam goals to PX4 trajectory setpoints, and what a bridge streams between goals (pure numpy).

A flycam goal (``flycam_msgs/Goal``, :class:`~flycam_world.core.world.DroneGoal`) is a position in the
drone's odometry frame (ENU, origin at take-off), a feed-forward velocity (ENU) and a desired body x
axis. PX4's ``TrajectorySetpoint`` takes the same three in its local NED frame: position, velocity,
yaw. :func:`setpoint_of_goal` converts one into the other; the take-off point ``origin_ned`` is where
the odometry frame sits in PX4's local frame.

Between goals (:class:`GoalStream`): a goal says where the drone should be one control period after
the odometry it was computed from, and how fast it should move. The bridge streams it as a flight
controller keeps a trajectory setpoint, the way the simulated worlds fly a goal
(docs/DESIGN.md, "Goals"; :func:`~flycam_world.core.world.kept_goal`), but in continuous time: the
reference of a goal due at time ``t_g`` is ``x_g + v (t - t_g)`` with velocity ``v``, for up to 0.5 s
past ``t_g`` (in whole control periods, 0.48 s, as the worlds count it), then the point reached, held
(velocity 0): at whole steps after ``t_g`` exactly the worlds' kept goal. A goal is due one control period after the
*sample time* of the odometry it was computed from (the bridge knows it: it sent that odometry), so
the time the odometry and the goal spend on their way moves the reference on instead of leaving it
behind the vehicle, where PX4's position loop would pull back against the feed-forward velocity.

Geofence (:func:`fenced`): no setpoint further than ``radius`` [m] horizontally from the take-off point
(clamped onto the fence, velocity 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_px4.core.frames import enu_to_ned, yaw_ned_of_heading
from flycam_world.core.world import GOAL_EXTRAPOLATION_LIMIT_S, DroneGoal

__all__ = ["ACCELERATION_GAP_STEPS", "ACCELERATION_SMOOTHING", "GoalStream", "Setpoint", "fenced", "hold_setpoint",
           "setpoint_of_goal"]

ACCELERATION_SMOOTHING = 0.25
"""Weight of the newest goal in the exponential mean of the feed-forward velocity's rate of change."""
ACCELERATION_GAP_STEPS = 5
"""Goals further apart than this many steps give no rate (the mean starts again from 0)."""



@dataclass(frozen=True)
class Setpoint:
    """One PX4 trajectory setpoint (``px4_msgs/TrajectorySetpoint``).

    Attributes:
        position_ned: [m], PX4 local NED frame.
        velocity_ned: feed-forward velocity [m/s], NED axes.
        yaw: [rad], from north towards east, in [-pi, pi).
        acceleration_ned: feed-forward acceleration [m/s^2], NED axes; None: not given (the goals give
            none, as the simulated worlds' controllers take none).
    """

    position_ned: FloatArray
    velocity_ned: FloatArray
    yaw: float
    acceleration_ned: FloatArray | None = None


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
    """The freshest goal of one drone and the reference it stands for at any later time (module docstring).

    Args:
        control_period: dk [s].
    """

    def __init__(self, control_period: float) -> None:
        if not control_period > 0.0:
            raise ValueError(f"GoalStream: control_period must be > 0 s, got {control_period!r}")
        self.control_period = control_period
        self.goal: DroneGoal | None = None
        self.step = -1  # the freshest goal's step
        self.due = 0.0  # [s] wall time at which the freshest goal's position is due
        self.received = -math.inf  # [s] wall time the freshest goal arrived
        self.goals = 0
        self.stale = 0  # goals older than the freshest one (dropped)
        # [s] how long a goal is moved on: the worlds' limit in whole control periods (kept_goal)
        self.limit = math.floor(GOAL_EXTRAPOLATION_LIMIT_S / control_period + 1e-9) * control_period
        #: [m/s^2, ENU] the feed-forward velocity's rate of change over the last goals (exponential mean)
        self.acceleration = np.zeros(3)

    def on_goal(self, goal: DroneGoal, step: int, due: float, now: float) -> bool:
        """Take the goal of ``step`` arriving at wall time ``now`` [s], whose position is due at ``due`` [s];
        False (dropped) when a goal of a later step is already in."""
        self.received = now  # whatever its step: the agent is alive
        if step < self.step:
            self.stale += 1
            return False
        if self.goal is not None and 0 < step - self.step <= ACCELERATION_GAP_STEPS:
            rate = (goal.velocity - self.goal.velocity) / ((step - self.step) * self.control_period)
            self.acceleration = self.acceleration + ACCELERATION_SMOOTHING * (rate - self.acceleration)
        elif self.goal is not None:
            self.acceleration = np.zeros(3)
        self.goal = goal
        self.step = step
        self.due = due
        self.goals += 1
        return True

    def acceleration_at(self, now: float) -> FloatArray:
        """Feed-forward acceleration [m/s^2, ENU] at wall time ``now``: the goals' velocity rate of change while
        the freshest goal is moved on, 0 once it is held."""
        if self.goal is None or now - self.due >= self.limit:
            return np.zeros(3)
        return self.acceleration.copy()

    def current(self, now: float) -> DroneGoal | None:
        """The reference at wall time ``now`` [s] (module docstring); None before the first goal."""
        if self.goal is None:
            return None
        goal = self.goal
        age = now - self.due
        if age < self.limit:
            return DroneGoal(position=goal.position + goal.velocity * age, velocity=goal.velocity,
                             heading=goal.heading)
        return DroneGoal(position=goal.position + goal.velocity * self.limit, velocity=np.zeros(3),
                         heading=goal.heading)

    def silence(self, now: float) -> float:
        """[s] since the last goal arrived (inf before the first)."""
        return now - self.received
