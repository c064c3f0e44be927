"""Reading and writing flycam run bags (rosbag2, MCAP storage) with rosbags, without rclpy.

A run bag holds the topic contract of the distributed system (see :func:`expected_topics`):
per drone i the namespace ``/fc<i>`` (camera, odometry, neighbour readings, velocity
shares, detections, goals), and globally ``/clock``, ``/flycam/ground_truth`` (one
flycam_msgs/WorldState per step, the judge's main input) and ``/flycam/step_ack``. The
rosbag2 metadata ``custom_data`` holds ``flycam.scenario`` (the resolved scenario as YAML
text), ``flycam.version`` and, written by the recorder when it closes the bag,
``flycam.run_status``: ``complete``, or ``stopped at step k of K`` when the run ended early
(Ctrl-C, a failed world): steps 0..k-1 of the K steps of the scenario were recorded.

- :func:`flycam_typestore`: the ROS 2 Jazzy typestore plus every flycam_msgs ``.msg``.
- Reading, the one reader every tool uses (judge, replay, open-loop, director, live metrics):
  :func:`open_bag` (a rosbags Reader in a context), :func:`iter_messages` (decoded or raw, in
  record order), :func:`iter_raw_messages` (:class:`BagMessage`), :func:`bag_topics`,
  :func:`bag_metadata`, and :func:`read_run`: a bag -> :class:`RunRecord` (ground truth and
  detection series as :mod:`flycam_tools.metrics` arrays, message counts, custom data, missing
  topics). :func:`ground_truth_series` turns WorldState messages into a series (also live).
- :func:`open_run_writer`: a :class:`RunWriter` context manager for the recorder and test
  fixtures; :func:`write_ground_truth` / :func:`write_detections` write whole series.

Every problem with a bag raises :class:`~flycam_tools.errors.BagError` with a one-line
message naming the file and the problem. Only what rosbags and its storage raise on broken
input becomes a BagError, and only around rosbags' own calls: an error in flycam's code stays a
traceback, not "not a bag".
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from flycam_agent.common import contract
from flycam_agent.common.contract import (
    BAG_SCENARIO_KEY as SCENARIO_KEY,
)
from flycam_agent.common.contract import (
    BAG_STATUS_KEY as RUN_STATUS_KEY,
)
from flycam_agent.common.contract import (
    BAG_VERSION_KEY as VERSION_KEY,
)
from flycam_agent.common.contract import (
    CLOCK_TOPIC,
    GROUND_TRUTH_TOPIC,
    NS_PER_S,
    STEP_ACK_TOPIC,
    WORLD_FRAME,
    agent_of_topic,
    drone_namespace,
)
from flycam_agent.common.geometry import FloatArray, matrix_to_quat
from flycam_tools.errors import BagError, MessageDefinitionError
from flycam_tools.messages import ground_truth_series, stamp_seconds
from flycam_tools.metrics import DETECTED, MISSING, DetectionSeries, GroundTruthSeries

__all__ = [
    "AGENT_TOPICS",
    "CLOCK_TOPIC",
    "DETECTION_TYPE",
    "GLOBAL_TOPICS",
    "GROUND_TRUTH_TOPIC",
    "NS_PER_S",
    "OPTIONAL_AGENT_TOPICS",
    "OPTIONAL_GLOBAL_TOPICS",
    "RUN_COMPLETE",
    "RUN_STATUS_KEY",
    "SCENARIO_KEY",
    "STEP_ACK_TOPIC",
    "VERSION_KEY",
    "WORLD_STATE_TYPE",
    "BagMessage",
    "RunRecord",
    "RunWriter",
    "agent_namespace",
    "bag_metadata",
    "bag_topics",
    "detection_message",
    "expected_topics",
    "flycam_msg_dir",
    "flycam_typestore",
    "iter_messages",
    "iter_raw_messages",
    "open_bag",
    "open_run_writer",
    "read_run",
    "stamp_message",
    "world_state_message",
    "write_detections",
    "write_ground_truth",
]

MSGS_PACKAGE = "flycam_msgs"
WORLD_STATE_TYPE = contract.GLOBAL_TOPIC_TYPES[GROUND_TRUTH_TOPIC]
DETECTION_TYPE = contract.AGENT_TOPIC_TYPES[contract.DETECTION]
DETECTION_SUFFIX = contract.DETECTION
IMAGE_SUFFIX = contract.IMAGE
PROJECTION_SUFFIX = contract.PROJECTION
RUN_COMPLETE = "complete"
ROSBAG2_VERSION: Literal[9] = 9
MCAP_MAGIC = b"\x89MCAP0\r\n"
METADATA_FILE = "metadata.yaml"

GLOBAL_TOPICS: dict[str, str] = {
    topic: contract.GLOBAL_TOPIC_TYPES[topic] for topic in (CLOCK_TOPIC, GROUND_TRUTH_TOPIC, STEP_ACK_TOPIC)
}
"""Global topics every run bag holds, and their types."""

AGENT_TOPICS: dict[str, str] = {
    suffix: contract.AGENT_TOPIC_TYPES[suffix]
    for suffix in (IMAGE_SUFFIX, contract.CAMERA_INFO, contract.ODOM, contract.NEIGHBOURS, contract.PREDICTED,
                   contract.CONSENSUS, DETECTION_SUFFIX, contract.GOAL)
}
"""Per-drone topics every run bag holds, relative to the namespace ``/fc<i>``, and their types."""

OPTIONAL_GLOBAL_TOPICS: dict[str, str] = {
    contract.READY_TOPIC: contract.GLOBAL_TOPIC_TYPES[contract.READY_TOPIC],
    # the 3D scene the recorder adds (flycam_tools.scene3d)
    **{topic: contract.GLOBAL_TOPIC_TYPES[topic]
       for topic in (contract.TF_TOPIC, contract.TF_STATIC_TOPIC, contract.MARKERS_TOPIC)},
}
OPTIONAL_AGENT_TOPICS: dict[str, str] = {
    PROJECTION_SUFFIX: DETECTION_TYPE,
    contract.MOUNTING: contract.AGENT_TOPIC_TYPES[contract.MOUNTING],
}
"""Topics of docs/INTERFACES.md a run may lack: type-checked when present, never reported missing."""
ALTERNATIVE_SUFFIXES: dict[str, str] = {IMAGE_SUFFIX: PROJECTION_SUFFIX}
"""A drone's images count as present when the simulation's projection mode published projections instead."""

# What rosbags (and the storage underneath) raise on unreadable input. A truncated or foreign
# file fails deep inside the storage plugins, so the low-level errors are here too; they are
# caught only around rosbags' calls (open_bag, _guarded, _decode), never around flycam's code.
_READ_ERRORS: tuple[type[BaseException], ...] = (
    ReaderError,
    SerdeError,
    OSError,
    ValueError,
    KeyError,
    IndexError,
    EOFError,
    struct.error,
)


def agent_namespace(agent_id: int) -> str:
    """ROS namespace of drone ``agent_id``: ``/fc<i>``."""
    return drone_namespace(agent_id)


def expected_topics(agent_ids: Iterable[int]) -> dict[str, str]:
    """Topic -> message type of a complete run with drones ``agent_ids`` (globals first)."""
    topics = dict(GLOBAL_TOPICS)
    for agent in agent_ids:
        for suffix, msgtype in AGENT_TOPICS.items():
            topics[f"{agent_namespace(agent)}/{suffix}"] = msgtype
    return topics


def _expected_type(topic: str) -> str | None:
    """The type a known topic (expected or optional) must have; None for a topic flycam does not define."""
    if topic in GLOBAL_TOPICS or topic in OPTIONAL_GLOBAL_TOPICS:
        return {**GLOBAL_TOPICS, **OPTIONAL_GLOBAL_TOPICS}[topic]
    parsed = agent_of_topic(topic)
    if parsed is None:
        return None
    return {**AGENT_TOPICS, **OPTIONAL_AGENT_TOPICS}.get(parsed[1])


def _is_detection_topic(topic: str) -> bool:
    parsed = agent_of_topic(topic)
    return parsed is not None and parsed[1] == DETECTION_SUFFIX


def _missing_topics(agents: Iterable[int], counts: Mapping[str, int]) -> tuple[str, ...]:
    missing = []
    for topic in expected_topics(agents):
        if counts.get(topic, 0) > 0:
            continue
        parsed = agent_of_topic(topic)
        alternative = ALTERNATIVE_SUFFIXES.get(parsed[1]) if parsed else None
        if parsed and alternative and counts.get(contract.drone_topic(parsed[0], alternative), 0) > 0:
            continue
        missing.append(topic)
    return tuple(sorted(missing))


def _msg_dir_candidates() -> list[Path]:
    """Where the flycam_msgs ``.msg`` files may be: installed prefixes first, then the source tree."""
    candidates = [
        Path(prefix) / "share" / MSGS_PACKAGE / "msg"
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
        if prefix
    ]
    repo = Path(__file__).resolve().parents[3]  # <repo>/src/flycam_tools/flycam_tools/bag.py
    candidates.append(repo / "src" / MSGS_PACKAGE / "msg")
    return candidates


def flycam_msg_dir() -> Path:
    """The first directory holding flycam_msgs ``.msg`` files (AMENT_PREFIX_PATH, then the source tree)."""
    candidates = _msg_dir_candidates()
    for directory in candidates:
        if directory.is_dir() and any(directory.glob("*.msg")):
            return directory
    raise MessageDefinitionError(
        "cannot find the flycam_msgs .msg files; looked in " + ", ".join(str(c) for c in candidates)
    )


def flycam_typestore() -> Typestore:
    """A new ROS 2 Jazzy typestore with every flycam_msgs message registered from its ``.msg`` file."""
    directory = flycam_msg_dir()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for msg_file in sorted(directory.glob("*.msg")):
        try:
            types.update(
                get_types_from_msg(msg_file.read_text(encoding="utf-8"), f"{MSGS_PACKAGE}/msg/{msg_file.stem}")
            )
        except (OSError, ValueError) as err:
            raise MessageDefinitionError(f"{msg_file}: cannot parse message definition: {err}") from err
    typestore.register(types)
    return typestore


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True, eq=False)
class RunRecord:
    """What :func:`read_run` found in a bag.

    Attributes:
        path: the bag that was read.
        ground_truth: the /flycam/ground_truth series; None if the bag has no such messages.
        detections: the /fc<i>/detection series (on the ground-truth steps and agents when there
            is ground truth); None if the bag has no detection messages.
        message_counts: messages per topic (every topic in the bag, zero counts included).
        topic_types: message type per topic.
        custom_data: the rosbag2 metadata ``custom_data`` (empty for a bare .mcap file).
        missing_topics: topics of :func:`expected_topics` (for the agents found) with no message, sorted
            (``camera/image_raw`` is not missing when the drone has ``camera/projection`` messages).
    """

    path: Path
    ground_truth: GroundTruthSeries | None
    detections: DetectionSeries | None
    message_counts: dict[str, int]
    topic_types: dict[str, str]
    custom_data: dict[str, str]
    missing_topics: tuple[str, ...]

    @property
    def scenario_yaml(self) -> str | None:
        """The resolved scenario (YAML text) stored by the recorder, if any."""
        return self.custom_data.get(SCENARIO_KEY)

    @property
    def version(self) -> str | None:
        """The flycam version stored by the recorder, if any."""
        return self.custom_data.get(VERSION_KEY)

    @property
    def run_status(self) -> str | None:
        """``"complete"``, ``"stopped at step k of K"``, or None for a bag that does not say."""
        return self.custom_data.get(RUN_STATUS_KEY)

    @property
    def agent_ids(self) -> tuple[int, ...]:
        """Drone ids of the run: from the ground truth, else the detections, else the topic names."""
        if self.ground_truth is not None:
            return tuple(int(i) for i in self.ground_truth.agent_ids)
        if self.detections is not None:
            return tuple(int(i) for i in self.detections.agent_ids)
        return _agents_from_topics(self.message_counts)


def _agents_from_topics(topics: Iterable[str]) -> tuple[int, ...]:
    ids = {p[0] for t in topics if (p := agent_of_topic(t)) and p[1] in AGENT_TOPICS}
    return tuple(sorted(ids))


def _check_mcap_file(file: Path) -> None:
    """Clear errors for the common ways an MCAP file is broken, before rosbags sees it."""
    try:
        size = file.stat().st_size
        with file.open("rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(0, size - len(MCAP_MAGIC)))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as err:
        raise BagError(f"{file}: cannot open: {err.strerror or err}") from err
    if size == 0:
        raise BagError(f"{file}: empty file (0 bytes), not an MCAP bag")
    if head != MCAP_MAGIC:
        raise BagError(f"{file}: not an MCAP file (bad magic bytes)")
    if tail != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC):
        raise BagError(f"{file}: truncated MCAP file (no end magic; was the recorder stopped before closing it?)")


def _resolve_bag(path: Path) -> Path:
    """The path to hand to rosbags: a rosbag2 directory or a bare .mcap file; BagError otherwise."""
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_dir():
        if not (path / METADATA_FILE).is_file():
            raise BagError(f"{path}: not a rosbag2 bag directory (no {METADATA_FILE})")
        for file in sorted(path.glob("*.mcap")):
            _check_mcap_file(file)
        return path
    if path.suffix == ".mcap":
        if (path.parent / METADATA_FILE).is_file():
            return _resolve_bag(path.parent)
        _check_mcap_file(path)
        return path
    raise BagError(f"{path}: not a bag (expected a rosbag2 directory or an .mcap file)")


def _check_schema(bag: Path, connections: Sequence[Connection], typestore: Typestore) -> None:
    for conn in connections:
        want = _expected_type(conn.topic)
        if want is not None and conn.msgtype != want:
            raise BagError(f"{bag}: topic {conn.topic} has type {conn.msgtype}, expected {want}")
        if want in (WORLD_STATE_TYPE, DETECTION_TYPE) and conn.digest:
            ours = typestore.hash_rihs01(conn.msgtype)
            if conn.digest != ours:
                raise BagError(
                    f"{bag}: topic {conn.topic} was recorded with another definition of {conn.msgtype} "
                    f"(hash {conn.digest}, this flycam_msgs has {ours})"
                )


def _ground_truth(bag: Path, messages: Sequence[Any]) -> GroundTruthSeries | None:
    if not messages:
        return None
    try:
        return ground_truth_series(messages)
    except ValueError as err:
        raise BagError(f"{bag}: {GROUND_TRUTH_TOPIC}: {err}") from err


def _detections(bag: Path, messages: Sequence[tuple[str, Any]], gt: GroundTruthSeries | None) -> DetectionSeries | None:
    if not messages:
        return None
    for topic, msg in messages:
        parsed = agent_of_topic(topic)
        if parsed is None or parsed[0] != int(msg.agent_id):
            raise BagError(f"{bag}: {topic} carries a detection of agent_id {msg.agent_id} (step {msg.step})")
    if gt is not None:
        steps, ids = gt.steps, gt.agent_ids
        unknown = sorted({int(m.agent_id) for _, m in messages} - {int(i) for i in ids})
        if unknown:
            raise BagError(f"{bag}: detections from agents {unknown} not in the ground truth agents {ids.tolist()}")
    else:
        steps = np.array(sorted({int(m.step) for _, m in messages}), dtype=np.int64)
        ids = np.array(sorted({int(m.agent_id) for _, m in messages}), dtype=np.int64)
    row_of = {int(s): r for r, s in enumerate(steps)}
    col_of = {int(a): c for c, a in enumerate(ids)}
    status = np.full((steps.size, ids.size), MISSING, dtype=np.int64)
    uv = np.full((steps.size, ids.size, 2), np.nan)
    time = np.full(steps.size, np.nan)
    for _, msg in messages:
        row = row_of.get(int(msg.step))
        if row is None:  # a detection for a step without ground truth: nothing to compare it with
            continue
        col = col_of[int(msg.agent_id)]
        if status[row, col] != MISSING:  # a repeated message keeps the first one
            continue
        status[row, col] = int(msg.status)
        if int(msg.status) == DETECTED:
            uv[row, col] = (msg.u, msg.v)
        if math.isnan(time[row]):
            time[row] = stamp_seconds(msg.header)
    try:
        return DetectionSeries(steps=steps, agent_ids=ids, status=status, uv=uv, time=time)
    except ValueError as err:
        raise BagError(f"{bag}: detections: {err}") from err


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: topic, type name (``pkg/msg/Name``), record time [ns, sim time], CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def _not_a_bag(bag: Path, err: BaseException) -> BagError:
    return BagError(f"{bag}: not a readable rosbag2 bag: {type(err).__name__}: {err}")


@contextmanager
def open_bag(path: str | os.PathLike[str]) -> Iterator[Reader]:
    """An open rosbags Reader of a run bag (a rosbag2 directory or a bare .mcap file).

    A missing, foreign, empty, truncated or corrupt bag raises a one-line :class:`BagError`
    (before anything is yielded). Read the messages with :func:`_guarded` (or the iterators of this
    module), so that a broken file met while reading raises one too.
    """
    bag = Path(path)
    source = _resolve_bag(bag)
    try:
        reader = Reader(source)
        reader.open()
    except _READ_ERRORS as err:
        raise _not_a_bag(bag, err) from err
    try:
        yield reader
    finally:
        with suppress(*_READ_ERRORS):  # a broken file may fail to close too; the read already reported it
            reader.close()


def _guarded(bag: Path, reader: Reader, connections: Sequence[Connection],
             start_ns: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
    """``reader.messages(connections, start=start_ns)`` with the storage's read errors turned into BagError (only
    those)."""
    if not connections:
        return
    iterator = iter(reader.messages(connections=connections, start=start_ns))
    while True:
        try:
            conn, timestamp, data = next(iterator)
        except StopIteration:
            return
        except _READ_ERRORS as err:
            raise _not_a_bag(bag, err) from err
        yield conn, int(timestamp), bytes(data)


def _decode(bag: Path, typestore: Typestore, data: bytes, conn: Connection) -> Any:
    try:
        return typestore.deserialize_cdr(data, conn.msgtype)
    except _READ_ERRORS as err:
        raise BagError(f"{bag}: cannot decode a {conn.msgtype} message on {conn.topic}: {err}") from err


def iter_messages(
    path: str | os.PathLike[str], *, topics: Iterable[str] | None = None, raw: bool = False,
    start_ns: int | None = None,
) -> Iterator[tuple[str, str, int, Any]]:
    """Yield ``(topic, msgtype, timestamp_ns, message)`` of a bag in record-time order.

    ``message`` is a rosbags message object (``raw=False``) or the CDR bytes. ``topics`` limits
    the topics read, ``start_ns`` skips the messages recorded before it. Raises
    :class:`~flycam_tools.errors.BagError` on an unreadable bag.
    """
    bag = Path(path)
    typestore = None if raw else flycam_typestore()
    wanted = None if topics is None else set(topics)
    with open_bag(bag) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, timestamp, data in _guarded(bag, reader, connections, start_ns):
            yield conn.topic, conn.msgtype, timestamp, data if typestore is None else _decode(bag, typestore, data,
                                                                                                conn)


def iter_raw_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
                      start_ns: int | None = None) -> Iterator[BagMessage]:
    """The messages of a bag (only ``topics`` when given; from ``start_ns`` on when given) in record-time order, as
    :class:`BagMessage`."""
    for topic, msgtype, timestamp, data in iter_messages(path, topics=topics, raw=True, start_ns=start_ns):
        yield BagMessage(topic, msgtype, timestamp, data)


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: its type name (``pkg/msg/Name``) and how many messages it holds."""

    msgtype: str
    count: int


