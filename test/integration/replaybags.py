"""Small bags for the replay tests, written with rosbags (no world node needed).

- :func:`write_stream_bag`: K steps of ground truth and detections of N cameras plus one latched
  camera mounting: to count what a playback delivers, topic by topic, in order.
- :func:`write_input_bag`: the recorded inputs of an N-drone projection-mode run (camera
  mountings, /clock, projections, camera info, odometry, neighbour readings), made up
  kinematically: drones on the ring of SPEC 2 flying +x at 2 m/s, level, the cameras fixed so
  that they look at the target's start; the target drives +x at 3 m/s. No agent outputs: an
  open-loop replay of it produces them (``--record``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flycam_agent.geometry import focal_length_px, look_at_optical, matrix_to_quat, project_points
from flycam_agent.scenario import Scenario, scenario_to_yaml
from flycam_tools.bag import (
    RunWriter,
    agent_namespace,
    open_run_writer,
    stamp_message,
    write_detections,
    write_ground_truth,
)
from flycam_tools.metrics import DETECTED, NOT_VISIBLE, DetectionSeries, GroundTruthSeries

DK = 0.04
RADIUS_M, ALTITUDE_M = 15.0, 10.0
DRONE_SPEED, TARGET_SPEED = 2.0, 3.0  # [m/s], along +x
IMAGE_PX = 100
TARGET_Z_M = 0.5


def _start_positions(n: int) -> np.ndarray:
    az = 2 * math.pi * np.arange(n) / n
    return np.stack([RADIUS_M * np.cos(az), RADIUS_M * np.sin(az), np.full(n, ALTITUDE_M)], axis=1)


def stream_series(k: int, n: int) -> tuple[GroundTruthSeries, DetectionSeries]:
    steps = np.arange(k)
    start = _start_positions(n)
    position = start[None] + (steps * DK * DRONE_SPEED)[:, None, None] * np.array([1.0, 0.0, 0.0])
    target = np.stack([steps * DK * TARGET_SPEED, np.zeros(k), np.full(k, TARGET_Z_M)], axis=1)
    rotation = np.array([[look_at_optical(position[s, i], target[s]) for i in range(n)] for s in range(k)])
    gt = GroundTruthSeries(
        steps=steps, time=steps * DK, target_position=target, target_velocity=np.tile([TARGET_SPEED, 0, 0], (k, 1)),
        agent_ids=np.arange(n) + 1, drone_position=position,
        drone_velocity=np.tile([DRONE_SPEED, 0.0, 0.0], (k, n, 1)), camera_rotation=rotation,
        focal_px=focal_length_px(IMAGE_PX, math.pi / 5), width=IMAGE_PX, height=IMAGE_PX,
    )
    status = np.full((k, n), DETECTED)
    uv = np.zeros((k, n, 2))
    det = DetectionSeries(steps=steps, agent_ids=gt.agent_ids, status=status, uv=uv, time=gt.time)
    return gt, det


def write_stream_bag(path: Path, *, steps: int, n: int) -> Path:
    """Ground truth + N detection topics, ``steps`` steps, and /fc1/camera/mounting once (latched)."""
    gt, det = stream_series(steps, n)
    with open_run_writer(path, scenario_yaml=scenario_to_yaml(Scenario(n_cameras=max(n, 3))),
                         version="test") as writer:
        _write_mounting(writer, 1, np.eye(3))
        write_ground_truth(writer, gt)
        write_detections(writer, det)
    return path


def _header(writer: RunWriter, step: int, frame: str) -> object:
    types = writer.typestore.types
    return types["std_msgs/msg/Header"](stamp=stamp_message(writer.typestore, step * DK), frame_id=frame)


def _vector(writer: RunWriter, kind: str, values: np.ndarray) -> object:
    x, y, z = (float(v) for v in values)
    return writer.typestore.types[f"geometry_msgs/msg/{kind}"](x=x, y=y, z=z)


def _write_mounting(writer: RunWriter, agent: int, mounting: np.ndarray) -> None:
    types = writer.typestore.types
    qx, qy, qz, qw = (float(c) for c in matrix_to_quat(mounting))
    msg = types["geometry_msgs/msg/TransformStamped"](
        header=_header(writer, 0, f"fc{agent}/base_link"), child_frame_id=f"fc{agent}/camera_optical",
        transform=types["geometry_msgs/msg/Transform"](
            translation=_vector(writer, "Vector3", np.zeros(3)),
            rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )
    writer.write(f"{agent_namespace(agent)}/camera/mounting", msg)


def input_scenario(n: int, steps: int) -> Scenario:
    """The made-up run's scenario: a camera fixed to a level body (one latched mounting per drone)."""
    return Scenario(n_cameras=n, camera_mode="projection", steps=steps, camera_mount="rigid")


