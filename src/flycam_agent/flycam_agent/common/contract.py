"""The flycam contract in one place: topic and node names, frames, message codes, mode names, time.

Everything a process needs to talk to the others of a run (docs/INTERFACES.md), and nothing
else: a real-drone bridge, a new world, a recorder or an analysis tool imports this module without
importing pybullet, rclpy or the control law. The message codes mirror the constants of the
``flycam_msgs`` .msg files (a test reads the .msg files and checks every value).

Pure Python: no numpy, no rclpy, no message types.
"""

from __future__ import annotations

import re
from enum import IntEnum

__all__ = [
    "AGENT_NODE",
    "AGENT_OUTPUT_SUFFIXES",
    "AGENT_SENSOR_SUFFIXES",
    "AGENT_TOPIC_TYPES",
    "BAG_SCENARIO_KEY",
    "BAG_STATUS_KEY",
    "BAG_VERSION_KEY",
    "CAMERA_INFO",
    "CAMERA_MODES",
    "CAMERA_MOUNTS",
    "CLOCK_TOPIC",
    "CONSENSUS",
    "DETECTION",
    "ENU_FRAME",
    "GAIN_SCHEDULES",
    "GLOBAL_TOPIC_TYPES",
    "GOAL",
    "GROUND_TRUTH_TOPIC",
    "HEADING_MODES",
    "IMAGE",
    "LOST_STRATEGIES",
    "MARKERS_TOPIC",
    "MIN_RING_SIZE",
    "MISSING_DETECTION",
    "MOUNTING",
    "NEIGHBOURS",
    "NS_PER_S",
    "ODOM",
    "PREDICTED",
    "PROJECTION",
    "READY_TOPIC",
    "RECORDER_NODE",
    "STABILISED_MOUNTS",
    "STEP_ACK_TOPIC",
    "TAKEOFF_YAWS",
    "TARGET_FRAME",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TRACKING_MODES",
    "VIEW_RATIO_TOPIC",
    "WORLD_BACKENDS",
    "WORLD_FRAME",
    "WORLD_NODE",
    "DetectionStatus",
    "GoalBranch",
    "ShareKind",
    "agent_id_from_namespace",
    "agent_of_topic",
    "agent_output_readers",
    "base_link_enu_frame",
    "base_link_frame",
    "camera_optical_frame",
    "drone_namespace",
    "drone_topic",
    "ns_of_step",
    "odom_frame",
    "ready_name",
    "ring_neighbours",
    "step_of_ns",
    "world_output_readers",
]

# ----------------------------------------------------------------------------------------------- modes
CAMERA_MODES = ("rendered", "projection")
"""Camera modes: pybullet's rendered image (agents run their detector) or the ideal detector."""
CAMERA_MOUNTS = ("locked", "follow", "rigid")
"""Camera mounts (SPEC 2): stabilised at its k = 0 attitude, yaw with the body, fixed to the body."""
STABILISED_MOUNTS = ("locked", "follow")
"""Mounts that move the camera relative to the body: their report (``camera/mounting``) comes every step."""
HEADING_MODES = ("goal", "velocity", "hold")
"""Heading modes (SPEC 4): Eq. 10 (towards the goal), along v_i(k), or the take-off heading."""
TAKEOFF_YAWS = ("velocity", "target")
"""Body heading at k = 0: along the start velocity, or towards the formation centre."""
GAIN_SCHEDULES = ("off", "drift")
"""Beyond the paper: Eq. 4 as published, or the multi-phase gain schedule."""
LOST_STRATEGIES = ("off", "last_direction")
"""Beyond the paper: no push without a detection, or keep pushing where the target was last seen."""
TRACKING_MODES = ("paper", "robust")
"""The paper's Eq. 1-5 as published, or that plus the fixed robust extensions (flycam_agent/core/robust.py)."""
WORLD_BACKENDS = ("pybullet", "kinematic")
"""World implementations a world node (or the reference loop) can host."""


# ----------------------------------------------------------------------------------------------- codes
class DetectionStatus(IntEnum):
    """``flycam_msgs/Detection`` status: the target after the agent's noise and missed-detection model."""

    DETECTED = 0
    """Target found and kept; (u, v) valid."""
    NOT_VISIBLE = 1
    """No target pixels in the image."""
    DROPPED = 2
    """Target found but removed by the missed-detection model (p_m)."""


MISSING_DETECTION = 255
"""Not a message value: no Detection message of a camera arrived for a step (the judge counts it as not detecting)."""


class GoalBranch(IntEnum):
    """``flycam_msgs/Goal`` branch: which rule of Eq. 8 gave the goal."""

    CANDIDATE = 0
    """An error exceeded epsilon: the candidate x_cg,i is kept."""
    CIRCLE = 1
    """All errors <= epsilon: the circle intersection point p_c."""
    NO_INTERSECTION = 2
    """All errors <= epsilon but the circles do not meet: p_c = x_cg,i."""
    NO_NEIGHBOURS = 3
    """Fewer than two usable neighbours: the candidate x_cg,i is kept."""


