"""flycam messages to the measures' arrays: one reading of ``flycam_msgs/WorldState`` for every tool.

Duck-typed on the field names, so it takes rosbags message objects (bags: the judge, replay) and
rclpy ones (the live judge) alike. Pure numpy: no rclpy, no rosbags import (:func:`message_class`
imports a generated message package by name, for the ROS nodes that subscribe or publish by type name).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from flycam_agent.common.contract import NS_PER_S
from flycam_agent.common.geometry import quat_to_matrix
from flycam_tools.errors import ReplayError
from flycam_tools.metrics import GroundTruthSeries

__all__ = ["ground_truth_series", "message_class", "stamp_seconds"]


def stamp_seconds(header: Any) -> float:
    """Header stamp -> seconds (through integer nanoseconds, so k * 40 ms reads back as k * 0.04 s)."""
    return (int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)) / NS_PER_S


def ground_truth_series(messages: Sequence[Any]) -> GroundTruthSeries:
    """The :class:`GroundTruthSeries` of WorldState messages, one row per step in step order.

    A repeated step keeps its first message. The odometry origins come from the first message
    (None unless it has one per drone). Raises ``ValueError`` (one line, naming the step) when
    there is no message, the agent ids change, an array has the wrong length or a camera
    quaternion is zero.
    """
    if not messages:
        raise ValueError("no WorldState message")
    by_step: dict[int, Any] = {}
    for msg in messages:
        by_step.setdefault(int(msg.step), msg)
    rows = [by_step[s] for s in sorted(by_step)]
    first = rows[0]
    ids = np.asarray(list(first.agent_ids), dtype=np.int64)
    n = ids.size
    k = len(rows)
    target_position = np.empty((k, 3))
    target_velocity = np.empty((k, 3))
    drone_position = np.empty((k, n, 3))
    drone_orientation = np.empty((k, n, 4))
    drone_velocity = np.empty((k, n, 3))
    camera_rotation = np.empty((k, n, 3, 3))
    time = np.empty(k)
    for row, msg in enumerate(rows):
        step = int(msg.step)
        if not np.array_equal(np.asarray(list(msg.agent_ids), dtype=np.int64), ids):
            raise ValueError(f"agent_ids change at step {step} ({list(msg.agent_ids)} after {ids.tolist()})")
        lengths = {len(msg.drone_poses), len(msg.drone_velocities), len(msg.camera_orientations)}
        if lengths != {n}:
            raise ValueError(f"step {step}: {n} agent ids but arrays of lengths {sorted(lengths)}")
        time[row] = stamp_seconds(msg.header)
        p, v = msg.target_position, msg.target_velocity
        target_position[row] = (p.x, p.y, p.z)
        target_velocity[row] = (v.x, v.y, v.z)
        for i in range(n):
            pose = msg.drone_poses[i]
            q = pose.orientation
            c = msg.camera_orientations[i]
            vel = msg.drone_velocities[i]
            drone_position[row, i] = (pose.position.x, pose.position.y, pose.position.z)
            drone_orientation[row, i] = (q.x, q.y, q.z, q.w)
            drone_velocity[row, i] = (vel.x, vel.y, vel.z)
            try:
                camera_rotation[row, i] = quat_to_matrix((c.x, c.y, c.z, c.w))
            except ValueError as err:
                raise ValueError(f"step {step} camera {ids[i]}: {err}") from err
    origins = list(first.odom_origins)
    odom_origin = np.array([(o.x, o.y, o.z) for o in origins], dtype=float) if len(origins) == n else None
    return GroundTruthSeries(
        steps=np.array(sorted(by_step), dtype=np.int64),
        time=time,
        target_position=target_position,
        target_velocity=target_velocity,
        agent_ids=ids,
        drone_position=drone_position,
        drone_velocity=drone_velocity,
        camera_rotation=camera_rotation,
        focal_px=float(first.focal_length_px),
        width=int(first.image_width),
        height=int(first.image_height),
        drone_orientation=drone_orientation,
        odom_origin=odom_origin,
    )


def message_class(msgtype: str) -> type:
    """The rclpy message class of a type name ``pkg/msg/Name`` (imports ``pkg.msg``)."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ReplayError(f"message type {msgtype!r} is not of the form pkg/msg/Name")
    package, _, name = parts
    try:
        module = importlib.import_module(f"{package}.msg")
        cls = getattr(module, name)
    except (ImportError, AttributeError) as err:
        raise ReplayError(
            f"cannot import the message class of {msgtype} ({package}.msg.{name}): is {package} built and "
            f"launch_scripts/env.sh sourced?"
        ) from err
    if not isinstance(cls, type):
        raise ReplayError(f"{package}.msg.{name} is not a message class")
    return cls
