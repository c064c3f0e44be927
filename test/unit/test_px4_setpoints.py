"""Goals to PX4 setpoints, the goal a bridge streams between goals, and the geofence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_px4.core.setpoints import GoalStream, Setpoint, fenced, hold_setpoint, setpoint_of_goal
from flycam_world.core.world import DroneGoal, kept_goal

DK = 0.04


def _goal(x: float = 1.0, vx: float = 2.0) -> DroneGoal:
    return DroneGoal(position=np.array([x, 0.5, 0.2]), velocity=np.array([vx, 0.0, 0.0]),
                     heading=np.array([0.0, 1.0, 0.0]))


def test_a_goal_becomes_a_ned_setpoint_from_the_takeoff_point() -> None:
    origin = np.array([0.3, -0.1, -10.0])
    setpoint = setpoint_of_goal(_goal(), origin, fallback_yaw=1.0)
    assert np.allclose(setpoint.position_ned, [0.8, 0.9, -10.2])  # north 0.5, east 1.0, up 0.2
    assert np.allclose(setpoint.velocity_ned, [0.0, 2.0, 0.0])  # 2 m/s east
    assert setpoint.yaw == pytest.approx(0.0)  # heading north


def test_the_stream_moves_a_goal_on_from_the_time_it_is_due_then_holds() -> None:
    stream = GoalStream(DK)
    assert stream.current(0.0) is None and stream.silence(0.0) == math.inf
    goal = _goal()
    assert stream.on_goal(goal, step=10, due=100.04, now=100.0)  # due one period after its odometry's sample
    for now in (100.0, 100.04, 100.2, 100.5 - DK):
        current = stream.current(now)
        assert current is not None
        assert np.allclose(current.position, goal.position + goal.velocity * (now - 100.04))  # on the moving line
        assert np.allclose(current.velocity, goal.velocity)
    for seconds in (12, 13, 40):  # whole steps after its due time: what the worlds' kept goal flies
        now = 100.04 + seconds * DK
        expected = kept_goal(goal, seconds, DK)
        current = stream.current(now)
        assert current is not None
        assert np.allclose(current.position, expected.position) and np.allclose(current.velocity, expected.velocity)
    held = stream.current(100.04 + 40 * DK)
    assert held is not None and np.allclose(held.velocity, 0.0)
    assert held.position[0] == pytest.approx(1.0 + 2.0 * 12 * DK)  # moved on for 0.5 s (12 steps), then held


def test_older_goals_are_dropped_and_the_feed_forward_acceleration_is_the_velocity_rate() -> None:
    stream = GoalStream(DK)
    assert stream.on_goal(_goal(x=1.0, vx=2.0), step=20, due=50.0, now=50.0)
    assert not stream.on_goal(_goal(x=9.0), step=19, due=49.96, now=50.01)  # older than the freshest
    assert stream.stale == 1 and stream.step == 20
    assert stream.silence(50.02) == pytest.approx(0.01)  # a stale goal still says the agent is alive
    assert np.allclose(stream.acceleration_at(50.0), 0.0)
    for k in range(1, 30):  # the feed-forward velocity grows by 0.04 m/s per step: 1 m/s^2
        stream.on_goal(_goal(vx=2.0 + 0.04 * k), step=20 + k, due=50.0 + k * DK, now=50.0 + k * DK)
    assert np.allclose(stream.acceleration_at(50.0 + 29 * DK), [1.0, 0.0, 0.0], atol=1e-3)
    assert np.allclose(stream.acceleration_at(50.0 + 29 * DK + 0.6), 0.0)  # a held goal has none
    stream.on_goal(_goal(vx=9.0), step=60, due=60.0, now=60.0)  # 11 steps later: no rate from that gap
    assert np.allclose(stream.acceleration_at(60.0), 0.0)


def test_geofence_clamps_onto_the_circle_and_stops() -> None:
    origin = np.array([10.0, 10.0, -10.0])
    inside = Setpoint(position_ned=np.array([13.0, 14.0, -10.0]), velocity_ned=np.ones(3), yaw=0.5)
    assert fenced(inside, origin, 5.0) == (inside, False)
    outside = Setpoint(position_ned=np.array([16.0, 18.0, -11.0]), velocity_ned=np.ones(3), yaw=0.5)
    clamped, was = fenced(outside, origin, 5.0)
    assert was and np.allclose(clamped.position_ned, [13.0, 14.0, -11.0]) and np.allclose(clamped.velocity_ned, 0.0)
    assert fenced(outside, origin, 0.0) == (outside, False)  # no fence


def test_hold_and_bad_period() -> None:
    hold = hold_setpoint(np.array([1.0, 2.0, -3.0]), 0.7)
    assert np.allclose(hold.velocity_ned, 0.0) and hold.yaw == 0.7
    with pytest.raises(ValueError, match="control_period"):
        GoalStream(0.0)
