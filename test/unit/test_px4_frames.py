"""PX4's frames (NED/FRD, quaternions w-first) against flycam's (ENU/FLU, x-y-z-w): known poses, both directions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.common.geometry import matrix_to_quat, quat_to_matrix, rot_z
from flycam_px4.core.frames import (
    POSE_FRAME_NED,
    VELOCITY_FRAME_BODY_FRD,
    VELOCITY_FRAME_NED,
    FrameError,
    Px4Odometry,
    attitude_enu_flu,
    attitude_ned_frd,
    enu_to_ned,
    frd_to_flu,
    heading_of_yaw_ned,
    ned_to_enu,
    odometry_from_px4,
    state_from_px4,
    wrap_angle,
    yaw_ned_of_heading,
)


def _q_wxyz_of_yaw_ned(yaw: float) -> np.ndarray:
    """PX4 attitude of a level vehicle at NED yaw ``yaw``: rotation about NED z (down)."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _sample(**kw: object) -> Px4Odometry:
    fields: dict[str, object] = dict(timestamp_us=1, pose_frame=POSE_FRAME_NED, position_ned=np.zeros(3),
                                     q_wxyz=np.array([1.0, 0, 0, 0]), velocity_frame=VELOCITY_FRAME_NED,
                                     velocity=np.zeros(3), angular_velocity_frd=np.zeros(3))
    fields.update(kw)
    return Px4Odometry(**fields)  # type: ignore[arg-type]


def test_positions_swap_north_east_and_flip_down() -> None:
    assert ned_to_enu([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert enu_to_ned([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]
    assert frd_to_flu([1.0, 2.0, 3.0]).tolist() == [1.0, -2.0, -3.0]
    rng = np.random.default_rng(3)
    for v in rng.normal(size=(20, 3)):
        assert np.array_equal(enu_to_ned(ned_to_enu(v)), v)


@pytest.mark.parametrize(("yaw_ned", "body_x_enu"), [
    (0.0, (0.0, 1.0, 0.0)),            # facing north
    (math.pi / 2, (1.0, 0.0, 0.0)),    # facing east
    (math.pi, (0.0, -1.0, 0.0)),       # facing south
    (-math.pi / 2, (-1.0, 0.0, 0.0)),  # facing west
])
def test_a_level_vehicle_heading_maps_to_its_enu_body_axes(yaw_ned: float, body_x_enu: tuple[float, ...]) -> None:
    rotation = quat_to_matrix(attitude_enu_flu(_q_wxyz_of_yaw_ned(yaw_ned)))  # FLU body to ENU
    assert np.allclose(rotation[:, 0], body_x_enu, atol=1e-12)  # forward
    assert np.allclose(rotation[:, 2], (0.0, 0.0, 1.0), atol=1e-12)  # FLU up is ENU up
    assert np.allclose(np.cross(rotation[:, 2], rotation[:, 0]), rotation[:, 1], atol=1e-12)  # left = up x forward
    assert np.allclose(heading_of_yaw_ned(yaw_ned), body_x_enu, atol=1e-12)
    assert math.isclose(yaw_ned_of_heading(np.array(body_x_enu), 9.0), wrap_angle(yaw_ned), abs_tol=1e-12)


def test_pitch_nose_up_in_px4_is_nose_up_in_flycam() -> None:
    pitch = 0.3  # PX4: positive pitch about FRD y (right) raises the nose
    q = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])  # yaw 0: facing north
    rotation = quat_to_matrix(attitude_enu_flu(q))
    assert rotation[2, 0] == pytest.approx(math.sin(pitch))  # forward axis points up
    assert rotation[1, 0] == pytest.approx(math.cos(pitch))  # and north


def test_attitudes_round_trip_both_ways() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        q_xyzw = rng.normal(size=4)
        q_xyzw /= np.linalg.norm(q_xyzw)
        back = attitude_enu_flu(attitude_ned_frd(q_xyzw))
        assert np.allclose(quat_to_matrix(back), quat_to_matrix(q_xyzw), atol=1e-12)
        assert back[3] >= 0.0
        q_wxyz = attitude_ned_frd(q_xyzw)
        assert q_wxyz[0] >= 0.0  # w first, w >= 0


def test_odometry_is_in_the_takeoff_frame_with_body_twist() -> None:
    origin = np.array([0.5, -0.2, -10.0])  # take-off point 10 m above the ground position (NED)
    sample = _sample(position_ned=np.array([3.5, 1.8, -12.0]), q_wxyz=_q_wxyz_of_yaw_ned(math.pi / 2),
                     velocity=np.array([1.0, 2.0, -0.5]), angular_velocity_frd=np.array([0.1, 0.2, 0.3]))
    odometry = odometry_from_px4(sample, origin)
    assert np.allclose(odometry.position, [2.0, 3.0, 2.0])  # 2 m east, 3 m north, 2 m up of the take-off point
    assert np.allclose(odometry.linear_velocity, [2.0, 1.0, 0.5])  # ENU
    assert np.allclose(odometry.angular_velocity, [0.1, -0.2, -0.3])  # FLU: roll, -pitch, -yaw rate
    assert np.allclose(quat_to_matrix(odometry.orientation), rot_z(0.0), atol=1e-12)  # facing east = ENU yaw 0


def test_body_frd_velocity_is_turned_into_ned_first() -> None:
    sample = _sample(q_wxyz=_q_wxyz_of_yaw_ned(math.pi / 2), velocity_frame=VELOCITY_FRAME_BODY_FRD,
                     velocity=np.array([2.0, 0.0, 0.0]))  # 2 m/s forward, facing east
    assert np.allclose(sample.velocity_ned(), [0.0, 2.0, 0.0], atol=1e-12)
    assert np.allclose(odometry_from_px4(sample, np.zeros(3)).linear_velocity, [2.0, 0.0, 0.0], atol=1e-12)


def test_world_state_adds_the_home() -> None:
    state = state_from_px4(_sample(position_ned=np.array([1.0, 2.0, -10.0])), np.array([15.0, 0.0, 0.0]))
    assert np.allclose(state.position, [17.0, 1.0, 10.0])
    assert np.allclose(matrix_to_quat(state.rotation), matrix_to_quat(quat_to_matrix(attitude_enu_flu([1, 0, 0, 0]))))


@pytest.mark.parametrize(("change", "match"), [
    ({"pose_frame": 2}, "pose_frame 2 is not NED"),
    ({"velocity_frame": 0}, "velocity_frame 0"),
    ({"position_ned": np.array([np.nan, 0.0, 0.0])}, "position_ned holds a non-finite value"),
    ({"q_wxyz": np.array([np.nan, 0.0, 0.0, 0.0])}, "q_wxyz holds a non-finite value"),
])
def test_unusable_samples_are_refused_in_one_line(change: dict[str, object], match: str) -> None:
    with pytest.raises(FrameError, match=match) as info:
        odometry_from_px4(_sample(**change), np.zeros(3))
    assert "\n" not in str(info.value)


def test_zero_quaternion_and_headingless_goal() -> None:
    with pytest.raises(FrameError, match="not a rotation"):
        attitude_enu_flu([0.0, 0.0, 0.0, 0.0])
    assert yaw_ned_of_heading(np.zeros(3), 0.25) == 0.25  # no horizontal heading: keep the current yaw
    assert yaw_ned_of_heading(np.array([0.0, 0.0, 1.0]), 4.0) == pytest.approx(4.0 - 2 * math.pi)
    assert -math.pi <= wrap_angle(7.0) < math.pi
