"""Hand-written CDR codecs of the per-step flycam messages: raw bytes in, raw bytes out, no message objects.

The ROS edge of every per-step topic (docs/INTERFACES.md) turns DDS bytes into numbers and numbers
into DDS bytes. rclpy's generic path builds a Python message object per message (an Odometry: about
40 us to deserialise, 25 us to build and 9 us to serialise); the layouts of the messages the
agents, the world and the recorder exchange every step are fixed, so this module reads and writes
their bytes directly with :mod:`struct` (docs/PERFORMANCE.md, section 8). The types are the
standard ones (``sensor_msgs/Image``, ``nav_msgs/Odometry``, ``geometry_msgs/TransformStamped``,
...) and the flycam ones (``src/flycam_msgs/msg``): a node on the other side that uses rclpy or
rclcpp sees ordinary messages.

Encoding: plain CDR (XCDR1) little endian, the representation rmw_fastrtps uses: a 4-byte
encapsulation header ``00 01 00 00``, then the fields in declaration order, each primitive
aligned to its own size (at most 8) counted from the end of the encapsulation header; strings are
a uint32 length (terminating NUL included), the bytes and the NUL; sequences a uint32 count and
the elements; fixed arrays the elements alone. Padding is written as zeros (Fast CDR leaves it
uninitialised, so rclpy's bytes may differ from these in padding only; rosbags' match exactly).

Decoders return :class:`typing.NamedTuple` records with the message's field names (nested
messages flattened into tuples of floats) and raise :class:`CdrError`, one line, on bytes that are
not such a message (truncated, big endian, a bad string). They do not judge the values (NaN, a
wrong encoding): the nodes do, with the same messages as before.

Pure Python (struct): no rclpy, no message types, no numpy.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

__all__ = [
    "CdrError",
    "DetectionFields",
    "GoalFields",
    "ImageFields",
    "MarkerFields",
    "NeighbourFields",
    "OdometryFields",
    "ShareFields",
    "StepAckFields",
    "TransformFields",
    "WorldStateFields",
    "decode_detection",
    "decode_goal",
    "decode_image",
    "decode_neighbours",
    "decode_odometry",
    "decode_share",
    "decode_step_ack",
    "decode_transform",
    "decode_world_state",
    "encode_clock",
    "encode_detection",
    "encode_goal",
    "encode_image",
    "encode_marker_array",
    "encode_neighbours",
    "encode_odometry",
    "encode_share",
    "encode_step_ack",
    "encode_tf_message",
    "encode_transform",
    "encode_world_state",
    "stamp_ns",
]

NS_PER_S = 1_000_000_000
ENCAPSULATION = b"\x00\x01\x00\x00"
"""CDR_LE: plain CDR, little endian, no options."""
_START = len(ENCAPSULATION)  # alignment is counted from here

_U32 = struct.Struct("<I")
_BYTE = struct.Struct("<B")
_TIME = struct.Struct("<iI")  # builtin_interfaces/Time: sec (int32), nanosec (uint32)
_TWO_U32 = struct.Struct("<II")
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_D7 = struct.Struct("<7d")
_ODOM_BODY = struct.Struct("<85d")  # pose (7), covariance (36), twist (6), covariance (36)
_IMAGE_DIMS = _TWO_U32  # height, width
_IDS_STEP_KIND = struct.Struct("<IIB")  # agent_id, step, kind / status
_DETECTION_UV = struct.Struct("<2d")
_GOAL_BODY = struct.Struct("<9dB")  # position, heading, feed-forward velocity, branch
_FOCAL_SIZE = struct.Struct("<d")
_MARKER_KIND = struct.Struct("<3i")  # id, type, action
_MARKER_POSE_SCALE = struct.Struct("<10d")  # position, orientation, scale
_MARKER_COLOUR_LIFETIME = struct.Struct("<4fiIB")  # color, lifetime (sec, nanosec), frame_locked
_ZERO_COVARIANCE = (0.0,) * 36
_ZEROS = bytes(8)
_MAX_SIGNED = 2**31


@lru_cache(maxsize=256)
def _array(code: str, n: int) -> struct.Struct:
    """The layout of ``n`` consecutive primitives of struct ``code`` ("d": float64, "I": uint32)."""
    return struct.Struct(f"<{n}{code}")


class CdrError(ValueError):
    """The bytes are not a CDR message of the expected type (one line: what and where)."""


# ----------------------------------------------------------------------------------------------- reading
class _Reader:
    """A cursor over one CDR message; every read checks the bounds."""

    __slots__ = ("data", "pos", "what")

    def __init__(self, data: bytes | bytearray | memoryview, what: str) -> None:
        if len(data) < _START or data[0] != 0 or data[1] != 1:
            head = bytes(data[:_START]).hex(" ") if len(data) else "nothing"
            raise CdrError(f"{what}: not a little-endian CDR message (encapsulation header {head})")
        self.data = data
        self.pos = _START
        self.what = what

    def _need(self, size: int) -> None:
        if self.pos + size > len(self.data):
            raise CdrError(f"{self.what}: truncated at byte {self.pos} ({len(self.data)} bytes, "
                           f"{self.pos + size} needed)")

    def unpack(self, layout: struct.Struct, align: int) -> tuple:
        self.pos += -(self.pos - _START) % align
        self._need(layout.size)
        values = layout.unpack_from(self.data, self.pos)
        self.pos += layout.size
        return values

    def u32(self) -> int:
        value: int = self.unpack(_U32, 4)[0]
        return value

    def count(self, element_size: int) -> int:
        """A sequence length, checked against the bytes left (``element_size`` bytes per element at least)."""
        n = self.u32()
        if n * element_size > len(self.data) - self.pos:
            raise CdrError(f"{self.what}: a sequence of {n} elements at byte {self.pos - 4} does not fit in "
                           f"{len(self.data)} bytes")
        return n

    def string(self) -> str:
        length = self.count(1)
        if length == 0:  # not written by any DDS, but harmless
            return ""
        end = self.pos + length - 1
        if self.data[end] != 0:
            raise CdrError(f"{self.what}: the string at byte {self.pos - 4} is not NUL-terminated")
        try:
            text = bytes(self.data[self.pos:end]).decode("utf-8")
        except UnicodeDecodeError as err:
            raise CdrError(f"{self.what}: the string at byte {self.pos - 4} is not UTF-8") from err
        self.pos = end + 1
        return text

    def octets(self) -> bytes:
        n = self.count(1)
        out = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return out

    def header(self) -> tuple[int, str]:
        sec, nanosec = self.unpack(_TIME, 4)
        return sec * NS_PER_S + nanosec, self.string()


def stamp_ns(data: bytes | bytearray | memoryview, what: str = "message") -> int:
    """Time [ns] of the stamp a message starts with (a Header, or the Time of a Clock)."""
    sec, nanosec = _Reader(data, what).unpack(_TIME, 4)
    return int(sec) * NS_PER_S + int(nanosec)


class ImageFields(NamedTuple):
    """``sensor_msgs/Image``: stamp [ns], frame, size [px], encoding, row step [bytes], pixel bytes."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: bytes


