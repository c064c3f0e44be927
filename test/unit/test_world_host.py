"""WorldHost, the pure world side of the contract, on the kinematic world with a recording port:
lockstep waits for every goal, free-running flies whatever is in, counts the late goals and flies a
late goal moved on from its own step; and how a world flies a kept goal (kept_goal)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from flycam_world.core.host import DISCOVERY_SETTLE_S, WorldHost, _ranges
from flycam_world.core.world import GOAL_EXTRAPOLATION_LIMIT_S, DroneGoal, WorldConfig, WorldObservation, kept_goal
from flycam_world.kinematic.world import KinematicWorld

N = 3
STEPS = 6
DK = 0.04


class RecordingPort:
    """A WorldPort that keeps what the host published and logged."""

    def __init__(self) -> None:
        self.published: list[int] = []
        self.logs: list[tuple[str, str]] = []

    def publish_observation(self, observation: WorldObservation) -> None:
        self.published.append(observation.step)

    def publish_image(self, step: int, agent_id: int, image: NDArray[np.uint8]) -> None:
        raise AssertionError("projection mode publishes no image")

    def goal_publishers(self, agent_id: int) -> int:
        return 1

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))


def _host(lockstep: bool) -> tuple[WorldHost, RecordingPort]:
    world = KinematicWorld(WorldConfig(n_cameras=N, steps=STEPS, camera_mode="projection"))
    port = RecordingPort()
    now = [100.0]
    host = WorldHost(world, port, lockstep=lockstep, need_recorder=False, step_timeout=1.0, start_timeout=5.0,
                     clock=lambda: now[0])
    for i in range(1, N + 1):
        host.on_ready(f"fc{i}")
    assert not host.check_start()  # everybody is ready, but the graph has not settled yet
    now[0] += DISCOVERY_SETTLE_S
    assert host.check_start()
    return host, port


def _goal(host: WorldHost, agent: int, step: int) -> bool:
    seen = host.world.sense(images=False).agents[agent].odometry
    return host.on_goal(agent, agent, step, seen.position, np.zeros(3), np.zeros(3))


def test_lockstep_flies_a_step_only_when_every_goal_is_in() -> None:
    host, port = _host(lockstep=True)
    assert _goal(host, 1, 0) and _goal(host, 2, 0)
    assert host.world.step == 0 and port.published == [0]
    assert _goal(host, 3, 0)
    assert host.world.step == 1 and port.published == [0, 1]
    assert host.late_goals == {} and host.rejected == 0


def test_free_running_counts_late_goals_per_step_and_drone() -> None:
    host, port = _host(lockstep=False)
    assert _goal(host, 1, 0) and _goal(host, 2, 0) and _goal(host, 3, 0)
    host.free_tick()  # step 0: every goal in
    assert _goal(host, 1, 1)
    host.free_tick()  # step 1: drones 2 and 3 late
    assert not _goal(host, 2, 1)  # arrives after step 1 was flown: dropped, not an error
    assert host.late_arrivals == 1 and host.rejected == 0
    assert not any(level == "error" for level, _ in port.logs)
    for _ in range(STEPS - 2):
        host.free_tick()  # steps 2..5: nobody answers
    assert host.finished and port.published == list(range(STEPS))
    assert host.late_goals == {1: (2, 3), 2: (1, 2, 3), 3: (1, 2, 3), 4: (1, 2, 3), 5: (1, 2, 3)}
    summary = [message for _, message in port.logs if message.startswith("free-running: late goals")]
    assert summary == ["free-running: late goals at 5 of 6 steps, 14 of 18 drone-steps (1 arrived after their "
                       "step); per drone 1: 4, 2: 5, 3: 5; steps 1-5"]


def test_free_running_still_rejects_bad_goals() -> None:
    host, port = _host(lockstep=False)
    host.free_tick()
    nan = np.array([np.nan, 0.0, 0.0])
    assert not host.on_goal(1, 1, 0, nan, np.zeros(3), np.zeros(3))  # late, but bad: an error, not late
    assert not host.on_goal(2, 3, 1, np.zeros(3), np.zeros(3), np.zeros(3))  # wrong sender
    assert host.rejected == 2 and host.late_arrivals == 0
    assert sum(level == "error" for level, _ in port.logs) == 2


@pytest.mark.parametrize(("steps", "text"), [
    ([], "none"), ([4], "4"), ([0, 1, 2, 7, 9, 10], "0-2, 7, 9-10"), ([3, 5], "3, 5"),
])
def test_step_ranges(steps: list[int], text: str) -> None:
    assert _ranges(steps) == text


def test_a_late_goal_is_flown_at_the_next_step_moved_on_from_its_own_step() -> None:
    host, _port = _host(lockstep=False)
    host.free_tick()  # step 0: nobody answered, every drone flies its start goal
    position, velocity = np.array([0.5, 0.2, 0.1]), np.array([3.0, -1.0, 0.0])
    late = host.on_goal(1, 1, 0, position, velocity, np.array([1.0, 0.0, 0.0]))  # step 0's goal, after step 0
    assert not late and host.late_arrivals == 1
    assert _goal(host, 2, 1)  # drone 2 is on time for step 1
    host.free_tick()  # step 1: drone 1 flies its step-0 goal, one step on
    assert host.late_goals[1] == (1, 3)
    world = host.world
    seen = world.sense(images=False).agents[1].odometry  # the kinematic world (lag 0) lands on the goal
    np.testing.assert_allclose(seen.position, position + velocity * DK, atol=1e-12)


def test_a_kept_goal_moves_on_along_its_velocity_then_holds() -> None:
    goal = DroneGoal(position=np.array([1.0, 2.0, 0.0]), velocity=np.array([4.0, 0.0, -1.0]),
                     heading=np.array([0.0, 1.0, 0.0]))
    assert kept_goal(goal, 0, DK) is goal
    three = kept_goal(goal, 3, DK)
    np.testing.assert_allclose(three.position, [1.0 + 4.0 * 3 * DK, 2.0, -3 * DK])
    np.testing.assert_array_equal(three.velocity, goal.velocity)
    limit = int(GOAL_EXTRAPOLATION_LIMIT_S / DK + 1e-9)
    for age in (limit, limit + 40):
        held = kept_goal(goal, age, DK)
        np.testing.assert_allclose(held.position, [1.0 + 4.0 * limit * DK, 2.0, -limit * DK])
        np.testing.assert_array_equal(held.velocity, np.zeros(3))
        np.testing.assert_array_equal(held.heading, goal.heading)


def test_a_world_flies_a_kept_goal_on_and_rejects_a_goal_step_from_the_future() -> None:
    world = KinematicWorld(WorldConfig(n_cameras=N, steps=40, camera_mode="projection"))
    position, velocity = np.array([0.3, 0.0, 0.0]), np.array([2.0, 1.0, 0.0])
    world.apply({1: DroneGoal(position=position, velocity=velocity, heading=np.array([1.0, 0.0, 0.0]))})
    for age in range(1, 30):
        world.apply({})
        expected = kept_goal(world.goal(1), age, DK).position
        np.testing.assert_allclose(world.sense(images=False).agents[1].odometry.position, expected, atol=1e-12)
    with pytest.raises(ValueError, match="goal step 99"):
        world.apply({1: world.goal(1)}, goal_steps={1: 99})


def test_a_late_goal_older_than_the_goal_flown_is_ignored() -> None:
    world = KinematicWorld(WorldConfig(n_cameras=N, steps=10, camera_mode="projection"))
    heading = np.array([1.0, 0.0, 0.0])
    newer = DroneGoal(position=np.array([0.2, 0.0, 0.0]), velocity=np.zeros(3), heading=heading)
    older = DroneGoal(position=np.array([-5.0, 0.0, 0.0]), velocity=np.zeros(3), heading=heading)
    world.apply({})
    world.apply({1: newer})  # given for step 1
    world.apply({1: older}, goal_steps={1: 0})  # a goal of step 0 that came only now
    assert world.goal(1) is newer
    np.testing.assert_allclose(world.sense(images=False).agents[1].odometry.position, newer.position, atol=1e-12)


def test_a_duplicate_seen_while_the_graph_settles_refuses_the_start() -> None:
    world = KinematicWorld(WorldConfig(n_cameras=N, steps=STEPS, camera_mode="projection"))
    port = RecordingPort()
    now = [0.0]
    counts = {1: 1, 2: 1, 3: 1}
    port.goal_publishers = lambda agent_id: counts[agent_id]  # type: ignore[method-assign]
    host = WorldHost(world, port, lockstep=True, need_recorder=False, step_timeout=1.0, start_timeout=5.0,
                     clock=lambda: now[0])
    for i in range(1, N + 1):
        host.on_ready(f"fc{i}")
    assert not host.check_start()
    now[0] = 0.6
    counts[2] = 2  # a second process publishing drone 2's goal shows up in the graph
    assert not host.check_start() and host.finished and host.exit_code == 1
    assert any("duplicate agent ids [2]" in message for _, message in port.logs)
