"""The hand-written CDR codecs (flycam_agent.ros.cdr) against rclpy's and rosbags' serialisation.

For random values (NaN, infinities and -0.0 included; frame ids of every length, so that every
alignment case comes up): decoding rclpy's bytes gives the message's fields, bit for bit; rclpy
deserialises the encoders' bytes into the same message; and the encoders' bytes equal rosbags'
serialisation exactly (rosbags writes zero padding, as the encoders do; Fast CDR leaves padding
uninitialised, so rclpy's bytes may differ from both in padding only). Bytes that are not such a
message (truncated anywhere, big endian, a string without its NUL) raise CdrError, one line.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Point, Pose, Quaternion, TransformStamped, Vector3  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from flycam_agent.ros import cdr  # noqa: E402
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, VelocityShare, WorldState  # noqa: E402
from flycam_tools.bag import flycam_typestore  # noqa: E402

CASES = 60
SPECIAL = (math.nan, math.inf, -math.inf, -0.0, 0.0, 5e-324, 1.7976931348623157e308)
TYPESTORE = flycam_typestore()


def _bits(value: float) -> bytes:
    return struct.pack("<d", value)


def _same(a: Any, b: Any) -> bool:
    """Equal, floats compared by their bits (NaN equals NaN, -0.0 differs from 0.0)."""
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, float) and isinstance(b, float) and _bits(a) == _bits(b)
    if isinstance(a, (tuple, list)) or isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


class _Random:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def float(self) -> float:
        if self.rng.random() < 0.2:
            return float(SPECIAL[self.rng.integers(len(SPECIAL))])
        return float(self.rng.normal(0.0, 10.0 ** self.rng.integers(-3, 4)))

    def floats(self, n: int) -> tuple[float, ...]:
        return tuple(self.float() for _ in range(n))

    def u32(self) -> int:
        return int(self.rng.integers(0, 2**32))

    def text(self) -> str:
        n = int(self.rng.integers(0, 24))
        return "".join(chr(int(c)) for c in self.rng.integers(ord("a"), ord("z") + 1, n))

    def stamp(self) -> int:
        return int(self.rng.integers(0, 2**31)) * cdr.NS_PER_S + int(self.rng.integers(0, cdr.NS_PER_S))

    def header(self) -> tuple[Header, int, str]:
        stamp, frame = self.stamp(), self.text()
        return _header(stamp, frame), stamp, frame


def _header(stamp: int, frame: str) -> Header:
    msg = Header(frame_id=frame)
    msg.stamp.sec, msg.stamp.nanosec = divmod(stamp, cdr.NS_PER_S)
    return msg


def _xyz(values: tuple[float, ...], cls: type = Vector3) -> Any:
    return cls(x=values[0], y=values[1], z=values[2])


def _quat(values: tuple[float, ...]) -> Quaternion:
    return Quaternion(x=values[0], y=values[1], z=values[2], w=values[3])


def _rosbags_bytes(data: bytes, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(data, msgtype), msgtype))


def _check_roundtrip(msg: Any, msgtype: str, decode: Callable[[bytes], tuple], expected: tuple,
                     encoded: bytes) -> None:
    """decode(rclpy's bytes) == expected; rclpy reads the encoder's bytes as msg; encoder == rosbags, byte for byte."""
    decoded = decode(serialize_message(msg))
    assert _same(tuple(decoded), expected), f"{msgtype}: decoded {decoded}, expected {expected}"
    assert _same(tuple(decode(encoded)), expected)
    again = serialize_message(deserialize_message(encoded, type(msg)))
    assert _same(tuple(decode(again)), expected)
    assert len(encoded) == len(serialize_message(msg))
    assert encoded == _rosbags_bytes(encoded, msgtype), f"{msgtype}: the encoder differs from rosbags"


@pytest.mark.parametrize("seed", range(CASES))
def test_odometry_transform_clock(seed: int) -> None:
    r = _Random(seed)
    header, stamp, frame = r.header()
    child = r.text()
    position, orientation, linear, angular = r.floats(3), r.floats(4), r.floats(3), r.floats(3)
    msg = Odometry(header=header, child_frame_id=child)
    msg.pose.pose.position = _xyz(position, Point)
    msg.pose.pose.orientation = _quat(orientation)
    msg.twist.twist.linear = _xyz(linear)
    msg.twist.twist.angular = _xyz(angular)
    zeros = (0.0,) * 36
    _check_roundtrip(msg, "nav_msgs/msg/Odometry", cdr.decode_odometry,
                     (stamp, frame, child, position, orientation, zeros, linear, angular, zeros),
                     cdr.encode_odometry(stamp, frame, child, position, orientation, linear, angular))
    covariance = r.floats(36)  # a foreign publisher's covariances are read too
    msg.pose.covariance = list(covariance)
    assert _same(cdr.decode_odometry(serialize_message(msg)).pose_covariance, covariance)

    translation, rotation = r.floats(3), r.floats(4)
    transform = TransformStamped(header=header, child_frame_id=child)
    transform.transform.translation = _xyz(translation)
    transform.transform.rotation = _quat(rotation)
    _check_roundtrip(transform, "geometry_msgs/msg/TransformStamped", cdr.decode_transform,
                     (stamp, frame, child, translation, rotation),
                     cdr.encode_transform(stamp, frame, child, translation, rotation))

    clock = cdr.encode_clock(stamp)
    assert deserialize_message(clock, Clock).clock == header.stamp
    assert cdr.stamp_ns(clock) == cdr.stamp_ns(serialize_message(msg)) == stamp


@pytest.mark.parametrize("seed", range(CASES))
def test_image(seed: int) -> None:
    r = _Random(seed)
    header, stamp, frame = r.header()
    height, width = int(r.rng.integers(0, 6)), int(r.rng.integers(0, 6))
    encoding = r.text()
    pixels = bytes(r.rng.integers(0, 256, height * width * 3, dtype=np.uint8))
    bigendian = int(r.rng.integers(0, 2))
    msg = Image(header=header, height=height, width=width, encoding=encoding, is_bigendian=bigendian,
                step=3 * width, data=pixels)
    _check_roundtrip(msg, "sensor_msgs/msg/Image", cdr.decode_image,
                     (stamp, frame, height, width, encoding, bigendian, 3 * width, pixels),
                     cdr.encode_image(stamp, frame, height, width, encoding, 3 * width, pixels,
                                      is_bigendian=bigendian))
    array = np.frombuffer(pixels, dtype=np.uint8).reshape(height, width, 3)  # the world's (H, W, 3) pixels
    assert cdr.encode_image(stamp, frame, height, width, encoding, 3 * width, array.data,
                            is_bigendian=bigendian) == cdr.encode_image(stamp, frame, height, width, encoding,
                                                                        3 * width, pixels, is_bigendian=bigendian)


@pytest.mark.parametrize("seed", range(CASES))
def test_flycam_messages(seed: int) -> None:
    r = _Random(seed)
    header, stamp, frame = r.header()
    agent, step, small = r.u32(), r.u32(), int(r.rng.integers(0, 256))

    velocity = r.floats(3)
    share = VelocityShare(header=header, agent_id=agent, step=step, kind=small, velocity=_xyz(velocity))
    _check_roundtrip(share, "flycam_msgs/msg/VelocityShare", cdr.decode_share,
                     (stamp, frame, agent, step, small, velocity),
                     cdr.encode_share(stamp, frame, agent, step, small, velocity))

    u, v, count = r.float(), r.float(), r.u32()
    detection = Detection(header=header, agent_id=agent, step=step, status=small, u=u, v=v, pixel_count=count)
    _check_roundtrip(detection, "flycam_msgs/msg/Detection", cdr.decode_detection,
                     (stamp, frame, agent, step, small, u, v, count),
                     cdr.encode_detection(stamp, frame, agent, step, small, u, v, count))

    position, heading, feedforward = r.floats(3), r.floats(3), r.floats(3)
    goal = Goal(header=header, agent_id=agent, step=step, position=_xyz(position, Point), heading=_xyz(heading),
                feedforward_velocity=_xyz(feedforward), branch=small)
    _check_roundtrip(goal, "flycam_msgs/msg/Goal", cdr.decode_goal,
                     (stamp, frame, agent, step, position, heading, feedforward, small),
                     cdr.encode_goal(stamp, frame, agent, step, position, heading, feedforward, small))

    n = int(r.rng.integers(0, 5))
    ids = tuple(r.u32() for _ in range(n))
    relative = tuple(r.floats(3) for _ in range(n))
    readings = NeighbourReadings(header=header, agent_id=agent, step=step, neighbour_ids=list(ids),
                                 relative_positions=[_xyz(x) for x in relative])
    _check_roundtrip(readings, "flycam_msgs/msg/NeighbourReadings", cdr.decode_neighbours,
                     (stamp, frame, agent, step, ids, relative),
                     cdr.encode_neighbours(stamp, frame, agent, step, ids, relative))

    node = r.text()
    ack = StepAck(header=header, node=node, step=step, message_count=agent)
    _check_roundtrip(ack, "flycam_msgs/msg/StepAck", cdr.decode_step_ack, (stamp, frame, node, step, agent),
                     cdr.encode_step_ack(stamp, frame, node, step, agent))


@pytest.mark.parametrize("seed", range(CASES))
def test_world_state(seed: int) -> None:
    r = _Random(seed)
    header, stamp, frame = r.header()
    n = int(r.rng.integers(0, 5))
    step, target, target_velocity = r.u32(), r.floats(3), r.floats(3)
    ids = tuple(r.u32() for _ in range(n))
    poses = tuple(r.floats(7) for _ in range(n))
    velocities = tuple(r.floats(3) for _ in range(n))
    cameras = tuple(r.floats(4) for _ in range(n))
    origins = tuple(r.floats(3) for _ in range(n))
    focal, width, height = r.float(), r.u32(), r.u32()
    msg = WorldState(header=header, step=step, target_position=_xyz(target, Point),
                     target_velocity=_xyz(target_velocity), agent_ids=list(ids),
                     drone_poses=[Pose(position=_xyz(q[:3], Point), orientation=_quat(q[3:])) for q in poses],
                     drone_velocities=[_xyz(x) for x in velocities], camera_orientations=[_quat(q) for q in cameras],
                     odom_origins=[_xyz(x, Point) for x in origins], focal_length_px=focal, image_width=width,
                     image_height=height)
    _check_roundtrip(msg, "flycam_msgs/msg/WorldState", cdr.decode_world_state,
                     (stamp, frame, step, target, target_velocity, ids, poses, velocities, cameras, origins, focal,
                      width, height),
                     cdr.encode_world_state(stamp, frame, step, target, target_velocity, ids, poses, velocities,
                                            cameras, origins, focal, width, height))


DECODERS: list[tuple[Callable[[bytes], Any], bytes]] = [
    (cdr.decode_odometry, cdr.encode_odometry(40_000_000, "fc1/odom", "fc1/base_link", (1, 2, 3), (0, 0, 0, 1),
                                              (1, 2, 3), (0, 0, 0))),
    (cdr.decode_transform, cdr.encode_transform(0, "fc1/base_link", "fc1/camera_optical", (0, 0, 0), (0, 0, 0, 1))),
    (cdr.decode_image, cdr.encode_image(0, "fc1/camera_optical", 2, 2, "rgb8", 6, bytes(12))),
    (cdr.decode_share, cdr.encode_share(0, "enu", 2, 0, 0, (1, 2, 3))),
    (cdr.decode_detection, cdr.encode_detection(0, "fc1/camera_optical", 1, 0, 0, 1.5, -2.5, 9)),
    (cdr.decode_goal, cdr.encode_goal(0, "fc1/odom", 1, 0, (1, 2, 3), (1, 0, 0), (0, 1, 0), 1)),
    (cdr.decode_neighbours, cdr.encode_neighbours(0, "fc1/base_link_enu", 1, 0, (2, 3), ((1, 2, 3), (4, 5, 6)))),
    (cdr.decode_step_ack, cdr.encode_step_ack(0, "", "recorder", 3, 50)),
    (cdr.decode_world_state, cdr.encode_world_state(0, "world", 0, (0, 0, 0), (0, 0, 0), (1,), ((0,) * 7,),
                                                    ((0, 0, 0),), ((0, 0, 0, 1),), ((0, 0, 0),), 150.0, 100, 100)),
]


@pytest.mark.parametrize(("decode", "data"), DECODERS, ids=[d.__name__ for d, _ in DECODERS])
def test_bad_bytes_raise_one_line_cdr_errors(decode: Callable[[bytes], Any], data: bytes) -> None:
    decode(data)  # the whole message is fine
    for cut in range(len(data)):  # cut anywhere: never a result, never another exception
        with pytest.raises(cdr.CdrError) as info:
            decode(data[:cut])
        assert "\n" not in str(info.value)
    with pytest.raises(cdr.CdrError, match="not a little-endian CDR message"):
        decode(b"\x00\x00\x00\x00" + data[4:])  # big endian
    broken = bytearray(data)
    broken[12 + struct.unpack_from("<I", data, 12)[0] - 1 + 4] = ord("x")  # the frame id loses its NUL
    with pytest.raises(cdr.CdrError, match="not NUL-terminated"):
        decode(bytes(broken))


def test_a_huge_sequence_count_is_rejected_before_reading() -> None:
    data = bytearray(cdr.encode_neighbours(0, "f", 1, 0, (2, 3), ((1, 2, 3), (4, 5, 6))))
    struct.pack_into("<I", data, 4 + 8 + 4 + 2 + 2 + 8, 2**31)  # the neighbour_ids count
    with pytest.raises(cdr.CdrError, match="does not fit"):
        cdr.decode_neighbours(bytes(data))


def test_stamps_outside_builtin_time_are_refused() -> None:
    with pytest.raises(cdr.CdrError, match="outside builtin_interfaces/Time"):
        cdr.encode_clock(-1)
    with pytest.raises(cdr.CdrError, match="outside builtin_interfaces/Time"):
        cdr.encode_clock(2**31 * cdr.NS_PER_S)
