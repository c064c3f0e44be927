"""World: Eq. 11 placement, camera mounting, sensors, goals, stepping, determinism, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.geometry import project_points, quat_to_matrix, yaw_of
from flycam_world.core.scene import DroneGoal, World, WorldConfig, formation_positions
from flycam_world.core.sensors import SensorNoise, proximity_readings

DK = 0.04


def _straight_goals(world: World, speed: float = 2.0) -> dict[int, DroneGoal]:
    """Goals that keep every drone flying at ``speed`` along +x with its current goal heading."""
    obs = world.sense()
    v = np.array([speed, 0.0, 0.0])
    return {
        i: DroneGoal(position=a.odometry.position + v * DK, velocity=v, heading=world.goal(i).heading)
        for i, a in obs.agents.items()
    }


def test_takeoff_yaw_target_faces_the_centre() -> None:
    with World(WorldConfig(n_cameras=6, camera_mode="projection", takeoff_yaw="target")) as world:
        gt = world.sense().ground_truth
        for idx, i in enumerate(gt.agent_ids):
            rotation = quat_to_matrix(gt.drone_orientations[idx])
            towards_centre = -gt.drone_positions[idx, :2] / np.linalg.norm(gt.drone_positions[idx, :2])
            np.testing.assert_allclose(rotation[:2, 0], towards_centre, atol=1e-12)
            projection = world.sense().agents[i].projection
            # the ideal detector's centroid is within 0.1 px of the optical axis (perspective of the cube)
            assert projection is not None and abs(projection.u) < 0.1 and abs(projection.v) < 0.1


def test_formation_positions_eq11() -> None:
    pos = formation_positions(8, 15.0, 10.0)
    for i in range(1, 9):
        angle = 2.0 * math.pi * (i - 1) / 8
        np.testing.assert_allclose(pos[i - 1], [15.0 * math.cos(angle), 15.0 * math.sin(angle), 10.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2], axis=1), 15.0)


@pytest.mark.parametrize("n", [6, 12])
def test_world_start_state(n: int) -> None:
    with World(WorldConfig(n_cameras=n, camera_mode="projection")) as world:
        obs = world.sense()
        gt = obs.ground_truth
        assert gt.step == 0 and gt.time == 0.0
        assert gt.agent_ids == tuple(range(1, n + 1))
        np.testing.assert_allclose(gt.drone_positions, formation_positions(n, 15.0, 10.0), atol=1e-12)
        np.testing.assert_allclose(gt.odom_origins, gt.drone_positions, atol=0)
        np.testing.assert_allclose(gt.drone_velocities, np.tile([2.0, 0.0, 0.0], (n, 1)), atol=1e-12)
        np.testing.assert_allclose(gt.target_position, [0.0, 0.0, 0.5])
        np.testing.assert_allclose(gt.target_velocity, [3.0, 0.0, 0.0])
        assert gt.focal_length_px == pytest.approx(153.884, abs=1e-3)
        for idx, i in enumerate(gt.agent_ids):
            rotation = quat_to_matrix(gt.drone_orientations[idx])
            # level, body x along the start velocity (+x): takeoff_yaw "velocity", the default
            np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
            np.testing.assert_allclose(rotation[:2, 0], [1.0, 0.0], atol=1e-12)
            agent = obs.agents[i]
            # R_c points the optical axis at the target: the target centre projects to (0, 0) at k = 0 and
            # the ideal detector's silhouette centroid is within 0.1 px of it
            assert agent.projection is not None and agent.image is None
            assert agent.projection.detected
            assert abs(agent.projection.u) < 0.1 and abs(agent.projection.v) < 0.1
            centre, _ = project_points(gt.target_position, gt.drone_positions[idx], gt.camera_rotations[idx],
                                       gt.focal_length_px)
            np.testing.assert_allclose(centre[0], [0.0, 0.0], atol=1e-9)
            np.testing.assert_allclose(rotation @ agent.camera_mounting, gt.camera_rotations[idx], atol=1e-12)
            np.testing.assert_allclose(
                quat_to_matrix(gt.camera_orientations[idx]), gt.camera_rotations[idx], atol=1e-12
            )
            # odometry origin at take-off
            np.testing.assert_array_equal(agent.odometry.position, np.zeros(3))
            np.testing.assert_allclose(agent.odometry.linear_velocity, [2.0, 0.0, 0.0], atol=1e-12)


def test_proximity_exact_and_odometry_relative_after_flight() -> None:
    with World(WorldConfig(n_cameras=6, camera_mode="projection", trajectory="ST")) as world:
        for _ in range(15):
            world.apply(_straight_goals(world, speed=2.5))
        obs = world.sense()
        gt = obs.ground_truth
        pos = {i: gt.drone_positions[idx] for idx, i in enumerate(gt.agent_ids)}
        for idx, i in enumerate(gt.agent_ids):
            agent = obs.agents[i]
            assert tuple(agent.neighbours) == ((i - 2) % 6 + 1, i % 6 + 1)
            for j, r_ij in agent.neighbours.items():
                np.testing.assert_array_equal(r_ij, pos[j] - pos[i])
            np.testing.assert_array_equal(agent.odometry.position, gt.drone_positions[idx] - gt.odom_origins[idx])
            np.testing.assert_allclose(agent.odometry.linear_velocity, gt.drone_velocities[idx], atol=0)
            np.testing.assert_array_equal(agent.odometry.orientation, gt.drone_orientations[idx])
        assert gt.step == 15 and gt.time == pytest.approx(15 * DK)
        np.testing.assert_allclose(gt.target_position[:2], world.trajectory.position[15, :2])


def test_proximity_readings_function() -> None:
    positions = {1: np.array([0.0, 0.0, 10.0]), 2: np.array([3.0, 4.0, 10.0]), 3: np.array([-1.0, 0.0, 9.0])}
    out = proximity_readings(1, positions, (3, 2), {2: np.array([0.1, 0.0, 0.0])})
    assert list(out) == [3, 2]
    np.testing.assert_array_equal(out[3], [-1.0, 0.0, -1.0])
    np.testing.assert_array_equal(out[2], [3.1, 4.0, 0.0])
    with pytest.raises(ValueError, match="itself"):
        proximity_readings(1, positions, (1,))
    with pytest.raises(ValueError, match="neighbour 4"):
        proximity_readings(1, positions, (4,))


def test_sensor_noise_seeded_fixed_order() -> None:
    nmap = {1: (2, 3), 2: (1, 3), 3: (1, 2)}
    a = SensorNoise(4, nmap, proximity_std=0.5, drift_std=0.2, control_period=DK)
    b = SensorNoise(4, nmap, proximity_std=0.5, drift_std=0.2, control_period=DK)
    c = SensorNoise(5, nmap, proximity_std=0.5, drift_std=0.2, control_period=DK)
    np.testing.assert_array_equal(a.drift(1), np.zeros(3))  # no drift at take-off
    for _ in range(30):
        a.advance()
        b.advance()
        c.advance()
    for i in nmap:
        np.testing.assert_array_equal(a.drift(i), b.drift(i))
        for j in nmap[i]:
            np.testing.assert_array_equal(a.proximity_noise(i)[j], b.proximity_noise(i)[j])
    assert not np.allclose(a.drift(1), c.drift(1))
    # the draws do not depend on the std: the same unit normals scaled
    d = SensorNoise(4, nmap, proximity_std=1.0, drift_std=0.4, control_period=DK)
    for _ in range(30):
        d.advance()
    np.testing.assert_allclose(d.drift(2), 2.0 * a.drift(2), rtol=1e-12)
    np.testing.assert_allclose(d.proximity_noise(3)[1], 2.0 * a.proximity_noise(3)[1], rtol=1e-12)


def test_noisy_sensors_in_world() -> None:
    config = WorldConfig(n_cameras=6, camera_mode="projection", proximity_noise=0.2, odometry_drift=0.1, steps=20)
    with World(config) as world:
        obs0 = world.sense()
        np.testing.assert_array_equal(obs0.agents[1].odometry.position, np.zeros(3))
        for _ in range(10):
            world.apply({})
        obs = world.sense()
        gt = obs.ground_truth
        errors = []
        for idx, i in enumerate(gt.agent_ids):
            truth = gt.drone_positions[idx] - gt.odom_origins[idx]
            drift = obs.agents[i].odometry.position - truth
            assert 0.0 < np.linalg.norm(drift) < 1.0
            for j, r_ij in obs.agents[i].neighbours.items():
                errors.append(r_ij - (gt.drone_positions[j - 1] - gt.drone_positions[idx]))
        assert 0.05 < float(np.std(errors)) < 0.5


def test_missing_goal_keeps_last_and_unknown_ids_raise() -> None:
    with World(WorldConfig(n_cameras=4, camera_mode="projection", steps=10)) as world:
        first = _straight_goals(world)
        world.apply(first)
        world.apply({1: first[1]})
        assert world.goal(2) is first[2]
        with pytest.raises(ValueError, match=r"unknown agent ids \[9\]"):
            world.apply({9: first[1]})
        with pytest.raises(ValueError, match="DroneGoal"):
            world.apply({1: "up"})  # type: ignore[dict-item]


def test_sense_is_cached_per_step_and_done_stops_apply() -> None:
    with World(WorldConfig(n_cameras=3, camera_mode="projection", steps=3)) as world:
        assert world.sense() is world.sense()
        for _ in range(3):
            assert not world.done
            world.apply({})
        assert world.done and world.step == 3
        assert world.sense().step == 3
        with pytest.raises(RuntimeError, match="over"):
            world.apply({})
    with pytest.raises(RuntimeError, match="closed"):
        world.sense()
    world.close()  # idempotent


def test_full_length_and_explicit_neighbour_map() -> None:
    with World(
        WorldConfig(n_cameras=4, camera_mode="projection"), neighbour_map={1: (3,), 2: (4,), 3: (1,), 4: (2,)}
    ) as w:
        assert w.total_steps == 200
        assert tuple(w.sense().agents[1].neighbours) == (3,)
    with pytest.raises(ValueError, match="no entry for agent 4"):
        World(WorldConfig(n_cameras=4, camera_mode="projection"), neighbour_map={1: (2,), 2: (1,), 3: (1,)})


def test_hover_goal_flies_drones_to_their_goals() -> None:
    """Goals in odometry frames are flown in the world frame (take-off point added)."""
    with World(WorldConfig(n_cameras=6, camera_mode="projection", trajectory="T1", start_speed=0.0)) as world:
        heading = {i: world.goal(i).heading for i in world.agent_ids}
        offset = np.array([1.0, -0.5, 0.5])
        goals = {i: DroneGoal(position=offset, velocity=np.zeros(3), heading=heading[i]) for i in world.agent_ids}
        for _ in range(int(5.0 / DK)):
            world.apply(goals)
        gt = world.sense().ground_truth
        np.testing.assert_allclose(gt.drone_positions - gt.odom_origins, np.tile(offset, (6, 1)), atol=0.02)
        for idx in range(6):
            yaw = yaw_of(quat_to_matrix(gt.drone_orientations[idx]))
            assert abs(math.remainder(yaw - math.atan2(heading[idx + 1][1], heading[idx + 1][0]), 2 * math.pi)) < 1e-3


@pytest.mark.parametrize("mode", ["projection", "rendered"])
def test_determinism_same_config_same_arrays(mode: str) -> None:
    config = WorldConfig(n_cameras=6, camera_mode=mode, trajectory="ST", proximity_noise=0.1, odometry_drift=0.05)
    runs = []
    for _ in range(2):
        record = []
        with World(config) as world:
            for k in range(20):
                obs = world.sense()
                record.append(obs)
                v = np.array([2.0, 0.3 * math.sin(0.3 * k), 0.0])
                goals = {
                    i: DroneGoal(position=a.odometry.position + v * DK, velocity=v, heading=np.array([1.0, 0.2, 0.0]))
                    for i, a in obs.agents.items()
                }
                world.apply(goals)
            record.append(world.sense())
        runs.append(record)
    for a, b in zip(runs[0], runs[1], strict=True):
        for field in ("drone_positions", "drone_orientations", "drone_velocities", "camera_orientations"):
            np.testing.assert_array_equal(getattr(a.ground_truth, field), getattr(b.ground_truth, field))
        for i in a.agents:
            np.testing.assert_array_equal(a.agents[i].odometry.position, b.agents[i].odometry.position)
            for j in a.agents[i].neighbours:
                np.testing.assert_array_equal(a.agents[i].neighbours[j], b.agents[i].neighbours[j])
            if mode == "rendered":
                np.testing.assert_array_equal(a.agents[i].image, b.agents[i].image)
            else:
                assert a.agents[i].projection == b.agents[i].projection
    # and the run did move
    assert not np.allclose(runs[0][0].ground_truth.drone_positions, runs[0][-1].ground_truth.drone_positions)


def _ground_truth_series(config: WorldConfig, steps: int) -> list[np.ndarray]:
    """Ground truth of every step of a world flown with goals that jump, turn and saturate rotors."""
    rng = np.random.default_rng(5)
    series = []
    with World(config) as world:
        for k in range(steps):
            obs = world.sense()
            gt = obs.ground_truth
            series.append(np.hstack([gt.drone_positions, gt.drone_orientations, gt.drone_velocities,
                                     gt.camera_orientations]))
            v = np.array([2.0, 0.5 * math.sin(0.2 * k), 0.0])
            jump = rng.normal(scale=3.0, size=3) if k % 15 == 5 else np.zeros(3)
            goals = {
                i: DroneGoal(position=a.odometry.position + v * DK + jump, velocity=v,
                             heading=np.array([math.cos(0.1 * k + i), math.sin(0.1 * k + i), 0.0]))
                for i, a in obs.agents.items()
                if i != 2 or k % 4 != 0  # drone 2 sometimes keeps its last goal
            }
            world.apply(goals)
        gt = world.sense().ground_truth
        series.append(np.hstack([gt.drone_positions, gt.drone_orientations, gt.drone_velocities,
                                 gt.camera_orientations]))
    return series


@pytest.mark.parametrize("n", [6, 7])
@pytest.mark.parametrize("wind", [(0.0, 0.0, 0.0), (1.2, -2.5, 0.3)], ids=["calm", "wind"])
def test_vectorised_controller_gives_the_per_drone_ground_truth(
    monkeypatch: pytest.MonkeyPatch, n: int, wind: tuple[float, float, float]
) -> None:
    """The World flies all drones' controllers at once by default; bit for bit what drone by drone gives."""
    from flycam_world.core import quadrotor

    assert quadrotor.VECTORISED_CONTROL  # the World's default path
    config = WorldConfig(n_cameras=n, camera_mode="projection", trajectory="ST", wind=wind)
    vectorised = _ground_truth_series(config, 50)
    monkeypatch.setattr(quadrotor, "VECTORISED_CONTROL", False)
    per_drone = _ground_truth_series(config, 50)
    assert len(vectorised) == len(per_drone) == 51
    for k, (a, b) in enumerate(zip(per_drone, vectorised, strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
    assert not np.array_equal(per_drone[0], per_drone[-1])


def test_two_worlds_side_by_side_do_not_interact() -> None:
    config = WorldConfig(n_cameras=3, camera_mode="projection", steps=10)
    with World(config) as a, World(WorldConfig(n_cameras=3, camera_mode="projection", steps=10, start_speed=1.0)) as b:
        for _ in range(10):
            a.apply(_straight_goals(a))
            b.apply(_straight_goals(b, speed=1.0))
        with World(config) as c:
            for _ in range(10):
                c.apply(_straight_goals(c))
            np.testing.assert_array_equal(
                a.sense().ground_truth.drone_positions, c.sense().ground_truth.drone_positions
            )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_cameras": 2}, "n_cameras"),
        ({"n_cameras": 6.0}, "n_cameras"),
        ({"formation_radius": 0.0}, "formation_radius"),
        ({"altitude": 0.5}, "altitude"),
        ({"start_speed": -1.0}, "start_speed"),
        ({"camera_mode": "fisheye"}, "camera_mode"),
        ({"neighbours": 3}, "neighbours"),
        ({"neighbours": 6}, "neighbours"),
        ({"physics_substeps": 0}, "physics_substeps"),
        ({"angle_of_view": 4.0}, "angle_of_view"),
        ({"proximity_noise": math.nan}, "proximity_noise"),
        ({"wind": (1.0, 2.0)}, "wind"),
        ({"seed": -1}, "seed"),
        ({"trajectory": ""}, "trajectory"),
    ],
)
def test_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WorldConfig(**kwargs)  # type: ignore[arg-type]


def test_world_validation() -> None:
    with pytest.raises(ValueError, match="exceeds the 200 steps"):
        World(WorldConfig(steps=201, camera_mode="projection"))
    with pytest.raises(ValueError, match="control_period"):
        World(WorldConfig(control_period=0.05, camera_mode="projection"))
    with pytest.raises(ValueError, match="unknown trajectory"):
        World(WorldConfig(trajectory="T9", camera_mode="projection"))
    with pytest.raises(ValueError, match=r"DroneGoal\.heading"):
        DroneGoal(position=np.zeros(3), velocity=np.zeros(3), heading=np.array([np.inf, 0.0, 0.0]))