def bag_topics(path: str | os.PathLike[str]) -> dict[str, TopicInfo]:
    """Every topic of a bag that holds at least one message."""
    topics: dict[str, TopicInfo] = {}
    with open_bag(path) as reader:
        for conn in reader.connections:
            old = topics.get(conn.topic)
            count = int(conn.msgcount) + (old.count if old is not None else 0)
            if count > 0:
                topics[conn.topic] = TopicInfo(conn.msgtype, count)
    return topics


def bag_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The bag's rosbag2 ``custom_data`` (``flycam.scenario``, ``flycam.version``, ``flycam.run_status``)."""
    with open_bag(path) as reader:
        return {str(k): str(v) for k, v in dict(reader.storage.metadata.custom or {}).items()}


def read_run(path: str | os.PathLike[str]) -> RunRecord:
    """Read a run bag (a rosbag2 directory, or a bare .mcap file) into a :class:`RunRecord`.

    Raises :class:`~flycam_tools.errors.BagError` when the path is missing, is not a bag,
    is empty (no messages), is truncated or corrupt, or a known topic has the wrong type or
    was recorded with another definition of the flycam message.
    """
    bag = Path(path)
    typestore = flycam_typestore()
    gt_messages: list[Any] = []
    det_messages: list[tuple[str, Any]] = []
    with open_bag(bag) as reader:
        if reader.message_count == 0:
            raise BagError(f"{bag}: empty bag (no messages)")
        connections = list(reader.connections)
        _check_schema(bag, connections, typestore)
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for conn in connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + int(conn.msgcount)
            types[conn.topic] = conn.msgtype
        custom = dict(reader.storage.metadata.custom or {})
        wanted = [c for c in connections if c.topic == GROUND_TRUTH_TOPIC or _is_detection_topic(c.topic)]
        for conn, _timestamp, data in _guarded(bag, reader, wanted):
            msg = _decode(bag, typestore, data, conn)
            if conn.topic == GROUND_TRUTH_TOPIC:
                gt_messages.append(msg)
            else:
                det_messages.append((conn.topic, msg))

    gt = _ground_truth(bag, gt_messages)
    det = _detections(bag, det_messages, gt)
    if gt is not None:
        agents: tuple[int, ...] = tuple(int(i) for i in gt.agent_ids)
    elif det is not None:
        agents = tuple(int(i) for i in det.agent_ids)
    else:
        agents = _agents_from_topics(counts)
    missing = _missing_topics(agents, counts)
    return RunRecord(
        path=bag,
        ground_truth=gt,
        detections=det,
        message_counts=counts,
        topic_types=types,
        custom_data={str(k): str(v) for k, v in custom.items()},
        missing_topics=missing,
    )


