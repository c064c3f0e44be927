"""flycam-live-view: watch a run in Foxglove while it flies (and a bag, with ``flycam-replay BAG --live``).

A Foxglove WebSocket server (``foxglove-sdk``) on ``ws://127.0.0.1:8765`` serves what a run bag holds
for its 3D scene and cameras, while the run goes:

- ``/tf_static``, ``/tf`` and ``/flycam/markers``: built by :class:`flycam_tools.scene3d.SceneBuilder`
  from the run's messages, the same builder the recorder writes into the bag with (one builder, two
  sinks: the live view and the bag cannot differ; a test compares them byte for byte);
- ``/fc<i>/camera/image_raw`` (rendered camera) and ``/fc<i>/camera/camera_info``, ``/fc<i>/detection``:
  the CDR bytes of the run, unchanged;
- ``/flycam/view_ratio``: JSON, one per step: ``step``, ``time`` [s], ``view_ratio`` (SPEC 7, the
  judge's number), ``detection_ratio`` (fraction of the N cameras that reported the target; null when
  a detection of the step is missing) and ``in_view`` (per drone, in id order).

Channels are advertised with their ROS 2 schemas (``ros2msg``, CDR), so Foxglove decodes them as it
decodes a bag, and ``docs/foxglove_layout.json`` works for both. Connect: Foxglove -> Open connection ->
Foxglove WebSocket -> ``ws://localhost:8765``.

It never slows the run: it is not part of the lockstep (nobody waits for it), its subscriptions are
keep-last (a slow live view loses old messages in its own queue, the writers never wait for it), it
builds the scene and decodes the ground truth only while a client is subscribed to a channel that needs
them, it skips a step when it has fallen more than ``MAX_LAG_STEPS`` behind the newest one it has seen,
and the SDK drops the oldest queued messages of a slow client (``message_backlog_size``). Latched
messages (``/tf_static``, camera infos) are sent again when a client subscribes.

It binds to loopback; ``--host`` another address only on request, with a warning in the log
(docs/SECURITY.md: anyone who can reach the port sees the run).

    flycam-live-view [--port 8765] [--host 127.0.0.1] --ros-args --params-file scenario.yaml
    python -m flycam_tools.live_view ...   (run_formation.sh --live starts it)

Errors print one line ``flycam-live-view: error: ...`` and exit 2 (a port in use, a bad scenario).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import foxglove
import rclpy
from foxglove.websocket import (
    Capability,
    PlaybackCommand,
    PlaybackControlRequest,
    PlaybackState,
    PlaybackStatus,
    ServerListener,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from flycam_agent.common.contract import (
    CAMERA_INFO,
    DETECTION,
    GROUND_TRUTH_TOPIC,
    IMAGE,
    MOUNTING,
    NS_PER_S,
    ODOM,
    STABILISED_MOUNTS,
    VIEW_RATIO_TOPIC,
    drone_topic,
)
from flycam_agent.common.scenario import Scenario
from flycam_agent.ros import cdr, ros_io
from flycam_tools.bag import bag_topics, flycam_typestore, iter_raw_messages, open_bag
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import BagError
from flycam_tools.messages import message_class
from flycam_tools.metrics import DETECTED, GroundTruthSeries, target_visible
from flycam_tools.recorder import run_topics
from flycam_tools.scene3d import SCENE_TOPICS, SceneBuilder, SceneMessage, ground_truth_of_cdr

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "MAX_LAG_STEPS",
    "PROG",
    "VIEW_RATIO_SCHEMA",
    "LiveServer",
    "LiveStep",
    "StepAssembler",
    "input_topics",
    "main",
    "served_topics",
    "view_ratio_record",
]

PROG = "flycam-live-view"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
MAX_LAG_STEPS = 5
"""A step more than this many steps older than the newest step seen is skipped (the live view is behind)."""
BACKLOG_MESSAGES = 256
"""Outgoing messages queued per client before the SDK drops the oldest (a slow client never blocks)."""
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
MAX_PORT = 65535
PAUSE_POLL_S = 0.02
"""How often a paused or finished bag replay looks for a play or seek request [s]."""
VIEW_RATIO_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "flycam view ratio of one step",
    "properties": {
        "step": {"type": "integer", "description": "step k"},
        "time": {"type": "number", "description": "t_k [s] (sim time)"},
        "view_ratio": {"type": "number", "description": "fraction of the N cameras whose image holds the target "
                                                         "centre (ground truth, SPEC 7)"},
        "detection_ratio": {"type": ["number", "null"],
                            "description": "fraction of the N cameras that reported the target; null when a "
                                           "detection of the step is missing"},
        "in_view": {"type": "array", "items": {"type": "boolean"}, "description": "per drone, in id order"},
    },
}
"""JSON schema of the /flycam/view_ratio channel."""


def input_topics(scenario: Scenario) -> tuple[dict[str, str], dict[str, str]]:
    """What the live view reads from a run: (per-step topics, latched topics), each topic -> type name.

    The recorder's topics of the run (:func:`flycam_tools.recorder.run_topics`: one table of the run's topics)
    that the scene and the channels need: the ground truth, and each drone's odometry, detection, image
    (rendered camera), camera mounting (per step when stabilised, latched when rigid) and camera info (latched).
    """
    wanted = (ODOM, DETECTION, IMAGE, MOUNTING, CAMERA_INFO)
    per_step: dict[str, str] = {}
    latched: dict[str, str] = {}
    for topic in run_topics(scenario):
        if topic.name == GROUND_TRUTH_TOPIC or (topic.name.startswith("/fc") and topic.name.endswith(wanted)):
            (per_step if topic.per_step else latched)[topic.name] = topic.msgtype
    return per_step, latched


def served_topics(topics: Mapping[str, str]) -> dict[str, str]:
    """The channels served for a run or a bag whose topics (-> type names) are ``topics``: the 3D scene and every
    camera image, camera info and detection among them (the view ratio channel comes on top)."""
    passed = (IMAGE, CAMERA_INFO, DETECTION)
    served = {name: msgtype for name, msgtype in SCENE_TOPICS}
    served.update({name: msgtype for name, msgtype in topics.items()
                   if name.startswith("/fc") and name.split("/", 2)[-1] in passed})
    return served


def view_ratio_record(truth: GroundTruthSeries, detections: Sequence[int | None]) -> dict[str, Any]:
    """The /flycam/view_ratio JSON of one step: ``truth`` a one-step series, ``detections`` each drone's detection
    status in id order (None: not received)."""
    visible = [bool(v) for v in target_visible(truth)[0]]
    known = all(status is not None for status in detections)
    return {
        "step": int(truth.steps[0]),
        "time": float(truth.time[0]),
        "view_ratio": sum(visible) / len(visible) if visible else math.nan,
        "detection_ratio": (sum(1 for s in detections if s == DETECTED) / len(detections)
                            if known and detections else None),
        "in_view": visible,
    }


@dataclass
class LiveStep:
    """A step handed out by :class:`StepAssembler`: its number and its messages (topic -> CDR bytes)."""

    step: int
    messages: dict[str, bytes] = field(default_factory=dict)


class StepAssembler:
    """Groups a run's per-step messages by step and hands back whole steps, oldest first, never waiting long.

    A step is handed back when every ``expected`` topic is in, or, with what it has, once a message of
    a step ``lag_steps`` later has come (a drone that went silent must not stop the view); a step that
    comes more than ``max_lag`` steps behind the newest step seen is dropped (the live view is behind:
    showing old steps late helps nobody). Messages of steps already handed back are ignored.
    Pure Python: no ROS, no clock.
    """

    def __init__(self, expected: Iterable[str], *, lag_steps: int = 2, max_lag: int = MAX_LAG_STEPS) -> None:
        self.expected = frozenset(expected)
        self.lag_steps = lag_steps
        self.max_lag = max_lag
        self.pending: dict[int, LiveStep] = {}
        self.next_step = 0  # steps before it were handed back or dropped
        self.newest = -1
        self.dropped = 0
        self.partial = 0
        self.ignored = 0

    def add(self, topic: str, step: int, data: bytes) -> list[LiveStep]:
        """One message; returns the steps it completes (possibly none), in step order."""
        if step < self.next_step:
            self.ignored += 1
            return []
        self.newest = max(self.newest, step)
        self.pending.setdefault(step, LiveStep(step)).messages[topic] = data
        out: list[LiveStep] = []
        for s in sorted(self.pending):
            entry = self.pending[s]
            complete = self.expected <= entry.messages.keys()
            if not complete and self.newest < s + self.lag_steps:
                break  # still waiting for this step (and so for the later ones: steps go out in order)
            del self.pending[s]
            self.next_step = s + 1
            if self.newest - s > self.max_lag:
                self.dropped += 1
                continue
            self.partial += 0 if complete else 1
            out.append(entry)
        return out


class LiveServer:
    """The Foxglove WebSocket sink: one channel per served topic (ROS 2 schema, CDR), the view ratio (JSON).

    Args:
        topics: topic -> type name (``pkg/msg/Name``) of the channels to serve.
        typestore: rosbags typestore that knows those types (for their ros2msg schemas).
        host, port: where to listen (port 0: any free port; :attr:`port` tells).
        latched: topics whose last messages are sent again when a client subscribes to them.
        playback: a foxglove ServerListener and the bag's time range [ns] for ranged playback (replay);
            None for a live run (the server announces the run's time instead).
    """

    def __init__(self, topics: Mapping[str, str], typestore: Any, *, host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, latched: Iterable[str] = (),
                 playback: tuple[Any, tuple[int, int]] | None = None) -> None:
        self.context = foxglove.Context()
        self.latched = set(latched)
        self._latched_data: dict[str, list[tuple[bytes, int]]] = {}
        self._resend: set[str] = set()
        self._lock = threading.Lock()
        self.channels: dict[str, foxglove.Channel] = {}
        for topic, msgtype in topics.items():
            schema, _ = typestore.generate_msgdef(msgtype)
            self.channels[topic] = foxglove.Channel(
                topic, message_encoding="cdr", context=self.context,
                schema=foxglove.Schema(name=msgtype, encoding="ros2msg", data=schema.encode()))
        self.view_ratio = foxglove.Channel(
            VIEW_RATIO_TOPIC, message_encoding="json", context=self.context,
            schema=foxglove.Schema(name="flycam.ViewRatio", encoding="jsonschema",
                                   data=json.dumps(VIEW_RATIO_SCHEMA).encode()))
        listener = _Listener(self, playback[0] if playback is not None else None)
        options: dict[str, Any] = {}
        if playback is not None:
            options["playback_time_range"] = playback[1]
        else:
            options["capabilities"] = [Capability.Time]
        try:
            self.server = foxglove.start_server(name="flycam", host=host, port=port, context=self.context,
                                                server_listener=listener, message_backlog_size=BACKLOG_MESSAGES,
                                                **options)
        except Exception as err:  # the SDK raises its own error type for a port in use or a bad address
            raise OSError(f"cannot serve on {host}:{port}: {err}") from err

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self.server.port)

    def wants(self, topic: str) -> bool:
        """A client is subscribed to ``topic``'s channel."""
        channel = self.channels.get(topic) if topic != VIEW_RATIO_TOPIC else self.view_ratio
        return channel is not None and channel.has_sinks()

    def log(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Send a message's CDR on its channel (kept, when latched, for clients that subscribe later)."""
        channel = self.channels.get(topic)
        if channel is None:
            return
        if topic in self.latched:
            with self._lock:
                kept = self._latched_data.setdefault(topic, [])
                if topic != SCENE_TOPICS[0][0]:  # a camera info: the latest counts; /tf_static: every one counts
                    kept.clear()
                if (bytes(data), stamp_ns) not in kept:  # a replay sends its latched messages again after a seek
                    kept.append((bytes(data), stamp_ns))
        channel.log(bytes(data), log_time=stamp_ns)

    def log_scene(self, message: SceneMessage, stamp_ns: int) -> None:
        """Send a scene message (its CDR, as the recorder writes it into the bag)."""
        if message.topic in self.latched or self.wants(message.topic):
            self.log(message.topic, message.data, stamp_ns)

    def log_view_ratio(self, record: Mapping[str, Any], stamp_ns: int) -> None:
        """Send one step's /flycam/view_ratio record."""
        self.view_ratio.log(json.dumps(dict(record)).encode(), log_time=stamp_ns)

    def clock(self, stamp_ns: int) -> None:
        """Announce the run's time to the clients (a live run's timeline)."""
        self.server.broadcast_time(stamp_ns)

    def request_resend(self, topic: str) -> None:
        """A client subscribed to ``topic`` (called from the server's thread): send its latched messages again."""
        if topic in self.latched:
            with self._lock:
                self._resend.add(topic)

    def resend_latched(self) -> None:
        """Send the kept latched messages of every topic a client asked for since the last call."""
        with self._lock:
            topics, self._resend = self._resend, set()
            kept = {t: list(self._latched_data.get(t, [])) for t in topics}
        for topic, messages in kept.items():
            for data, stamp in messages:
                self.channels[topic].log(data, log_time=stamp)

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.server.stop()


class _Listener(ServerListener):
    """foxglove ServerListener: subscriptions ask for latched messages again; playback requests go to the player."""

    def __init__(self, server: LiveServer, playback: Any) -> None:
        self.live = server
        self.playback = playback

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.live.request_resend(channel.topic)

    def on_playback_control_request(self, request: Any) -> Any:
        return self.playback.on_playback_control_request(request) if self.playback is not None else None


class LiveView:
    """The live view of one run, without ROS: feed it the run's CDR messages (:meth:`on_message`)."""

    def __init__(self, scenario: Scenario, typestore: Any, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 log: Callable[[str], None] = print) -> None:
        self.per_step, latched = input_topics(scenario)
        self.latched_inputs = latched
        self.ids = list(range(1, scenario.n_cameras + 1))
        self.period_ns = round(scenario.control_period * NS_PER_S)
        self.builder = SceneBuilder(typestore, self.ids, stabilised=scenario.camera_mount in STABILISED_MOUNTS,
                                    target_size=scenario.target_size)
        served = served_topics({**self.per_step, **latched})
        self.server = LiveServer(served, typestore, host=host, port=port,
                                 latched=[SCENE_TOPICS[0][0], *(t for t in latched if t in served)])
        self.assembler = StepAssembler(self.per_step)
        self.log = log
        self.steps_sent = 0
        self.rejected = 0
        self.cpu_start: float | None = None  # CPU time of the process [s] at the first step (SDK threads included)

    def on_message(self, topic: str, data: bytes) -> None:
        """One message of the run (its CDR), on one of :func:`input_topics`."""
        try:
            stamp = cdr.stamp_ns(data, topic)
        except ValueError as err:
            self.rejected += 1
            self.log(f"{topic}: {err}")
            return
        if topic in self.latched_inputs:
            if topic.endswith(MOUNTING):  # a rigid camera's mounting: a static transform of the scene
                self.server.log_scene(self.builder.latched_mounting(data, stamp), stamp)
            self.server.log(topic, data, stamp)
            return
        for step in self.assembler.add(topic, round(stamp / self.period_ns), data):
            self._send(step)

    def _send(self, step: LiveStep) -> None:
        if self.cpu_start is None:
            self.cpu_start = time.process_time()
        stamp = step.step * self.period_ns
        self.server.resend_latched()
        self.server.clock(stamp)
        truth = None
        wants_tf, wants_markers = self.server.wants(SCENE_TOPICS[1][0]), self.server.wants(SCENE_TOPICS[2][0])
        wants_scene = wants_tf or wants_markers or not self.builder.origins_built
        gt = step.messages.get(GROUND_TRUTH_TOPIC)
        if gt is not None and (wants_scene or self.server.wants(VIEW_RATIO_TOPIC)):
            try:
                truth = self.builder.truth(gt)
            except ValueError as err:
                self.rejected += 1
                self.log(f"step {step.step}: ground truth unusable: {err}")
        if wants_scene:
            for message in self.builder.step(step.messages, stamp, truth, tf=wants_tf, markers=wants_markers):
                self.server.log_scene(message, stamp)
        for topic, data in step.messages.items():
            if self.server.wants(topic):
                self.server.log(topic, data, stamp)
        if truth is not None and self.server.wants(VIEW_RATIO_TOPIC):
            statuses = []
            for i in self.ids:
                det = step.messages.get(drone_topic(i, DETECTION))
                statuses.append(cdr.decode_detection(det).status if det is not None else None)
            self.server.log_view_ratio(view_ratio_record(truth, statuses), stamp)
        self.steps_sent += 1

    def summary(self) -> str:
        """One line: steps sent, skipped, partial, rejected, and this process's CPU time per step served."""
        a = self.assembler
        cpu = time.process_time() - self.cpu_start if self.cpu_start is not None else 0.0
        per_step = f"{1e3 * cpu / self.steps_sent:.2f} ms" if self.steps_sent else "n/a"
        return (f"{self.steps_sent} steps served, {a.dropped} skipped (behind), {a.partial} with messages missing, "
                f"{self.rejected} messages rejected; CPU from the first step on {cpu:.2f} s ({per_step} per step "
                f"served)")

    def close(self) -> None:
        """Stop serving."""
        self.server.close()


def connect_hint(host: str, port: int) -> str:
    """The one line that says how to connect Foxglove."""
    shown = "localhost" if host in LOOPBACK_HOSTS else host
    return f"live view: Foxglove -> Open connection -> Foxglove WebSocket -> ws://{shown}:{port}"


def check_host(host: str, warn: Callable[[str], None]) -> None:
    """Warn (one line) when the live view is asked to listen beyond loopback."""
    if host not in LOOPBACK_HOSTS:
        warn(f"live view listening on {host}, not loopback: anyone who can reach the port on that address sees the "
             f"run's images, poses and scenario (docs/SECURITY.md)")


@dataclass
class PlayStats:
    """What a bag served live sent: messages, steps (view ratio records), seeks."""

    messages: int = 0
    steps: int = 0
    seeks: int = 0


class BagPlayer:
    """Serves a run bag to Foxglove as :class:`LiveView` serves a run: the same channels (the bag's own scene,
    images, camera infos, detections and the view ratio from its ground truth), at ``rate`` x the recorded
    pace, with Foxglove's play / pause / speed / seek (ranged playback).

    The CDR bytes are the bag's, unchanged. After a seek, or when a client subscribes, the latched messages
    (``/tf_static``, camera infos) are sent again. At the end the server stays up (the client may seek back)
    until :meth:`run`'s ``stop()`` is true.
    """

    def __init__(self, bag: str | Path, *, rate: float = 1.0, host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT) -> None:
        if not rate > 0 or not math.isfinite(rate):
            raise ValueError(f"--rate must be a positive number, got {rate}")
        self.bag = Path(bag)
        self.rate = rate
        topics = {name: info.msgtype for name, info in bag_topics(self.bag).items()}
        self.served = {name: msgtype for name, msgtype in served_topics(topics).items() if name in topics}
        self.latched = [name for name in self.served if name == SCENE_TOPICS[0][0] or name.endswith(CAMERA_INFO)]
        self.read_topics = [*self.served, *([GROUND_TRUTH_TOPIC] if GROUND_TRUTH_TOPIC in topics else [])]
        with open_bag(self.bag) as reader:
            self.start_ns, self.end_ns = int(reader.start_time), int(reader.end_time)
        self.typestore = flycam_typestore()
        self.latched_messages = list(iter_raw_messages(self.bag, topics=self.latched))
        self._lock = threading.Lock()
        self.playing = True
        self.speed = 1.0
        self.position_ns = self.start_ns
        self.seek_ns: int | None = None
        self.stats = PlayStats()
        self.server = LiveServer(self.served, self.typestore, host=host, port=port, latched=self.latched,
                                 playback=(self, (self.start_ns, self.end_ns)))

    def on_playback_control_request(self, request: PlaybackControlRequest) -> PlaybackState:
        """Foxglove's play / pause / speed / seek (called from the server's thread)."""
        with self._lock:
            self.playing = request.playback_command == PlaybackCommand.Play
            if request.playback_speed > 0:
                self.speed = float(request.playback_speed)
            did_seek = request.seek_time is not None
            if request.seek_time is not None:
                self.seek_ns = min(max(int(request.seek_time), self.start_ns), self.end_ns)
                self.position_ns = self.seek_ns
            return PlaybackState(status=self._status(), current_time=self.position_ns, playback_speed=self.speed,
                                 did_seek=did_seek, request_id=request.request_id)

    def _status(self) -> PlaybackStatus:
        if self.position_ns >= self.end_ns and self.seek_ns is None:
            return PlaybackStatus.Ended
        return PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused

    def _send_latched(self, until_ns: int) -> None:
        for message in self.latched_messages:
            if message.timestamp_ns <= until_ns:
                self.server.log(message.topic, message.data, message.timestamp_ns)

    def run(self, stop: Callable[[], bool] = lambda: False, *, stay: bool = True) -> PlayStats:
        """Play from the start; follow seeks; after the end, wait for a seek back (``stay``) until ``stop()``."""
        start = self.start_ns
        self._send_latched(start)
        while not stop():
            seeked = self._play_from(start, stop)
            if seeked is not None:
                start = seeked
                self.stats.seeks += 1
                self._send_latched(start)
                continue
            with self._lock:
                self.position_ns = self.end_ns
            self.server.server.broadcast_playback_state(PlaybackState(
                status=PlaybackStatus.Ended, current_time=self.end_ns, playback_speed=self.speed, did_seek=False,
                request_id=None))
            if not stay:
                break
            while not stop():  # the end: wait for a seek back
                time.sleep(PAUSE_POLL_S)
                with self._lock:
                    seek, self.seek_ns = self.seek_ns, None
                if seek is not None:
                    start = seek
                    self.stats.seeks += 1
                    self._send_latched(start)
                    break
        return self.stats

    def _play_from(self, start_ns: int, stop: Callable[[], bool]) -> int | None:
        """Send the messages from ``start_ns`` at the requested pace; the time of a seek that cut it short, or None
        at the end."""
        anchor_wall, anchor_ns = time.monotonic(), start_ns
        pending_truth: tuple[GroundTruthSeries, dict[int, int]] | None = None
        for message in iter_raw_messages(self.bag, topics=self.read_topics, start_ns=start_ns):
            while True:  # pause, seek, pace
                if stop():
                    return None
                with self._lock:
                    seek, self.seek_ns = self.seek_ns, None
                    playing, speed = self.playing, self.speed
                if seek is not None:
                    return seek
                if not playing:
                    time.sleep(PAUSE_POLL_S)
                    anchor_wall, anchor_ns = time.monotonic(), message.timestamp_ns
                    continue
                due = anchor_wall + (message.timestamp_ns - anchor_ns) / NS_PER_S / (self.rate * speed)
                wait = due - time.monotonic()
                if wait <= 0:
                    break
                time.sleep(min(wait, PAUSE_POLL_S))
            self.server.resend_latched()
            if message.topic == GROUND_TRUTH_TOPIC:
                self._flush_view_ratio(pending_truth)
                pending_truth = self._truth(message.data), {}
            else:
                if message.topic.endswith("/" + DETECTION) and pending_truth is not None:
                    det = cdr.decode_detection(message.data)
                    pending_truth[1][int(det.agent_id)] = int(det.status)
                if message.topic not in self.latched:
                    self.server.log(message.topic, message.data, message.timestamp_ns)
                    self.stats.messages += 1
            with self._lock:
                self.position_ns = message.timestamp_ns
            self.server.clock(message.timestamp_ns)
        self._flush_view_ratio(pending_truth)
        return None

    def _truth(self, data: bytes) -> GroundTruthSeries:
        try:
            return ground_truth_of_cdr(self.typestore, data)
        except ValueError as err:
            raise BagError(f"{self.bag}: unusable ground truth: {err}") from err

    def _flush_view_ratio(self, pending: tuple[GroundTruthSeries, dict[int, int]] | None) -> None:
        if pending is None:
            return
        truth, statuses = pending
        record = view_ratio_record(truth, [statuses.get(int(i)) for i in truth.agent_ids])
        self.server.log_view_ratio(record, round(float(truth.time[0]) * NS_PER_S))
        self.stats.steps += 1

    def close(self) -> None:
        """Stop serving."""
        self.server.close()


def serve_bag(bag: str | Path, *, rate: float = 1.0, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
              stay: bool = True, stop: Callable[[], bool] = lambda: False,
              log: Callable[[str], None] = print) -> PlayStats:
    """``flycam-replay BAG --live``: serve ``bag`` (see :class:`BagPlayer`) until the end (``stay=False``) or
    ``stop()``; one line on how to connect, one at the end."""
    check_host(host, log)
    player = BagPlayer(bag, rate=rate, host=host, port=port)
    try:
        log(f"serving {bag}: {len(player.served) + 1} channels, "
            f"{(player.end_ns - player.start_ns) / NS_PER_S:.2f} s of run at {rate:g} x; "
            f"{connect_hint(host, player.server.port)}")
        stats = player.run(stop, stay=stay)
    finally:
        player.close()
    log(f"served {stats.messages} messages, {stats.steps} steps, {stats.seeks} seeks")
    return stats


class LiveViewNode(Node):
    """The ROS side: subscribes raw to :func:`input_topics` and hands every message to a :class:`LiveView`."""

    def __init__(self, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
        super().__init__("live_view")
        scenario = ros_io.declare_scenario(self)
        check_host(host, self.get_logger().warning)
        self.view = LiveView(scenario, flycam_typestore(), host=host, port=port, log=self.get_logger().warning)
        per_step, latched = input_topics(scenario)
        for topic, msgtype in {**per_step, **latched}.items():
            qos = LIVE_QOS if topic in per_step else (
                ros_io.CAMERA_INFO_QOS if topic.endswith(CAMERA_INFO) else ros_io.LATCHED_QOS)
            self.create_subscription(message_class(msgtype), topic, self._handler(topic), qos, raw=True)
        self.get_logger().info(f"N={scenario.n_cameras}: {len(per_step) + len(latched)} topics in, "
                               f"{len(self.view.server.channels) + 1} channels out; "
                               f"{connect_hint(host, self.view.server.port)}")

    def _handler(self, topic: str) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            self.view.on_message(topic, data)
        return handler

    def close(self) -> None:
        """Stop serving; log what was served."""
        self.get_logger().info(self.view.summary())
        self.view.close()


LIVE_QOS = QoSProfile(depth=MAX_LAG_STEPS, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
"""The live view's per-step subscriptions: keep-last, so a slow live view drops its own old messages (the
writers' keep-last histories never wait for a reader)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point ``flycam-live-view``: ``[--port P] [--host H]`` then ROS arguments."""
    all_args = list(sys.argv if argv is None else [PROG, *argv])
    parser = OneLineParser(prog=PROG, description="Serve a running flycam run to Foxglove (WebSocket).")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port to listen on (default {DEFAULT_PORT})")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"address to listen on (default {DEFAULT_HOST}; anything else is reachable by others)")
    options = parser.parse_args(remove_ros_args(all_args)[1:])
    if not 0 <= options.port <= MAX_PORT:
        parser.error(f"--port must be in 0..{MAX_PORT}, got {options.port}")
    # Our own SIGINT/SIGTERM handling (as the recorder's): stop spinning, log the summary, then shut ROS down.
    rclpy.init(args=all_args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: stop.set())
    node: LiveViewNode | None = None
    code = 0
    try:
        node = LiveViewNode(host=options.host, port=options.port)
        ros_io.spin(node, until=stop.is_set)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OSError, ValueError) as err:  # a port in use, a bad scenario: one line
        print(f"{PROG}: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
