"""Kinematic world core: start state, mounting, OpenCV camera vs pybullet's renderer, kinematics, sensors, errors."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from flycam_agent.common.geometry import look_at_optical, quat_to_matrix, rot_z, yaw_of
from flycam_agent.common.scenario import Scenario
from flycam_agent.core.detection import detect_target, red_mask
from flycam_world.core.config import world_config
from flycam_world.core.silhouette import cube_corners, ideal_detection
from flycam_world.core.world import DroneGoal, WorldConfig, formation_positions, takeoff_yaw
from flycam_world.kinematic.world import KinematicWorld, render_view

DK = 0.04
FOCAL = (100 / 2.0) / math.tan(math.pi / 10.0)
SEED = 20240611


def _projection_world(lag_time_constant: float = 0.0, **changes: object) -> KinematicWorld:
    return KinematicWorld(WorldConfig(camera_mode="projection", **changes),  # type: ignore[arg-type]
                          lag_time_constant=lag_time_constant)


def _goal(position: list[float], heading: list[float] | None = None) -> DroneGoal:
    return DroneGoal(position=np.array(position), velocity=np.zeros(3),
                         heading=np.array(heading if heading is not None else [1.0, 0.0, 0.0]))


def test_importing_the_kinematic_world_never_imports_pybullet() -> None:
    code = ("import sys, flycam_world.kinematic.world; "
            "sys.exit(1 if any(m.split('.')[0] == 'pybullet' for m in sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


@pytest.mark.parametrize("n", [6, 12])
def test_start_state_eq11_and_target_on_every_optical_axis(n: int) -> None:
    world = _projection_world(n_cameras=n)
    obs = world.sense()
    gt = obs.ground_truth
    assert gt.step == 0 and gt.agent_ids == tuple(range(1, n + 1))
    angles = 2.0 * math.pi * np.arange(n) / n
    expected = np.column_stack([15.0 * np.cos(angles), 15.0 * np.sin(angles), np.full(n, 10.0)])
    np.testing.assert_allclose(gt.drone_positions, expected, atol=1e-12)
    np.testing.assert_array_equal(gt.odom_origins, gt.drone_positions)
    np.testing.assert_allclose(gt.drone_velocities, np.tile([2.0, 0.0, 0.0], (n, 1)), atol=0)
    np.testing.assert_allclose(gt.target_position, [0.0, 0.0, 0.5])
    assert gt.focal_length_px == pytest.approx(FOCAL, rel=1e-12)
    for i in gt.agent_ids:
        seen = obs.agents[i]
        assert seen.projection is not None and seen.image is None
        # the optical axis passes through the cube's centre; the silhouette's pixel centroid is within
        # 0.1 px of it (perspective: the nearer top face looks bigger), as in a rendered image
        assert seen.projection.detected and seen.projection.pixel_count > 50
        assert abs(seen.projection.u) < 0.1 and abs(seen.projection.v) < 0.1
        np.testing.assert_allclose(seen.odometry.position, 0.0, atol=0)
        rotation = quat_to_matrix(seen.odometry.orientation)
        np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-15)  # level
        assert yaw_of(rotation) == pytest.approx(0.0, abs=1e-15)  # take-off yaw along v(0) = +x
        # the optical x axis is horizontal (level horizon) and the optical axis points down at the target
        r_wc = quat_to_matrix(gt.camera_orientations[i - 1])
        assert abs(r_wc[2, 0]) < 1e-12 and r_wc[2, 2] < 0.0


def test_formation_positions_and_takeoff_yaw() -> None:
    """Eq. 11 and the take-off yaw (one implementation, shared by both worlds: core/world.py)."""
    for n in (3, 6, 10):
        angles = 2.0 * math.pi * np.arange(n) / n
        np.testing.assert_allclose(formation_positions(n, 15.0, 10.0),
                                   np.column_stack([15 * np.cos(angles), 15 * np.sin(angles), np.full(n, 10.0)]),
                                   atol=1e-12)
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        start, velocity = rng.normal(size=3) * 10.0, rng.normal(size=3)
        assert takeoff_yaw("velocity", start, velocity) == pytest.approx(math.atan2(velocity[1], velocity[0]))
        assert takeoff_yaw("target", start, velocity) == pytest.approx(math.atan2(-start[1], -start[0]))
    assert takeoff_yaw("velocity", np.ones(3), np.zeros(3)) == 0.0
    with pytest.raises(ValueError, match="mode must be one of"):
        takeoff_yaw("north", np.ones(3), np.zeros(3))


@pytest.mark.parametrize("yaw_mode", ["velocity", "target"])
def test_mountings_and_first_images_equal_the_pybullet_world(yaw_mode: str) -> None:
    from flycam_world.core.world import WorldConfig
    from flycam_world.pybullet.world import World

    kinematic = KinematicWorld(WorldConfig(takeoff_yaw=yaw_mode))
    seen = kinematic.sense()
    with World(WorldConfig(takeoff_yaw=yaw_mode)) as reference:
        expected = reference.sense()
        for i in reference.agent_ids:
            np.testing.assert_allclose(kinematic.camera_mounting_quaternions[i],
                                       reference.camera_mounting_quaternions[i], atol=1e-15)
            image, rendered = seen.agents[i].image, expected.agents[i].image
            assert image is not None and rendered is not None
            assert image.shape == (100, 100, 3) and image.dtype == np.uint8
            # the OpenCV hull and pybullet's TinyRenderer mark the same target pixels
            assert int(np.sum(red_mask(image) ^ red_mask(rendered))) == 0
            assert detect_target(image) == detect_target(rendered)


def test_target_polygon_matches_pybullet_from_random_poses() -> None:
    from flycam_world.core.world import WorldConfig
    from flycam_world.pybullet.cameras import render_rgb
    from flycam_world.pybullet.world import World

    rng = np.random.default_rng(SEED)
    with World(WorldConfig(camera_mode="rendered")) as reference:
        target = reference.trajectory.position[0]
        total = 0
        for _ in range(12):
            eye = np.array([*rng.uniform(-20.0, 20.0, 2), rng.uniform(3.0, 15.0)])
            r_wc = look_at_optical(eye, target + np.array([*rng.uniform(-1.5, 1.5, 2), 0.0]))
            ours = red_mask(render_view(eye, r_wc, reference.camera.focal_px, 100, target, 1.0))
            theirs = red_mask(render_rgb(reference.client_id, eye, r_wc, reference.camera))
            assert theirs.sum() > 0
            assert int(np.sum(ours ^ theirs)) <= 1, "more than one pixel differs from pybullet's render"
            total += int(theirs.sum())
        assert total > 12 * 40  # the poses really saw the target


def test_render_pixel_centres_and_ground_colours() -> None:
    # camera 10 m above the target looking straight down, image x along world +x
    eye = np.array([0.0, 0.0, 10.5])
    r_wc = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    image = render_view(eye, r_wc, FOCAL, 100, np.array([0.0, 0.0, 0.5]), 1.0)
    mask = red_mask(image)
    # top face at depth 9.5 m: half side 0.5 * f / 9.5 = 8.10 px; pixel centres with |u|, |v| <= 8.10: 16 x 16
    half = 0.5 * FOCAL / 9.5
    centres = np.arange(100) + 0.5 - 50.0
    inside = np.abs(centres) <= half
    np.testing.assert_array_equal(mask, np.outer(inside, inside))
    detection = detect_target(image)
    assert detection.detected and detection.u == 0.0 and detection.v == 0.0 and detection.pixel_count == 256
    ground = image[~mask]
    assert np.all(ground[:, 0] == ground[:, 1]) and np.all(ground[:, 1] == ground[:, 2])  # grey: no hue at all
    assert len(np.unique(ground[:, 0])) > 2  # textured: checker and per-square luminance


def test_ground_has_no_red_and_sky_above_the_horizon() -> None:
    eye = np.array([5.0, 3.0, 10.0])
    away = look_at_optical(eye, np.array([60.0, 40.0, 0.0]))  # looking away from the target
    image = render_view(eye, away, FOCAL, 100, np.array([0.0, 0.0, 0.5]), 1.0)
    assert not red_mask(image).any()
    level = look_at_optical(eye, eye + np.array([1.0, 0.0, 0.0]))  # horizontal optical axis
    sky = render_view(eye, level, FOCAL, 100, np.array([0.0, 0.0, 0.5]), 1.0)
    assert len({tuple(p) for p in sky[:49].reshape(-1, 3)}) == 1  # rows above the horizon: one sky colour
    assert np.all(sky[51:, :, 0] == sky[51:, :, 1])  # rows below: grey ground
    assert not red_mask(sky).any()  # the target is behind this camera


def test_target_behind_or_too_close_is_not_drawn() -> None:
    eye = np.array([0.0, 0.0, 10.0])
    up = look_at_optical(eye, np.array([0.0, 0.0, 20.0]), up=np.array([1.0, 0.0, 0.0]))
    assert not red_mask(render_view(eye, up, FOCAL, 100, np.array([0.0, 0.0, 0.5]), 1.0)).any()
    projection = ideal_detection(np.array([0.0, 0.0, 0.5]), 1.0, eye, up, FOCAL, 100)
    assert not projection.detected and projection.pixel_count == 0 and math.isnan(projection.u)
    inside = np.array([0.0, 0.0, 0.6])  # camera inside the cube: some corners behind it
    down = look_at_optical(inside, np.array([0.1, 0.0, 0.0]))
    assert not red_mask(render_view(inside, down, FOCAL, 100, np.array([0.0, 0.0, 0.5]), 1.0)).any()


def test_cube_corners() -> None:
    corners = cube_corners(np.array([1.0, 2.0, 0.5]), 1.0)
    assert corners.shape == (8, 3)
    np.testing.assert_allclose(corners.mean(axis=0), [1.0, 2.0, 0.5])
    assert len({tuple(c) for c in corners}) == 8
    np.testing.assert_allclose(np.abs(corners - [1.0, 2.0, 0.5]), 0.5)
    with pytest.raises(ValueError, match="size must be a positive"):
        cube_corners(np.zeros(3), 0.0)


def test_drone_lands_on_its_goal_with_the_goal_heading() -> None:
    world = _projection_world()
    before = world.sense().ground_truth.drone_positions[0].copy()
    goal_position = [0.3, -0.2, 0.05]
    heading = [0.0, 2.0, 0.7]  # not unit, not horizontal: only its xy direction counts
    world.apply({1: _goal(goal_position, heading)})
    obs = world.sense()
    seen = obs.agents[1]
    np.testing.assert_allclose(seen.odometry.position, goal_position, atol=1e-15)
    np.testing.assert_allclose(obs.ground_truth.drone_positions[0], before + goal_position, atol=1e-14)
    np.testing.assert_allclose(seen.odometry.linear_velocity, np.array(goal_position) / DK, rtol=1e-12)
    rotation = quat_to_matrix(seen.odometry.orientation)
    np.testing.assert_allclose(rotation, rot_z(math.pi / 2.0), atol=1e-15)
    np.testing.assert_allclose(seen.odometry.angular_velocity, [0.0, 0.0, (math.pi / 2.0) / DK], rtol=1e-12)
    # drone 2 had no goal: it flies the default "continue at the start velocity" goal
    np.testing.assert_allclose(obs.agents[2].odometry.position, [2.0 * DK, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(obs.agents[2].odometry.linear_velocity, [2.0, 0.0, 0.0], rtol=1e-12)
    # a later call without drone 1 keeps its last goal: it stays there, at rest, same yaw
    world.apply({})
    seen = world.sense().agents[1]
    np.testing.assert_allclose(seen.odometry.position, goal_position, atol=1e-15)
    np.testing.assert_allclose(seen.odometry.linear_velocity, 0.0, atol=1e-12)
    assert seen.odometry.angular_velocity[2] == 0.0


def test_zero_heading_keeps_the_yaw_and_yaw_rate_wraps() -> None:
    world = _projection_world()
    world.apply({1: _goal([0.0, 0.0, 0.0], [math.cos(3.1), math.sin(3.1), 0.0])})
    world.apply({1: _goal([0.0, 0.0, 0.0], [math.cos(-3.1), math.sin(-3.1), 0.0])})
    seen = world.sense().agents[1]
    # 3.1 -> -3.1 rad is a turn of +0.0832 rad through pi, not -6.2 rad
    assert seen.odometry.angular_velocity[2] == pytest.approx((2.0 * math.pi - 6.2) / DK, rel=1e-9)
    world.apply({1: _goal([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])})
    seen = world.sense().agents[1]
    assert yaw_of(quat_to_matrix(seen.odometry.orientation)) == pytest.approx(-3.1, abs=1e-12)
    assert seen.odometry.angular_velocity[2] == 0.0


@pytest.mark.parametrize("tau", [0.02, 0.1, 1.0])
def test_first_order_lag(tau: float) -> None:
    world = _projection_world(lag_time_constant=tau)
    goal = np.array([1.0, -2.0, 0.5])
    keep = math.exp(-DK / tau)
    for k in range(1, 4):
        world.apply({3: _goal(list(goal))})
        error = world.sense().agents[3].odometry.position - goal
        np.testing.assert_allclose(error, -goal * keep**k, rtol=1e-9, atol=1e-15)


def test_neighbour_readings_are_relative_positions_of_ring_neighbours() -> None:
    world = _projection_world(n_cameras=8)
    world.apply({i: _goal([0.1 * i, -0.05 * i, 0.0]) for i in world.agent_ids})
    obs = world.sense()
    positions = {i: obs.ground_truth.drone_positions[i - 1] for i in world.agent_ids}
    for i in world.agent_ids:
        readings = obs.agents[i].neighbours
        assert tuple(readings) == ((i - 2) % 8 + 1, i % 8 + 1)
        for j, r in readings.items():
            np.testing.assert_allclose(r, positions[j] - positions[i], atol=1e-13)


def test_sensor_noise_is_seeded_and_deterministic() -> None:
    def run(seed: int) -> list[np.ndarray]:
        world = _projection_world(proximity_noise=0.1, odometry_drift=0.2, seed=seed)
        out = []
        for _ in range(3):
            obs = world.sense()
            out += [obs.agents[1].odometry.position, obs.agents[1].neighbours[6]]
            world.apply({})
        return out

    first, again, other = run(1), run(1), run(2)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(first, other, strict=True))
    assert not np.allclose(first[2], [2.0 * DK, 0.0, 0.0])  # the drift is really applied


def test_target_moves_along_the_trajectory_and_the_run_ends() -> None:
    world = _projection_world(steps=5)
    assert world.total_steps == 5
    for k in range(5):
        obs = world.sense()
        assert obs.step == k and obs.time == pytest.approx(k * DK)
        np.testing.assert_allclose(obs.ground_truth.target_position, [3.0 * k * DK, 0.0, 0.5], atol=1e-9)
        assert world.sense() is obs  # cached within a step
        world.apply({})
    assert world.done
    with pytest.raises(RuntimeError, match="the run is over"):
        world.apply({})


def test_rendered_world_is_deterministic() -> None:
    a, b = KinematicWorld(WorldConfig()), KinematicWorld(WorldConfig())
    for _ in range(2):
        for i in a.agent_ids:
            image_a, image_b = a.sense().agents[i].image, b.sense().agents[i].image
            assert image_a is not None and image_b is not None
            np.testing.assert_array_equal(image_a, image_b)
        a.apply({})
        b.apply({})


def test_world_config_of_a_scenario() -> None:
    scenario = Scenario(n_cameras=8, trajectory="ST", camera_mode="projection", seed=4, steps=30,
                        takeoff_yaw="target")
    config = world_config(scenario)
    assert (config.n_cameras, config.trajectory, config.camera_mode, config.seed, config.steps) == (
        8, "ST", "projection", 4, 30)
    assert config.takeoff_yaw == "target"
    world = KinematicWorld(config, lag_time_constant=0.2)
    assert world.total_steps == 30 and world.lag_time_constant == 0.2


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"n_cameras": 2}, "n_cameras must be >= 3"),
        ({"n_cameras": True}, "n_cameras must be an integer"),
        ({"formation_radius": -1.0}, r"formation_radius must be > 0 \[m\]"),
        ({"camera_mode": "stereo"}, "camera_mode must be one of"),
        ({"neighbours": 3}, "neighbours must be even"),
        ({"takeoff_yaw": "north"}, "takeoff_yaw must be one of"),
        ({"altitude": 0.5}, "must be above the target"),
        ({"angle_of_view": 4.0}, "angle_of_view must be in"),
    ],
)
def test_bad_config(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WorldConfig(**changes)  # type: ignore[arg-type]


@pytest.mark.parametrize("lag", [-0.1, math.nan, True])
def test_bad_lag(lag: float) -> None:
    with pytest.raises(ValueError, match="lag_time_constant must be a finite number >= 0"):
        KinematicWorld(WorldConfig(camera_mode="projection"), lag_time_constant=lag)


def test_bad_world_inputs() -> None:
    with pytest.raises(ValueError, match="exceeds the 200 steps"):
        _projection_world(steps=201)
    with pytest.raises(ValueError, match="unknown trajectory"):
        _projection_world(trajectory="T9")
    with pytest.raises(ValueError, match="differs from the trajectory"):
        _projection_world(control_period=0.05)
    world = _projection_world()
    with pytest.raises(ValueError, match=r"unknown agent ids \[7\]"):
        world.apply({7: _goal([0.0, 0.0, 0.0])})
    with pytest.raises(ValueError, match="must be a DroneGoal"):
        world.apply({1: (0.0, 0.0, 0.0)})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="position must be a finite 3-vector"):
        _goal([math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="image_size must be a positive integer"):
        render_view(np.zeros(3), np.eye(3), FOCAL, 0, np.zeros(3), 1.0)
    assert world.step == 0  # rejected calls do not advance
