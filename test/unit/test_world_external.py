"""ExternalWorld (drones flown elsewhere, e.g. PX4 SITL): poses in, the world's sensors and ground truth out;
and the host's hooks for it (bridges in the ready handshake, the clock before the world senses)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from flycam_agent.common.geometry import rot_z
from flycam_world.backends import make_external_world
from flycam_world.core.host import DISCOVERY_SETTLE_S, WorldHost
from flycam_world.core.se3 import RigidBodyState
from flycam_world.core.world import DroneGoal, WorldConfig, WorldObservation, formation_positions

N = 3


class Source:
    """A pose source the test moves (world frame)."""

    def __init__(self) -> None:
        self.poses: dict[int, RigidBodyState] = {}
        self.calls = 0

    def __call__(self) -> dict[int, RigidBodyState]:
        self.calls += 1
        out, self.poses = self.poses, {}
        return out


def _state(position: list[float], yaw: float = 0.0) -> RigidBodyState:
    return RigidBodyState(position=np.array(position, dtype=float), velocity=np.array([1.0, 0.0, 0.0]),
                          rotation=rot_z(yaw))


def _world(camera_mode: str = "projection", steps: int = 5) -> tuple[object, Source]:
    source = Source()
    config = WorldConfig(n_cameras=N, steps=steps, camera_mode=camera_mode, image_size=32)
    return make_external_world(config, source), source


def test_the_world_senses_the_reported_poses_and_keeps_the_last_one() -> None:
    world, source = _world()
    starts = formation_positions(N, 15.0, 10.0)
    truth = world.sense(images=False).ground_truth  # type: ignore[attr-defined]
    assert np.allclose(truth.drone_positions, starts)  # nothing reported yet: the start states
    world.apply({})  # type: ignore[attr-defined]
    source.poses = {2: _state([1.0, 12.0, 9.5], yaw=0.4)}
    seen = world.sense(images=False)  # type: ignore[attr-defined]
    assert np.allclose(seen.ground_truth.drone_positions[1], [1.0, 12.0, 9.5])
    assert np.allclose(seen.agents[2].odometry.position, np.array([1.0, 12.0, 9.5]) - starts[1])
    assert np.allclose(seen.agents[1].neighbours[2], np.array([1.0, 12.0, 9.5]) - starts[0])  # proximity sensor
    assert source.calls == 2  # polled once per step, however often the step is sensed
    world.sense(images=False)  # type: ignore[attr-defined]
    assert source.calls == 2
    world.apply({1: DroneGoal(position=np.array([50.0, 0.0, 0.0]), velocity=np.zeros(3),  # type: ignore[attr-defined]
                              heading=np.array([1.0, 0.0, 0.0]))})
    truth = world.sense(images=False).ground_truth  # type: ignore[attr-defined]
    assert np.allclose(truth.drone_positions[0], starts[0])  # a goal moves nothing: the drone is flown elsewhere
    assert np.allclose(truth.drone_positions[1], [1.0, 12.0, 9.5])  # no new report: last seen
    assert world.step == 2 and np.allclose(truth.target_position, world.trajectory.position[2])  # type: ignore[attr-defined]
    world.close()  # type: ignore[attr-defined]


def test_the_cameras_see_the_drones_where_they_are_reported() -> None:
    world, source = _world(camera_mode="rendered")
    first = world.sense().agents[1].image  # type: ignore[attr-defined]
    world.apply({})  # type: ignore[attr-defined]
    source.poses = {1: _state([14.0, 0.0, 9.0])}
    second = world.sense().agents[1].image  # type: ignore[attr-defined]
    assert first is not None and second is not None and first.shape == (32, 32, 3)
    assert not np.array_equal(first, second)  # drone 1's camera moved with its reported pose (and the target)
    pose = world.scene_pose()  # type: ignore[attr-defined]
    assert np.allclose(pose.drone_positions[0], [14.0, 0.0, 9.0])  # the pybullet body follows (drawn by others)
    assert np.allclose(pose.drone_positions[1], formation_positions(N, 15.0, 10.0)[1])  # unreported: its start
    world.close()  # type: ignore[attr-defined]


def test_a_pose_of_an_unknown_drone_is_an_error() -> None:
    world, source = _world()
    world.apply({})  # type: ignore[attr-defined]
    source.poses = {7: _state([0.0, 0.0, 10.0])}
    with pytest.raises(ValueError, match="unknown drones \\[7\\]"):
        world.sense(images=False)  # type: ignore[attr-defined]
    world.close()  # type: ignore[attr-defined]


class Port:
    def __init__(self) -> None:
        self.events: list[str] = []

    def publish_observation(self, observation: WorldObservation) -> None:
        self.events.append(f"observation {observation.step}")

    def publish_image(self, step: int, agent_id: int, image: NDArray[np.uint8]) -> None:
        raise AssertionError("projection mode")

    def goal_publishers(self, agent_id: int) -> int:
        return 1

    def log(self, level: str, message: str) -> None:
        self.events.append(f"{level}: {message}")


def test_the_host_waits_for_the_bridges_and_ticks_the_clock_before_sensing() -> None:
    world, source = _world()
    port = Port()

    def on_step(step: int) -> None:
        port.events.append(f"clock {step} (source polled {source.calls} times)")

    now = [0.0]
    host = WorldHost(world, port, lockstep=False, need_recorder=True, step_timeout=1.0, start_timeout=5.0,  # type: ignore[arg-type]
                     extra_ready=[f"fc{i}/px4_bridge" for i in range(1, N + 1)], on_step=on_step,
                     clock=lambda: now[0])
    now[0] = DISCOVERY_SETTLE_S
    for name in ("fc1", "fc2", "fc3", "recorder", "fc1/px4_bridge", "fc2/px4_bridge"):
        host.on_ready(name)
    assert not host.check_start() and host.missing() == ["fc3/px4_bridge"]
    host.on_ready("fc3/px4_bridge")
    assert host.check_start()
    host.free_tick()
    steps = [e for e in port.events if e.startswith(("clock", "observation"))]
    assert steps == ["clock 0 (source polled 0 times)", "observation 0", "clock 1 (source polled 1 times)",
                     "observation 1"]  # the clock of a step goes out before that step's poses are read
    world.close()  # type: ignore[attr-defined]


def test_a_start_lead_announces_step_0_and_starts_it_that_much_later() -> None:
    world, _source = _world()
    port = Port()
    now = [100.0]
    announced: list[float] = []
    settle = 100.0 + DISCOVERY_SETTLE_S
    host = WorldHost(world, port, lockstep=False, need_recorder=False, step_timeout=1.0,  # type: ignore[arg-type]
                     start_timeout=5.0, start_lead=3.5, announce_start=announced.append, clock=lambda: now[0])
    for i in range(1, N + 1):
        host.on_ready(f"fc{i}")
    now[0] = settle
    assert not host.check_start() and announced == [3.5] and host.start_at == settle + 3.5
    assert any("step 0 in 3.50 s" in event for event in port.events)
    now[0] = settle + 3.4
    assert not host.check_start() and not host.running
    now[0] = settle + 3.5
    assert host.check_start() and host.running and announced == [3.5]
    assert [e for e in port.events if e.startswith("observation")] == ["observation 0"]
    world.close()  # type: ignore[attr-defined]
