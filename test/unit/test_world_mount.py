"""Camera mount (SPEC 2, revised): locked, follow and rigid, in the mount model and in both worlds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.core.thrust import ground_axes
from flycam_agent.geometry import look_at_optical, matrix_to_quat, quat_to_matrix, rot_z, yaw_of
from flycam_world.core.mount import CAMERA_MOUNTS, CameraMount
from flycam_world.core.scene import DroneGoal, World, WorldConfig
from flycam_world.kinematic import KinematicConfig, KinematicGoal, KinematicWorld

SEED = 20261215
EYE = np.array([15.0, 0.0, 10.0])
TARGET = np.array([0.0, 0.0, 0.5])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return quat_to_matrix(q / np.linalg.norm(q))


def _tilted(yaw: float, roll: float, pitch: float) -> np.ndarray:
    """Body to world: yaw about z, then pitch about y, then roll about x (ZYX)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    r_x = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    r_y = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return rot_z(yaw) @ r_y @ r_x


@pytest.mark.parametrize("mode", CAMERA_MOUNTS)
def test_every_mount_starts_aimed_at_the_target(mode: str) -> None:
    body0 = rot_z(0.3)
    mount = CameraMount(mode, body0, EYE, TARGET)
    r_wc = mount.camera_rotation(body0)
    np.testing.assert_allclose(r_wc, look_at_optical(EYE, TARGET), atol=1e-15)
    axis = r_wc[:, 2]
    to_target = (TARGET - EYE) / np.linalg.norm(TARGET - EYE)
    np.testing.assert_allclose(axis, to_target, atol=1e-15)


def test_locked_mount_holds_the_world_attitude_whatever_the_body_does() -> None:
    rng = np.random.default_rng(SEED)
    body0 = rot_z(0.0)
    mount = CameraMount("locked", body0, EYE, TARGET)
    start = mount.camera_rotation(body0)
    for _ in range(200):
        body = _random_rotation(rng)
        reading = mount.reading(body)
        np.testing.assert_array_equal(reading.camera_rotation, start)
        # what the agent rebuilds from odometry and the gimbal's report is the same attitude
        np.testing.assert_allclose(body @ reading.mounting, start, atol=2e-15)
        assert reading.mounting_quaternion[3] >= 0.0
        np.testing.assert_allclose(quat_to_matrix(reading.mounting_quaternion), reading.mounting, atol=0)


def test_follow_mount_turns_with_the_body_yaw_only() -> None:
    body0 = rot_z(0.2)
    mount = CameraMount("follow", body0, EYE, TARGET)
    start = mount.camera_rotation(body0)
    for yaw, roll, pitch in [(0.2, 0.15, -0.1), (1.0, 0.0, 0.0), (1.0, -0.2, 0.17), (-2.5, 0.1, 0.1)]:
        body = _tilted(yaw, roll, pitch)
        expected = rot_z(yaw_of(body) - 0.2) @ start
        np.testing.assert_allclose(mount.camera_rotation(body), expected, atol=1e-15)
        # roll and pitch do not move the camera: the image x axis stays horizontal
        assert abs(mount.camera_rotation(body)[2, 0]) < 1e-12
    # a pure yaw turns the optical axis about the vertical by the same angle
    turned = mount.camera_rotation(rot_z(0.2 + math.pi / 2))
    np.testing.assert_allclose(turned[:, 2], rot_z(math.pi / 2) @ start[:, 2], atol=1e-15)


def test_rigid_mount_moves_with_every_tilt() -> None:
    body0 = rot_z(0.0)
    mount = CameraMount("rigid", body0, EYE, TARGET)
    body = _tilted(0.1, 0.12, -0.08)
    reading = mount.reading(body)
    np.testing.assert_allclose(reading.camera_rotation, body @ mount.rigid_mounting, atol=0)
    np.testing.assert_array_equal(reading.mounting_quaternion, mount.rigid_quaternion)
    assert not np.allclose(reading.camera_rotation, mount.camera_rotation(body0), atol=1e-3)