def decode_image(data: bytes | bytearray | memoryview) -> ImageFields:
    """An Image message's fields (the pixels as bytes)."""
    r = _Reader(data, "Image")
    stamp, frame = r.header()
    height, width = r.unpack(_IMAGE_DIMS, 4)
    encoding = r.string()
    (is_bigendian,) = r.unpack(_BYTE, 1)
    row_step = r.u32()
    return ImageFields(stamp, frame, height, width, encoding, is_bigendian, row_step, r.octets())


class OdometryFields(NamedTuple):
    """``nav_msgs/Odometry``: pose [m; quaternion x, y, z, w] in ``frame_id``, twist [m/s; rad/s] in the child frame."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    pose_covariance: tuple[float, ...]
    linear: tuple[float, float, float]
    angular: tuple[float, float, float]
    twist_covariance: tuple[float, ...]


def decode_odometry(data: bytes | bytearray | memoryview) -> OdometryFields:
    """An Odometry message's fields."""
    r = _Reader(data, "Odometry")
    stamp, frame = r.header()
    child = r.string()
    v = r.unpack(_ODOM_BODY, 8)
    return OdometryFields(stamp, frame, child, v[0:3], v[3:7], v[7:43], v[43:46], v[46:49], v[49:85])


class TransformFields(NamedTuple):
    """``geometry_msgs/TransformStamped`` ``frame_id`` -> ``child_frame_id``: translation [m], rotation (x, y, z, w)."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def decode_transform(data: bytes | bytearray | memoryview) -> TransformFields:
    """A TransformStamped message's fields."""
    r = _Reader(data, "TransformStamped")
    stamp, frame = r.header()
    child = r.string()
    v = r.unpack(_D7, 8)
    return TransformFields(stamp, frame, child, v[0:3], v[3:7])