class ShareKind(IntEnum):
    """``flycam_msgs/VelocityShare`` kind: which round of the formation rule a share belongs to."""

    PREDICTED = 0
    """v'_i(k), the vision-based prediction of Eq. 4 (round 1)."""
    CONSENSUS = 1
    """v_i(k), the neighbour mean of Eq. 5 (round 2)."""


# ----------------------------------------------------------------------------------------------- names
WORLD_NODE = "world"
RECORDER_NODE = "recorder"
"""Node names; the recorder's is also its name in the ready handshake."""
AGENT_NODE = "agent"
"""The agent node's name (in its namespace ``/fc<i>``)."""

CLOCK_TOPIC = "/clock"
GROUND_TRUTH_TOPIC = "/flycam/ground_truth"
STEP_ACK_TOPIC = "/flycam/step_ack"
READY_TOPIC = "/flycam/ready"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
MARKERS_TOPIC = "/flycam/markers"
"""The 3D scene the recorder adds to a bag (never on DDS): TF tree and markers."""
VIEW_RATIO_TOPIC = "/flycam/view_ratio"
"""The live judge's per-step measures."""
TARGET_FRAME = "target"
"""TF frame of the target (ground truth, in the bag's 3D scene)."""

# Per-drone topic suffixes, relative to the drone's namespace /fc<i>.
IMAGE = "camera/image_raw"
CAMERA_INFO = "camera/camera_info"
PROJECTION = "camera/projection"
MOUNTING = "camera/mounting"
ODOM = "odom"
NEIGHBOURS = "neighbours"
PREDICTED = "velocity/predicted"
CONSENSUS = "velocity/consensus"
DETECTION = "detection"
GOAL = "goal"

AGENT_SENSOR_SUFFIXES = (IMAGE, CAMERA_INFO, PROJECTION, MOUNTING, ODOM, NEIGHBOURS)
"""What the world (or a drone's drivers) publishes for each drone."""
AGENT_OUTPUT_SUFFIXES = (PREDICTED, CONSENSUS, DETECTION, GOAL)
"""What each agent publishes, one of each per step."""

GLOBAL_TOPIC_TYPES: dict[str, str] = {
    CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    GROUND_TRUTH_TOPIC: "flycam_msgs/msg/WorldState",
    STEP_ACK_TOPIC: "flycam_msgs/msg/StepAck",
    READY_TOPIC: "flycam_msgs/msg/StepAck",
    TF_TOPIC: "tf2_msgs/msg/TFMessage",
    TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    MARKERS_TOPIC: "visualization_msgs/msg/MarkerArray",
    VIEW_RATIO_TOPIC: "std_msgs/msg/Float64MultiArray",
}
"""Global topics -> message type (rosbags / rosidl name)."""
AGENT_TOPIC_TYPES: dict[str, str] = {
    IMAGE: "sensor_msgs/msg/Image",
    CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    PROJECTION: "flycam_msgs/msg/Detection",
    MOUNTING: "geometry_msgs/msg/TransformStamped",
    ODOM: "nav_msgs/msg/Odometry",
    NEIGHBOURS: "flycam_msgs/msg/NeighbourReadings",
    PREDICTED: "flycam_msgs/msg/VelocityShare",
    CONSENSUS: "flycam_msgs/msg/VelocityShare",
    DETECTION: "flycam_msgs/msg/Detection",
    GOAL: "flycam_msgs/msg/Goal",
}
"""Per-drone topic suffixes -> message type."""

BAG_SCENARIO_KEY = "flycam.scenario"
"""rosbag2 custom metadata: the resolved scenario YAML of the run."""
BAG_VERSION_KEY = "flycam.version"
"""rosbag2 custom metadata: the flycam version that recorded the bag."""
BAG_STATUS_KEY = "flycam.run_status"
"""rosbag2 custom metadata: whether the run was complete or stopped early."""

WORLD_FRAME = "world"
"""The simulation's world frame (ENU, origin at the target's start): ground truth only."""
ENU_FRAME = "enu"
"""Frame id of vectors that are ENU axes with no origin (velocity shares)."""

_NAMESPACE_RE = re.compile(r"^/fc([1-9][0-9]*)$")
_AGENT_TOPIC_RE = re.compile(r"^/fc([1-9][0-9]*)/(.+)$")


def drone_namespace(agent_id: int) -> str:
    """``/fc<i>`` for drone ``agent_id``."""
    return f"/fc{int(agent_id)}"


def drone_topic(agent_id: int, suffix: str) -> str:
    """Absolute topic name of drone ``agent_id``, e.g. ``drone_topic(3, GOAL) == "/fc3/goal"``."""
    return f"{drone_namespace(agent_id)}/{suffix}"


def ready_name(agent_id: int) -> str:
    """The agent's name in the ready handshake (``StepAck.node``): ``fc<i>``."""
    return f"fc{int(agent_id)}"