# --------------------------------------------------------------------------- writing


class RunWriter:
    """Writes a run bag: rosbag2 version 9, MCAP storage, flycam custom data. A context manager.

    Topics get a connection on first use (or :meth:`add_topic`); messages are either
    rosbags message objects (:meth:`write`, serialized with ``typestore.serialize_cdr``) or
    CDR bytes already serialized elsewhere, e.g. by rclpy (:meth:`write_raw`). On an
    exception inside the ``with`` block the bag is aborted (left without metadata.yaml).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        scenario_yaml: str,
        version: str,
        custom_data: Mapping[str, str] | None = None,
        typestore: Typestore | None = None,
    ) -> None:
        """Prepare (not yet open) a writer for a new bag directory ``path``, which must not exist."""
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else flycam_typestore()
        self._custom = {**(custom_data or {}), SCENARIO_KEY: scenario_yaml, VERSION_KEY: version}
        for key, value in self._custom.items():
            if not isinstance(value, str):
                raise ValueError(f"custom data {key!r} must be a string, got {type(value).__name__}")
        self._writer: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self.message_count = 0

    def open(self) -> RunWriter:
        """Create the bag directory and the MCAP file."""
        if self._writer is not None:
            raise BagError(f"{self.path}: writer already open")
        try:
            writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
            for key, value in self._custom.items():
                writer.set_custom_data(key, value)
            writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from err
        self._writer = writer
        return self

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"{self.path}: writer is not open")
        return self._writer

    def add_topic(self, topic: str, msgtype: str) -> Connection:
        """The connection of ``topic`` (created on first call); BagError if it already has another type."""
        existing = self._connections.get(topic)
        if existing is not None:
            if existing.msgtype != msgtype:
                raise BagError(f"{self.path}: topic {topic} already has type {existing.msgtype}, not {msgtype}")
            return existing
        if msgtype not in self.typestore.types:
            raise BagError(f"{self.path}: unknown message type {msgtype} for topic {topic}")
        try:
            conn = self._open_writer().add_connection(topic, msgtype, typestore=self.typestore)
        except WriterError as err:
            raise BagError(f"{self.path}: cannot add topic {topic}: {err}") from err
        self._connections[topic] = conn
        return conn

    def set_custom_data(self, key: str, value: str) -> None:
        """Set one rosbag2 ``custom_data`` entry (written into metadata.yaml at :meth:`close`)."""
        if not isinstance(value, str):
            raise ValueError(f"custom data {key!r} must be a string, got {type(value).__name__}")
        self._open_writer().set_custom_data(key, value)

    def add_topics(self, topics: Mapping[str, str]) -> None:
        """Register several topics (topic -> type) up front, e.g. ``expected_topics(agent_ids)``."""
        for topic, msgtype in topics.items():
            self.add_topic(topic, msgtype)

    def write_raw(self, topic: str, msgtype: str, data: bytes | memoryview, *, timestamp_ns: int) -> None:
        """Write one CDR-serialized message received at ``timestamp_ns`` [ns, sim time]."""
        if timestamp_ns < 0:
            raise ValueError(f"timestamp_ns must be >= 0, got {timestamp_ns}")
        conn = self.add_topic(topic, msgtype)
        try:
            self._open_writer().write(conn, int(timestamp_ns), data)
        except WriterError as err:
            raise BagError(f"{self.path}: cannot write to {topic}: {err}") from err
        self.message_count += 1

    def write(self, topic: str, msg: Any, *, timestamp_ns: int | None = None) -> None:
        """Write a rosbags message object; the record time defaults to ``msg.header.stamp`` [ns]."""
        msgtype = str(msg.__msgtype__)
        if timestamp_ns is None:
            header = getattr(msg, "header", None)
            if header is None:
                raise ValueError(f"a {msgtype} has no header: pass timestamp_ns for topic {topic}")
            timestamp_ns = int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)
        self.write_raw(topic, msgtype, self.typestore.serialize_cdr(msg, msgtype), timestamp_ns=timestamp_ns)

    def close(self) -> None:
        """Finish the MCAP file and write metadata.yaml."""
        writer = self._open_writer()
        self._writer = None
        try:
            writer.close()
        except (WriterError, OSError) as err:
            raise BagError(f"{self.path}: cannot close bag: {err}") from err

    def abort(self) -> None:
        """Stop writing without metadata.yaml (the bag is then unreadable by design)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()

    def __enter__(self) -> RunWriter:
        """Open if not open yet (``open_run_writer`` already opened it)."""
        return self if self._writer is not None else self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> Literal[False]:
        """Close, or abort on an exception."""
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def open_run_writer(
    path: str | os.PathLike[str],
    *,
    scenario_yaml: str,
    version: str,
    custom_data: Mapping[str, str] | None = None,
    typestore: Typestore | None = None,
) -> RunWriter:
    """Create a new run bag at ``path`` (a directory that must not exist) and return its open writer.

    Use as ``with open_run_writer(path, scenario_yaml=..., version=...) as writer: ...``.
    """
    return RunWriter(
        path, scenario_yaml=scenario_yaml, version=version, custom_data=custom_data, typestore=typestore
    ).open()