class NeighbourFields(NamedTuple):
    """``flycam_msgs/NeighbourReadings``: ids and relative positions r_ij [m, ENU] of the neighbours."""

    stamp_ns: int
    frame_id: str
    agent_id: int
    step: int
    neighbour_ids: tuple[int, ...]
    relative_positions: tuple[tuple[float, float, float], ...]


def decode_neighbours(data: bytes | bytearray | memoryview) -> NeighbourFields:
    """A NeighbourReadings message's fields."""
    r = _Reader(data, "NeighbourReadings")
    stamp, frame = r.header()
    agent_id, step = r.unpack(_TWO_U32, 4)
    n = r.count(4)
    ids = r.unpack(_array("I", n), 4) if n else ()
    m = r.count(24)
    flat = r.unpack(_array("d", 3 * m), 8) if m else ()
    positions = tuple(flat[3 * j:3 * j + 3] for j in range(m))
    return NeighbourFields(stamp, frame, agent_id, step, ids, positions)


class ShareFields(NamedTuple):
    """``flycam_msgs/VelocityShare``: sender, step, kind, velocity [m/s, ENU]."""

    stamp_ns: int
    frame_id: str
    agent_id: int
    step: int
    kind: int
    velocity: tuple[float, float, float]


def decode_share(data: bytes | bytearray | memoryview) -> ShareFields:
    """A VelocityShare message's fields."""
    r = _Reader(data, "VelocityShare")
    stamp, frame = r.header()
    agent_id, step, kind = r.unpack(_IDS_STEP_KIND, 4)
    return ShareFields(stamp, frame, agent_id, step, kind, r.unpack(_D3, 8))


class DetectionFields(NamedTuple):
    """``flycam_msgs/Detection``: status, centred image coordinates (u, v) [px], pixel count."""

    stamp_ns: int
    frame_id: str
    agent_id: int
    step: int
    status: int
    u: float
    v: float
    pixel_count: int


def decode_detection(data: bytes | bytearray | memoryview) -> DetectionFields:
    """A Detection message's fields."""
    r = _Reader(data, "Detection")
    stamp, frame = r.header()
    agent_id, step, status = r.unpack(_IDS_STEP_KIND, 4)
    u, v = r.unpack(_DETECTION_UV, 8)
    return DetectionFields(stamp, frame, agent_id, step, status, u, v, r.u32())


class GoalFields(NamedTuple):
    """``flycam_msgs/Goal``: position [m, odometry frame], heading, feed-forward velocity [m/s, ENU], branch."""

    stamp_ns: int
    frame_id: str
    agent_id: int
    step: int
    position: tuple[float, float, float]
    heading: tuple[float, float, float]
    feedforward_velocity: tuple[float, float, float]
    branch: int