def write_input_bag(path: Path, *, n: int, steps: int) -> Path:
    """The made-up recorded inputs of an N-drone projection-mode run of ``steps`` steps."""
    scenario = input_scenario(n, steps)
    types_of = None
    start = _start_positions(n)
    target0 = np.array([0.0, 0.0, TARGET_Z_M])
    mountings = [look_at_optical(start[i], target0) for i in range(n)]  # level body, yaw 0: R_c = R_wc
    focal = focal_length_px(IMAGE_PX, scenario.angle_of_view)
    with open_run_writer(path, scenario_yaml=scenario_to_yaml(scenario), version="test") as writer:
        types_of = writer.typestore.types
        for i in range(n):
            _write_mounting(writer, i + 1, mountings[i])
        for k in range(steps):
            stamp = stamp_message(writer.typestore, k * DK)
            writer.write("/clock", types_of["rosgraph_msgs/msg/Clock"](clock=stamp), timestamp_ns=round(k * DK * 1e9))
            offset = np.array([k * DK * DRONE_SPEED, 0.0, 0.0])
            target = np.array([k * DK * TARGET_SPEED, 0.0, TARGET_Z_M])
            for i in range(n):
                agent = i + 1
                ns = agent_namespace(agent)
                position = start[i] + offset
                uv, in_front = project_points(target, position, mountings[i], focal)
                visible = bool(in_front[0]) and bool(np.all(np.abs(uv[0]) <= IMAGE_PX / 2))
                writer.write(f"{ns}/camera/projection", types_of["flycam_msgs/msg/Detection"](
                    header=_header(writer, k, f"fc{agent}/camera_optical"), agent_id=agent, step=k,
                    status=DETECTED if visible else NOT_VISIBLE,
                    u=float(uv[0, 0]) if visible else math.nan, v=float(uv[0, 1]) if visible else math.nan,
                    pixel_count=0,
                ))
                writer.write(f"{ns}/camera/camera_info", types_of["sensor_msgs/msg/CameraInfo"](
                    header=_header(writer, k, f"fc{agent}/camera_optical"), height=IMAGE_PX, width=IMAGE_PX,
                    distortion_model="plumb_bob", d=np.zeros(5), k=np.array([focal, 0, 50, 0, focal, 50, 0, 0, 1.0]),
                    r=np.eye(3).reshape(-1), p=np.array([focal, 0, 50, 0, 0, focal, 50, 0, 0, 0, 1.0, 0]),
                    binning_x=0, binning_y=0,
                    roi=types_of["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                                     do_rectify=False),
                ))
                pose = types_of["geometry_msgs/msg/Pose"](
                    position=_vector(writer, "Point", position - start[i]),
                    orientation=types_of["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                )
                twist = types_of["geometry_msgs/msg/Twist"](linear=_vector(writer, "Vector3", np.array(
                    [DRONE_SPEED, 0.0, 0.0])), angular=_vector(writer, "Vector3", np.zeros(3)))
                writer.write(f"{ns}/odom", types_of["nav_msgs/msg/Odometry"](
                    header=_header(writer, k, f"fc{agent}/odom"), child_frame_id=f"fc{agent}/base_link",
                    pose=types_of["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                    twist=types_of["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
                ))
                ring = [(i - 1) % n, (i + 1) % n]
                writer.write(f"{ns}/neighbours", types_of["flycam_msgs/msg/NeighbourReadings"](
                    header=_header(writer, k, f"fc{agent}/base_link_enu"), agent_id=agent, step=k,
                    neighbour_ids=np.array([j + 1 for j in ring], dtype=np.uint32),
                    relative_positions=[_vector(writer, "Vector3", start[j] - start[i]) for j in ring],
                ))
    return path
