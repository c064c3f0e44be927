"""SIH homes, the per-drone plan, PX4's topic names and the VehicleOdometry decoder (all pure)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from flycam_agent.common.geometry import quat_to_matrix, rot_z
from flycam_agent.common.scenario import Scenario
from flycam_px4.core.homes import REFERENCE_LAT_DEG, REFERENCE_LON_DEG, project, reproject, sih_home
from flycam_px4.core.plan import drone_plans
from flycam_px4.core.px4_cdr import VEHICLE_ODOMETRY_SIZE, Px4CdrError, decode_vehicle_odometry
from flycam_px4.core.topics import bridge_ready_name, find_topic, px4_namespace
from flycam_world.core.mount import CameraMount
from flycam_world.core.world import formation_positions


def test_projection_round_trips_and_matches_metres_per_degree() -> None:
    for north, east in ((0.0, 0.0), (15.0, 0.0), (-7.5, 12.99), (300.0, -450.0)):
        lat, lon = reproject(north, east)
        back = project(lat, lon)
        assert back == pytest.approx((north, east), abs=1e-6)
    lat, _ = reproject(1000.0, 0.0)
    assert (lat - REFERENCE_LAT_DEG) * math.pi / 180 * 6371000.0 == pytest.approx(1000.0, rel=1e-6)
    _, lon = reproject(0.0, 1000.0)
    metres = (lon - REFERENCE_LON_DEG) * math.pi / 180 * 6371000.0 * math.cos(math.radians(REFERENCE_LAT_DEG))
    assert metres == pytest.approx(1000.0, rel=1e-5)


def test_sih_homes_are_float32_and_say_where_the_vehicle_really_starts() -> None:
    home = sih_home((15.0, 0.0))  # east, north
    assert float(np.float32(home.lat_deg)) == home.lat_deg and float(np.float32(home.lon_deg)) == home.lon_deg
    assert home.world_position[2] == 0.0
    assert np.allclose(home.world_position[:2], (15.0, 0.0), atol=0.25)  # float32 of ~47 deg: 0.4 m steps
    real_north, real_east = project(home.lat_deg, home.lon_deg)
    assert home.world_position.tolist()[:2] == [real_east, real_north]


def test_plans_follow_eq11_and_aim_the_camera_like_the_worlds() -> None:
    scenario = Scenario(n_cameras=6, takeoff_yaw="target")
    plans = drone_plans(scenario)
    starts = formation_positions(6, scenario.formation_radius, scenario.altitude)
    assert sorted(plans) == [1, 2, 3, 4, 5, 6]
    for i, plan in plans.items():
        assert np.array_equal(plan.start_world, starts[i - 1])
        assert math.isclose(plan.takeoff_yaw_enu, math.atan2(-starts[i - 1][1], -starts[i - 1][0]))
        assert math.isclose(math.sin(plan.takeoff_yaw_ned), math.cos(plan.takeoff_yaw_enu), abs_tol=1e-12)
        mount = CameraMount("locked", rot_z(plan.takeoff_yaw_enu), starts[i - 1], np.array([0.0, 0.0, 0.5]))
        assert np.allclose(plan.mount.initial_camera_rotation, mount.initial_camera_rotation)
        axis = plan.mount.initial_camera_rotation[:, 2]  # the optical axis passes through the target start
        to_target = np.array([0.0, 0.0, 0.5]) - plan.start_world
        assert np.allclose(np.cross(axis, to_target / np.linalg.norm(to_target)), 0.0, atol=1e-9)
    assert np.allclose(quat_to_matrix(plans[1].mount.reading(rot_z(0.3)).mounting_quaternion),
                       rot_z(0.3).T @ plans[1].mount.initial_camera_rotation)  # a locked gimbal's report


def test_topic_names() -> None:
    assert px4_namespace("/px4_{i}", 3) == "/px4_3"
    assert px4_namespace("", 3) == ""
    with pytest.raises(ValueError, match="not a ROS namespace"):
        px4_namespace("px4 {i}", 1)
    with pytest.raises(ValueError, match="only \\{i\\}"):
        px4_namespace("/px4_{j}", 1)
    names = ["/px4_1/fmu/out/vehicle_status", "/px4_1/fmu/out/vehicle_status_v2", "/px4_1/fmu/out/vehicle_status_v1",
             "/px4_12/fmu/out/vehicle_status_v3", "/px4_1/fmu/out/vehicle_odometry", "/px4_1/fmu/out/vehicle_status_x"]
    assert find_topic(names, "/px4_1", "out/vehicle_status") == "/px4_1/fmu/out/vehicle_status_v2"
    assert find_topic(names, "/px4_1", "out/vehicle_odometry") == "/px4_1/fmu/out/vehicle_odometry"
    assert find_topic(names, "/px4_2", "out/vehicle_odometry") is None
    assert find_topic(["/fmu/in/vehicle_command"], "", "in/vehicle_command") == "/fmu/in/vehicle_command"
    assert bridge_ready_name(4) == "fc4/px4_bridge"


def _odometry_bytes(**kw: object) -> bytes:
    values: dict[str, object] = dict(timestamp=1_797_000_000_000_000, sample=5, pose_frame=1,
                                     position=(1.5, -2.25, -10.0), q=(0.9, 0.1, -0.2, 0.3), velocity_frame=1,
                                     velocity=(0.5, 1.0, -0.25), angular=(0.01, -0.02, 0.03))
    values.update(kw)
    body = struct.pack("<QQB3x3f4fB3x3f3f9fBb", values["timestamp"], values["sample"], values["pose_frame"],
                       *values["position"], *values["q"], values["velocity_frame"],  # type: ignore[misc]
                       *values["velocity"], *values["angular"], *([0.0] * 9), 3, 0)  # type: ignore[misc]
    return b"\x00\x01\x00\x00" + body + b"\x00\x00"  # CDR little-endian header, body, padding to 4


def test_vehicle_odometry_decoder_reads_the_layout() -> None:
    data = _odometry_bytes()
    assert len(data) == VEHICLE_ODOMETRY_SIZE + 2
    sample = decode_vehicle_odometry(data)
    assert sample.timestamp_us == 1_797_000_000_000_000 and sample.pose_frame == 1 and sample.velocity_frame == 1
    assert np.allclose(sample.position_ned, (1.5, -2.25, -10.0))
    assert np.allclose(sample.q_wxyz, (0.9, 0.1, -0.2, 0.3))
    assert np.allclose(sample.velocity, (0.5, 1.0, -0.25)) and np.allclose(sample.angular_velocity_frd,
                                                                            (0.01, -0.02, 0.03))
    nan = decode_vehicle_odometry(_odometry_bytes(position=(float("nan"), 0.0, 0.0)))
    with pytest.raises(ValueError, match="position_ned holds a non-finite value"):
        nan.checked()


@pytest.mark.parametrize(("data", "match"), [
    (b"\x01\x01\x00\x00" + bytes(116), "not little-endian CDR"),
    (b"\x00\x01\x00\x00" + bytes(60), "60 bytes|64 bytes"),
    (b"\x00\x01\x00\x00" + bytes(200), "another px4_msgs version"),
])
def test_vehicle_odometry_decoder_refuses_other_bytes(data: bytes, match: str) -> None:
    with pytest.raises(Px4CdrError, match=match):
        decode_vehicle_odometry(data)