def decode_goal(data: bytes | bytearray | memoryview) -> GoalFields:
    """A Goal message's fields."""
    r = _Reader(data, "Goal")
    stamp, frame = r.header()
    agent_id, step = r.unpack(_TWO_U32, 4)
    v = r.unpack(_GOAL_BODY, 8)
    return GoalFields(stamp, frame, agent_id, step, v[0:3], v[3:6], v[6:9], v[9])


class StepAckFields(NamedTuple):
    """``flycam_msgs/StepAck``: who, which step, how many messages."""

    stamp_ns: int
    frame_id: str
    node: str
    step: int
    message_count: int


def decode_step_ack(data: bytes | bytearray | memoryview) -> StepAckFields:
    """A StepAck message's fields."""
    r = _Reader(data, "StepAck")
    stamp, frame = r.header()
    node = r.string()
    step, count = r.unpack(_TWO_U32, 4)
    return StepAckFields(stamp, frame, node, step, count)


class WorldStateFields(NamedTuple):
    """``flycam_msgs/WorldState`` (ground truth): world frame, one entry per drone in every array.

    Poses are (x, y, z, qx, qy, qz, qw) [m; body to world].
    """

    stamp_ns: int
    frame_id: str
    step: int
    target_position: tuple[float, float, float]
    target_velocity: tuple[float, float, float]
    agent_ids: tuple[int, ...]
    drone_poses: tuple[tuple[float, ...], ...]
    drone_velocities: tuple[tuple[float, ...], ...]
    camera_orientations: tuple[tuple[float, ...], ...]
    odom_origins: tuple[tuple[float, ...], ...]
    focal_length_px: float
    image_width: int
    image_height: int


def _vectors(r: _Reader, width: int) -> tuple[tuple[float, ...], ...]:
    n = r.count(8 * width)
    if not n:
        return ()
    flat = r.unpack(_array("d", width * n), 8)
    return tuple(flat[width * j:width * j + width] for j in range(n))


def decode_world_state(data: bytes | bytearray | memoryview) -> WorldStateFields:
    """A WorldState message's fields."""
    r = _Reader(data, "WorldState")
    stamp, frame = r.header()
    step = r.u32()
    target = r.unpack(_D3, 8)
    target_velocity = r.unpack(_D3, 8)
    n = r.count(4)
    ids = r.unpack(_array("I", n), 4) if n else ()
    poses = _vectors(r, 7)
    velocities = _vectors(r, 3)
    cameras = _vectors(r, 4)
    origins = _vectors(r, 3)
    (focal,) = r.unpack(_FOCAL_SIZE, 8)
    width, height = r.unpack(_TWO_U32, 4)
    return WorldStateFields(stamp, frame, step, target, target_velocity, ids, poses, velocities, cameras, origins,
                            focal, width, height)