def test_locked_mount_keeps_the_image_axes_on_the_ground_while_the_body_tilts() -> None:
    """Eq. 4's h_x/h_y, computed as an agent does (odometry attitude x the mount's report), do not
    move with the body under a locked mount, and follow every tilt under a rigid one."""
    body0 = rot_z(0.0)
    locked = CameraMount("locked", body0, EYE, TARGET)
    rigid = CameraMount("rigid", body0, EYE, TARGET)
    h0 = ground_axes(matrix_to_quat(body0), locked.reading(body0).mounting)
    body = _tilted(0.8, 0.17, 0.17)
    q = matrix_to_quat(body)
    h_locked = ground_axes(q, locked.reading(body).mounting)
    h_rigid = ground_axes(q, rigid.reading(body).mounting)
    for a, b in zip(h_locked, h0, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert not np.allclose(h_rigid[0], h0[0], atol=0.1)


def test_unknown_mount_is_a_one_line_error() -> None:
    with pytest.raises(ValueError, match="camera mount must be one of"):
        CameraMount("gimbal", np.eye(3), EYE, TARGET)
    with pytest.raises(ValueError, match=r"WorldConfig\.camera_mount must be one of"):
        WorldConfig(camera_mount="gimbal")
    with pytest.raises(ValueError, match=r"KinematicConfig\.camera_mount must be one of"):
        KinematicConfig(camera_mount="gimbal")


def _fly_pybullet(mode: str, steps: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Fly a hard yaw and sideways demand; returns body and camera quaternions (K, N, 4) and the mountings."""
    config = WorldConfig(n_cameras=3, camera_mode="projection", trajectory="T1", steps=steps, camera_mount=mode)
    bodies, cameras, mountings = [], [], []
    with World(config) as world:
        for k in range(steps):
            obs = world.sense()
            bodies.append(obs.ground_truth.drone_orientations.copy())
            cameras.append(obs.ground_truth.camera_orientations.copy())
            mountings.append(np.array([obs.agents[i].camera_mounting for i in world.agent_ids]))
            heading = np.array([math.cos(0.05 * k), math.sin(0.05 * k), 0.0])
            goals = {i: DroneGoal(position=np.array([0.0, 0.08 * k, 0.0]), velocity=np.array([0.0, 2.0, 0.0]),
                                  heading=heading) for i in world.agent_ids}
            world.apply(goals)
    return np.array(bodies), np.array(cameras), mountings


def test_pybullet_world_locked_camera_stays_put_while_the_body_tilts_and_turns() -> None:
    bodies, cameras, mountings = _fly_pybullet("locked", 60)
    tilt = [math.degrees(math.acos(min(1.0, quat_to_matrix(q)[2, 2]))) for q in bodies[:, 0]]
    assert max(tilt) > 3.0  # the demand really tilts the body
    assert abs(yaw_of(quat_to_matrix(bodies[-1, 0])) - yaw_of(quat_to_matrix(bodies[0, 0]))) > 0.3
    np.testing.assert_array_equal(cameras, np.broadcast_to(cameras[0], cameras.shape))
    for k in (0, 30, 59):
        body = quat_to_matrix(bodies[k, 0])
        np.testing.assert_allclose(body @ mountings[k][0], quat_to_matrix(cameras[0, 0]), atol=1e-12)


def test_pybullet_world_rigid_camera_is_the_body_fixed_one() -> None:
    bodies, cameras, mountings = _fly_pybullet("rigid", 30)
    for k in (0, 15, 29):
        np.testing.assert_allclose(quat_to_matrix(cameras[k, 0]), quat_to_matrix(bodies[k, 0]) @ mountings[0][0],
                                   atol=1e-12)
        np.testing.assert_array_equal(mountings[k], mountings[0])
    assert not np.allclose(cameras[-1], cameras[0], atol=1e-3)


@pytest.mark.parametrize("mode", CAMERA_MOUNTS)
def test_kinematic_world_camera_follows_its_mount(mode: str) -> None:
    world = KinematicWorld(KinematicConfig(n_cameras=4, camera_mode="projection", camera_mount=mode))
    before = world.sense().ground_truth.camera_orientations.copy()
    turn = np.array([math.cos(1.0), math.sin(1.0), 0.0])
    world.apply({i: KinematicGoal(position=np.zeros(3), velocity=np.zeros(3), heading=turn)
                 for i in world.agent_ids})
    obs = world.sense()
    after = obs.ground_truth.camera_orientations
    yaw_change = yaw_of(quat_to_matrix(obs.ground_truth.drone_orientations[0])) - 0.0
    assert yaw_change == pytest.approx(1.0)
    if mode == "locked":
        np.testing.assert_array_equal(after, before)
    else:  # a level kinematic body: follow and rigid both turn the camera by the yaw change
        np.testing.assert_allclose(quat_to_matrix(after[0]), rot_z(1.0) @ quat_to_matrix(before[0]), atol=1e-12)
    body = quat_to_matrix(obs.agents[1].odometry.orientation)
    np.testing.assert_allclose(body @ obs.agents[1].camera_mounting, quat_to_matrix(after[0]), atol=1e-12)