def agent_id_from_namespace(namespace: str) -> int:
    """The drone id of a node namespace ``/fc<i>`` (i >= 1); ValueError otherwise."""
    match = _NAMESPACE_RE.match(namespace)
    if match is None:
        raise ValueError(
            f"agent namespace {namespace!r} is not /fc<i> with i >= 1: start the agent with --ros-args -r __ns:=/fc3"
        )
    return int(match.group(1))


def agent_of_topic(topic: str) -> tuple[int, str] | None:
    """``(drone id, suffix)`` of a per-drone topic ``/fc<i>/<suffix>``; None for any other topic."""
    match = _AGENT_TOPIC_RE.match(topic)
    return None if match is None else (int(match.group(1)), match.group(2))


def odom_frame(agent_id: int) -> str:
    """``fc<i>/odom``: the drone's odometry frame (origin at take-off, ENU axes)."""
    return f"fc{int(agent_id)}/odom"


def base_link_frame(agent_id: int) -> str:
    """``fc<i>/base_link``: the body (x forward, y left, z up)."""
    return f"fc{int(agent_id)}/base_link"


def camera_optical_frame(agent_id: int) -> str:
    """``fc<i>/camera_optical``: x right, y down, z along the optical axis."""
    return f"fc{int(agent_id)}/camera_optical"


def base_link_enu_frame(agent_id: int) -> str:
    """``fc<i>/base_link_enu``: at the drone, ENU axes (the frame of its neighbour readings)."""
    return f"fc{int(agent_id)}/base_link_enu"


# ----------------------------------------------------------------------------------------------- graph
MIN_RING_SIZE = 3
"""The circle rule needs two neighbours: a ring of at least three drones."""


def ring_neighbours(n: int, agent_id: int, k: int = 2) -> tuple[int, ...]:
    """The k nearest ring neighbours of ``agent_id`` among ids 1..n, nearest first.

    Order: (i-1, i+1, i-2, i+2, ...) with wrap-around, e.g. n=6, id=1 -> (6, 2); n=8, id=1,
    k=4 -> (8, 2, 7, 3). So the first two (used by the circle rule) are the two adjacent drones.

    Raises:
        ValueError: n < 3, agent_id outside 1..n, k odd, k < 2 or k >= n.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < MIN_RING_SIZE:
        raise ValueError(f"ring size n must be an integer >= 3, got {n!r}")
    if isinstance(agent_id, bool) or not isinstance(agent_id, int) or not 1 <= agent_id <= n:
        raise ValueError(f"agent_id must be an integer in 1..{n}, got {agent_id!r}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 2 or k % 2 != 0 or k >= n:
        raise ValueError(f"neighbour count k must be even, >= 2 and < n = {n}, got {k!r}")
    out: list[int] = []
    for offset in range(1, k // 2 + 1):
        out.append((agent_id - 1 - offset) % n + 1)
        out.append((agent_id - 1 + offset) % n + 1)
    return tuple(out)


# ----------------------------------------------------------------------------------------------- readers
def agent_output_readers(neighbour_count: int, *, recorder: bool) -> dict[str, int]:
    """How many processes read each output topic of an agent (suffix -> count; docs/INTERFACES.md, "subscribers"):
    its ``neighbour_count`` ring neighbours (the velocity shares), the world or the flight controller (the goal)
    and, with ``recorder``, the recorder (all four). An agent is ready only when each of its writers has matched
    at least that many readers, so that none of them misses step 0 (a reader that is not even listed in the
    graph yet is counted too)."""
    also = 1 if recorder else 0
    return {PREDICTED: neighbour_count + also, CONSENSUS: neighbour_count + also, DETECTION: also, GOAL: 1 + also}


def world_output_readers(n: int, *, recorder: bool, own_clock_reader: bool) -> dict[str, int]:
    """How many processes read each per-step topic the world publishes for a run of ``n`` drones (suffix of a
    drone topic, or a global topic -> count): each drone's sensors are read by its agent and, with ``recorder``,
    the recorder; the ground truth by the recorder; /clock by every node of the run (each runs with
    use_sim_time: the ``n`` agents, the recorder, and the world itself when ``own_clock_reader``)."""
    also = 1 if recorder else 0
    per_drone = dict.fromkeys((IMAGE, PROJECTION, MOUNTING, ODOM, NEIGHBOURS), 1 + also)
    return {**per_drone, GROUND_TRUTH_TOPIC: also, CLOCK_TOPIC: n + also + (1 if own_clock_reader else 0)}


# ----------------------------------------------------------------------------------------------- time
NS_PER_S = 1_000_000_000


def ns_of_step(step: int, control_period: float) -> int:
    """Sim time [ns] of step k: exactly ``k * dk`` with dk rounded to whole nanoseconds."""
    return int(step) * round(control_period * NS_PER_S)


def step_of_ns(stamp_ns: int, control_period: float) -> int:
    """Step index of a sim time [ns] made by :func:`ns_of_step` (nearest step)."""
    return round(int(stamp_ns) / round(control_period * NS_PER_S))