# ----------------------------------------------------------------------------------------------- writing
class _Writer:
    """Appends CDR fields to a buffer that starts with the encapsulation header; padding is zeros."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def pack(self, layout: struct.Struct, align: int, *values: float | int) -> None:
        pad = -(len(self.buf) - _START) % align
        if pad:
            self.buf += _ZEROS[:pad]
        self.buf += layout.pack(*values)

    def u32(self, value: int) -> None:
        self.pack(_U32, 4, value)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.u32(len(raw) + 1)
        self.buf += raw
        self.buf += b"\x00"

    def octets(self, data: bytes | bytearray | memoryview) -> None:
        raw = memoryview(data)  # a numpy array's buffer: its length counts rows, nbytes counts bytes
        self.u32(raw.nbytes)
        if raw.nbytes:
            self.buf += raw.cast("B") if raw.ndim != 1 or raw.itemsize != 1 else raw

    def header(self, stamp: int, frame_id: str) -> None:
        self.pack(_TIME, 4, *_split_stamp(stamp))
        self.string(frame_id)

    def doubles(self, values: Sequence[float]) -> None:
        self.pack(_array("d", len(values)), 8, *values)

    def vectors(self, rows: Sequence[Sequence[float]], width: int) -> None:
        self.u32(len(rows))
        if rows:
            flat = [float(x) for row in rows for x in row]
            if len(flat) != width * len(rows):
                raise CdrError(f"expected {width} values per element, got rows of {[len(row) for row in rows]}")
            self.doubles(flat)

    def done(self) -> bytes:
        return bytes(self.buf)


def _split_stamp(stamp: int) -> tuple[int, int]:
    """(sec, nanosec) of a time [ns] >= 0 that fits builtin_interfaces/Time."""
    sec, nanosec = divmod(int(stamp), NS_PER_S)
    if not 0 <= sec < _MAX_SIGNED:
        raise CdrError(f"stamp {stamp} ns is outside builtin_interfaces/Time")
    return sec, nanosec


def encode_clock(stamp: int) -> bytes:
    """``rosgraph_msgs/Clock`` of time ``stamp`` [ns]."""
    w = _Writer()
    w.pack(_TIME, 4, *_split_stamp(stamp))
    return w.done()


def encode_image(stamp: int, frame_id: str, height: int, width: int, encoding: str, row_step: int,
                 pixels: bytes | bytearray | memoryview, *, is_bigendian: int = 0) -> bytes:
    """``sensor_msgs/Image`` (``pixels``: height x row_step bytes)."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_IMAGE_DIMS, 4, height, width)
    w.string(encoding)
    w.pack(_BYTE, 1, is_bigendian)
    w.u32(row_step)
    w.octets(pixels)
    return w.done()


def encode_odometry(stamp: int, frame_id: str, child_frame_id: str, position: Sequence[float],
                    orientation: Sequence[float], linear: Sequence[float], angular: Sequence[float]) -> bytes:
    """``nav_msgs/Odometry``: pose in ``frame_id`` [m; quaternion x, y, z, w], twist in the child frame
    [m/s; rad/s], covariances zero (unknown)."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.string(child_frame_id)
    w.pack(_ODOM_BODY, 8, *position, *orientation, *_ZERO_COVARIANCE, *linear, *angular, *_ZERO_COVARIANCE)
    return w.done()


def encode_transform(stamp: int, frame_id: str, child_frame_id: str, translation: Sequence[float],
                     rotation: Sequence[float]) -> bytes:
    """``geometry_msgs/TransformStamped`` ``frame_id`` -> ``child_frame_id``: translation [m], rotation (x, y, z, w)."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.string(child_frame_id)
    w.pack(_D7, 8, *translation, *rotation)
    return w.done()


def encode_tf_message(transforms: Sequence[TransformFields]) -> bytes:
    """``tf2_msgs/TFMessage`` of ``transforms`` (each stamped and named in its own TransformFields)."""
    w = _Writer()
    w.u32(len(transforms))
    for t in transforms:
        w.header(t.stamp_ns, t.frame_id)
        w.string(t.child_frame_id)
        w.pack(_D7, 8, *t.translation, *t.rotation)
    return w.done()


class MarkerFields(NamedTuple):
    """One ``visualization_msgs/Marker`` as the 3D scene uses it (no per-point colours, texture, UVs or mesh;
    lifetime 0 = until replaced, not frame-locked): ``points`` are (x, y, z) rows [m], ``rgba`` in [0, 1]."""

    ns: str
    id: int
    type: int
    action: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    points: Sequence[Sequence[float]] = ()
    text: str = ""


def encode_marker_array(stamp: int, frame_id: str, markers: Sequence[MarkerFields]) -> bytes:
    """``visualization_msgs/MarkerArray`` of ``markers``, every header ``frame_id`` at ``stamp`` [ns]."""
    w = _Writer()
    w.u32(len(markers))
    for m in markers:
        w.header(stamp, frame_id)
        w.string(m.ns)
        w.pack(_MARKER_KIND, 4, m.id, m.type, m.action)
        w.pack(_MARKER_POSE_SCALE, 8, *m.position, *m.orientation, *m.scale)
        w.pack(_MARKER_COLOUR_LIFETIME, 4, *m.rgba, 0, 0, 0)  # lifetime 0 s 0 ns, frame_locked false
        w.vectors(m.points, 3)
        w.u32(0)  # colors
        w.string("")  # texture_resource
        w.header(0, "")  # texture: sensor_msgs/CompressedImage, empty
        w.string("")
        w.u32(0)
        w.u32(0)  # uv_coordinates
        w.string(m.text)
        w.string("")  # mesh_resource
        w.string("")  # mesh_file: filename, data
        w.u32(0)
        w.pack(_BYTE, 1, 0)  # mesh_use_embedded_materials
    return w.done()