# --------------------------------------------------------------------------- message builders


def stamp_message(typestore: Typestore, time_s: float) -> Any:
    """builtin_interfaces/Time of ``time_s`` [s, sim time], rounded to whole nanoseconds."""
    if not (math.isfinite(time_s) and time_s >= 0.0):
        raise ValueError(f"stamp time must be finite and >= 0 s, got {time_s}")
    ns = round(time_s * NS_PER_S)
    return typestore.types["builtin_interfaces/msg/Time"](sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def world_state_message(typestore: Typestore, gt: GroundTruthSeries, row: int) -> Any:
    """flycam_msgs/WorldState of row ``row`` of ``gt``.

    Unknown optional fields are written as identity attitudes and zero odometry origins.
    """
    types = typestore.types
    point, vector = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Vector3"]
    quat, pose_t = types["geometry_msgs/msg/Quaternion"], types["geometry_msgs/msg/Pose"]

    def quaternion(q: Sequence[float] | FloatArray) -> Any:
        return quat(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    n = gt.n_agents
    identity = (0.0, 0.0, 0.0, 1.0)
    poses = [
        pose_t(
            position=point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=quaternion(gt.drone_orientation[row, i] if gt.drone_orientation is not None else identity),
        )
        for i, p in enumerate(gt.drone_position[row])
    ]
    origins = gt.odom_origin if gt.odom_origin is not None else np.zeros((n, 3))
    tp, tv = gt.target_position[row], gt.target_velocity[row]
    return types[WORLD_STATE_TYPE](
        header=types["std_msgs/msg/Header"](stamp=stamp_message(typestore, float(gt.time[row])), frame_id=WORLD_FRAME),
        step=int(gt.steps[row]),
        target_position=point(x=float(tp[0]), y=float(tp[1]), z=float(tp[2])),
        target_velocity=vector(x=float(tv[0]), y=float(tv[1]), z=float(tv[2])),
        agent_ids=gt.agent_ids.astype(np.uint32),
        drone_poses=poses,
        drone_velocities=[vector(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in gt.drone_velocity[row]],
        camera_orientations=[quaternion(matrix_to_quat(r)) for r in gt.camera_rotation[row]],
        odom_origins=[point(x=float(o[0]), y=float(o[1]), z=float(o[2])) for o in origins],
        focal_length_px=float(gt.focal_px),
        image_width=int(gt.width),
        image_height=int(gt.height),
    )


def detection_message(typestore: Typestore, det: DetectionSeries, row: int, col: int, *, time_s: float) -> Any:
    """flycam_msgs/Detection of camera ``col`` at row ``row`` of ``det``, stamped ``time_s`` [s]."""
    status = int(det.status[row, col])
    if status == MISSING:
        raise ValueError(f"row {row} camera {col} is MISSING: there is no message to write")
    agent = int(det.agent_ids[col])
    u, v = (float(det.uv[row, col, 0]), float(det.uv[row, col, 1])) if status == DETECTED else (math.nan, math.nan)
    return typestore.types[DETECTION_TYPE](
        header=typestore.types["std_msgs/msg/Header"](
            stamp=stamp_message(typestore, time_s), frame_id=f"fc{agent}/camera_optical"
        ),
        agent_id=agent,
        step=int(det.steps[row]),
        status=status,
        u=u,
        v=v,
        pixel_count=0,
    )


def write_ground_truth(writer: RunWriter, gt: GroundTruthSeries) -> None:
    """Write every row of ``gt`` to /flycam/ground_truth, stamped with its sim time."""
    for row in range(gt.n_steps):
        writer.write(GROUND_TRUTH_TOPIC, world_state_message(writer.typestore, gt, row))


def write_detections(writer: RunWriter, det: DetectionSeries, *, time_s: Sequence[float] | None = None) -> None:
    """Write every non-MISSING entry of ``det`` to /fc<i>/detection.

    Stamps come from ``time_s`` [s] (one per row), else ``det.time``; one of them is needed.
    """
    times = det.time if time_s is None else np.asarray(time_s, dtype=float)
    if times is None or len(times) != det.n_steps:
        raise ValueError(f"write_detections needs one stamp per step ({det.n_steps}), got {times}")
    for row in range(det.n_steps):
        for col, agent in enumerate(det.agent_ids):
            if det.status[row, col] != MISSING:
                writer.write(
                    f"{agent_namespace(int(agent))}/{DETECTION_SUFFIX}",
                    detection_message(writer.typestore, det, row, col, time_s=float(times[row])),
                )
