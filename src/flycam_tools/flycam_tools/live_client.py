"""A minimal Foxglove WebSocket client: check a live view from a terminal, and the tests' real client.

Speaks the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``, which the SDK's server
selects; ``foxglove.websocket.v1`` is offered too): reads the server info and the channel
advertisements, subscribes, and collects the binary message-data frames (opcode 1: subscription id
u32, log time u64 [ns], payload), decoded per channel: CDR with the ROS 2 schema of a ``ros2msg``
channel (rosbags), JSON for a ``json`` channel. It can send a playback-control request (opcode 3)
to a ranged-playback server (``flycam-replay BAG --live``).

    python -m flycam_tools.live_client [ws://localhost:8765] [--seconds 5]

prints every advertised channel with its schema and how many messages came in that time.
"""

from __future__ import annotations

import json
import struct
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

__all__ = ["SUBPROTOCOLS", "Channel", "LiveClient", "Received", "decode", "main"]

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01
PLAYBACK_CONTROL_REQUEST = 0x03
PLAY, PAUSE = 0, 1
DEFAULT_URL = "ws://localhost:8765"


@dataclass(frozen=True)
class Channel:
    """An advertised channel."""

    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: str


@dataclass(frozen=True)
class Received:
    """One message: its channel's topic, log time [ns] and payload bytes."""

    topic: str
    log_time_ns: int
    payload: bytes


@dataclass
class LiveClient:
    """A connected client. Use :meth:`open` (retries until the server is up), then :meth:`subscribe`, :meth:`read`."""

    ws: ClientConnection
    server_info: dict[str, Any]
    channels: dict[int, Channel] = field(default_factory=dict)
    subscriptions: dict[int, Channel] = field(default_factory=dict)
    closed: bool = False

    @classmethod
    def open(cls, url: str = DEFAULT_URL, *, timeout_s: float = 30.0) -> LiveClient:
        """Connect (retrying while the server is not up yet, for at most ``timeout_s``) and read the server info."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                ws = connect(url, subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS], proxy=None,
                             open_timeout=5.0, max_size=None, legacy=True)
                break
            except (OSError, InvalidHandshake, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        info = json.loads(ws.recv(timeout=10.0))
        if info.get("op") != "serverInfo":
            raise ValueError(f"expected serverInfo first, got {info.get('op')}")
        return cls(ws=ws, server_info=info)

    def wait_for_channels(self, topics: Iterable[str] = (), *, timeout_s: float = 10.0) -> dict[int, Channel]:
        """Read advertisements until every topic in ``topics`` (or, with none, at least one) is advertised."""
        wanted = set(topics)
        deadline = time.monotonic() + timeout_s
        while not (wanted <= {c.topic for c in self.channels.values()} and self.channels):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                missing = sorted(wanted - {c.topic for c in self.channels.values()})
                raise TimeoutError(f"channels not advertised within {timeout_s:g} s: {missing}")
            self._handle(self.ws.recv(timeout=remaining))
        return self.channels

    def subscribe(self, topics: Iterable[str] | None = None) -> None:
        """Subscribe to the channels of ``topics`` (all advertised ones when None)."""
        chosen = [c for c in self.channels.values() if topics is None or c.topic in set(topics)]
        subs = []
        for channel in chosen:
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = channel
            subs.append({"id": sub_id, "channelId": channel.id})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def read(self, until: Callable[[Received], bool], *, timeout_s: float) -> list[Received]:
        """Collect messages until ``until(message)`` is true (that message included), ``timeout_s`` has passed or
        the server closed the connection (:attr:`closed` tells)."""
        out: list[Received] = []
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=remaining)
            except TimeoutError:
                break
            except ConnectionClosed:
                self.closed = True
                break
            message = self._handle(frame)
            if message is not None:
                out.append(message)
                if until(message):
                    break
        return out

    def playback_control(self, command: int, *, speed: float = 1.0, seek_ns: int | None = None,
                         request_id: str = "flycam") -> None:
        """Send a playback-control request: PLAY or PAUSE, a speed, optionally a seek time [ns]."""
        rid = request_id.encode()
        self.ws.send(struct.pack("<BBfBQI", PLAYBACK_CONTROL_REQUEST, command, speed, seek_ns is not None,
                                 seek_ns or 0, len(rid)) + rid)

    def close(self) -> None:
        """Close the connection."""
        self.ws.close()

    def _handle(self, frame: str | bytes) -> Received | None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    self.channels[int(c["id"])] = Channel(int(c["id"]), c["topic"], c["encoding"], c["schemaName"],
                                                          c.get("schemaEncoding", ""), c.get("schema", ""))
            elif msg.get("op") == "unadvertise":
                for cid in msg.get("channelIds", []):
                    self.channels.pop(int(cid), None)
            return None
        if frame and frame[0] == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            channel = self.subscriptions.get(sub_id)
            if channel is not None:
                return Received(channel.topic, log_time, bytes(frame[13:]))
        return None


def decode(channel: Channel, payload: bytes, typestore: Any) -> Any:
    """A message's payload as an object: rosbags message (``cdr``) or a dict (``json``)."""
    if channel.encoding == "json":
        return json.loads(payload)
    return typestore.deserialize_cdr(payload, channel.schema_name)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m flycam_tools.live_client [URL] [--seconds S]``: the channels of a live view and their counts."""
    from flycam_tools.cli import OneLineParser

    parser = OneLineParser(prog="flycam-live-client", description="List a live view's channels and count messages.")
    parser.add_argument("url", nargs="?", default=DEFAULT_URL, help=f"server (default {DEFAULT_URL})")
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to count messages (default 5)")
    args = parser.parse_args(argv)
    try:
        client = LiveClient.open(args.url, timeout_s=5.0)
        client.wait_for_channels(timeout_s=5.0)
        client.subscribe()
        received = client.read(lambda _m: False, timeout_s=args.seconds)
        client.close()
    except (OSError, InvalidHandshake, ConnectionClosed, TimeoutError, ValueError) as err:
        print(f"flycam-live-client: error: {args.url}: {err}", file=sys.stderr)
        return 2
    counts: dict[str, int] = {}
    for message in received:
        counts[message.topic] = counts.get(message.topic, 0) + 1
    for channel in sorted(client.channels.values(), key=lambda c: c.topic):
        print(f"{channel.topic:40s} {channel.schema_name:36s} {counts.get(channel.topic, 0):6d} messages")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