def encode_neighbours(stamp: int, frame_id: str, agent_id: int, step: int, neighbour_ids: Sequence[int],
                      relative_positions: Sequence[Sequence[float]]) -> bytes:
    """``flycam_msgs/NeighbourReadings``: ids and r_ij [m, ENU], in the same order."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_TWO_U32, 4, agent_id, step)
    w.u32(len(neighbour_ids))
    if neighbour_ids:
        w.pack(_array("I", len(neighbour_ids)), 4, *neighbour_ids)
    w.vectors(relative_positions, 3)
    return w.done()


def encode_share(stamp: int, frame_id: str, agent_id: int, step: int, kind: int, velocity: Sequence[float]) -> bytes:
    """``flycam_msgs/VelocityShare``: velocity [m/s, ENU]."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_IDS_STEP_KIND, 4, agent_id, step, kind)
    w.pack(_D3, 8, *velocity)
    return w.done()


def encode_detection(stamp: int, frame_id: str, agent_id: int, step: int, status: int, u: float, v: float,
                     pixel_count: int) -> bytes:
    """``flycam_msgs/Detection``: (u, v) [px, centred image coordinates]."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_IDS_STEP_KIND, 4, agent_id, step, status)
    w.pack(_DETECTION_UV, 8, u, v)
    w.u32(pixel_count)
    return w.done()


def encode_goal(stamp: int, frame_id: str, agent_id: int, step: int, position: Sequence[float],
                heading: Sequence[float], feedforward_velocity: Sequence[float], branch: int) -> bytes:
    """``flycam_msgs/Goal``: position [m, odometry frame], heading (unit, ENU), feed-forward velocity [m/s, ENU]."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.pack(_TWO_U32, 4, agent_id, step)
    w.pack(_GOAL_BODY, 8, *position, *heading, *feedforward_velocity, branch)
    return w.done()


def encode_step_ack(stamp: int, frame_id: str, node: str, step: int, message_count: int) -> bytes:
    """``flycam_msgs/StepAck``."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.string(node)
    w.pack(_TWO_U32, 4, step, message_count)
    return w.done()


def encode_world_state(stamp: int, frame_id: str, step: int, target_position: Sequence[float],
                       target_velocity: Sequence[float], agent_ids: Sequence[int],
                       drone_poses: Sequence[Sequence[float]], drone_velocities: Sequence[Sequence[float]],
                       camera_orientations: Sequence[Sequence[float]], odom_origins: Sequence[Sequence[float]],
                       focal_length_px: float, image_width: int, image_height: int) -> bytes:
    """``flycam_msgs/WorldState``; ``drone_poses`` rows are (x, y, z, qx, qy, qz, qw) [m; body to world]."""
    w = _Writer()
    w.header(stamp, frame_id)
    w.u32(step)
    w.pack(_D3, 8, *target_position)
    w.pack(_D3, 8, *target_velocity)
    w.u32(len(agent_ids))
    if agent_ids:
        w.pack(_array("I", len(agent_ids)), 4, *agent_ids)
    w.vectors(drone_poses, 7)
    w.vectors(drone_velocities, 3)
    w.vectors(camera_orientations, 4)
    w.vectors(odom_origins, 3)
    w.pack(_FOCAL_SIZE, 8, focal_length_px)
    w.pack(_TWO_U32, 4, image_width, image_height)
    return w.done()
