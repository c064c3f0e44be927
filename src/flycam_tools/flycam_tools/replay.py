"""flycam-replay: play a run bag back onto its topics, or re-run the agents open loop on its inputs.

Playback::

    flycam-replay BAG [--rate R | --max-speed] [--topics T ...] [--clock] [--wait-for N]

publishes every message of the bag (or of ``--topics``) on its topic, in the bag's order, with
the CDR bytes exactly as recorded (nothing is decoded: ``Publisher.publish(bytes)``; the
publisher's class comes from the recorded type name, e.g. ``sensor_msgs/msg/Image`` ->
``sensor_msgs.msg.Image``).

- ``--rate R`` (default 1): message ``m`` goes out ``(t_m - t_0) / R`` seconds of wall time after
  the first, ``t`` being the recorded time stamps (sim time). Reliable, keep-last 1000.
- ``--max-speed``: as fast as the subscribers take the messages: at most one unacknowledged
  message per topic. Each topic's publisher is reliable, keep-last 1, and before it publishes
  the next message the replay waits until every matched subscriber has acknowledged the
  previous one (``Publisher.wait_for_all_acked``). Why depth 1: Fast DDS sends a reliable
  writer's heartbeat (which makes the readers acknowledge) with the data only when the
  writer's history is full; otherwise it waits for the periodic heartbeat, 3 s by default,
  so an "acknowledged batch of M" on a deeper queue is slow (measured: ~3 s per wait). An
  acknowledgement means the message is in the subscriber's queue, not that its callback has
  run: a subscriber whose callback is slower than the replay and whose keep-last queue is
  shallow can still lose messages; keep-all or a deep queue (the recorder's 1000) never does.
- ``--clock``: publish ``/clock`` from the recorded time stamps (one Clock before the first
  message of every new stamp) instead of the bag's own /clock messages.
- ``--wait-for N``: before the first message, wait until every replayed topic has at least N
  matched subscriptions (a fact, polled; never a fixed sleep); ``--wait-timeout`` bounds it.

Latched topics (``camera/mounting``, ``/flycam/ready``) are published transient-local, like
the originals. At the end the replay waits for every subscriber to acknowledge the last
messages before it leaves.

Live view::

    flycam-replay BAG --live [--rate R] [--port 8765] [--host 127.0.0.1]

serves the bag to Foxglove over a WebSocket, with the channels of ``flycam-live-view`` (the bag's
3D scene, camera images and infos, detections, and the view ratio of every step from its ground
truth), at R x the recorded pace, with Foxglove's play / pause / speed / seek; it keeps serving
after the end (seek back) until Ctrl-C. See :mod:`flycam_tools.live_view`.

Open-loop regression::

    flycam-replay BAG --open-loop [--set name=value ...] [--out DIR] [--record NEWBAG] [--steps K]

re-runs fresh agent processes on the bag's recorded inputs and compares their outputs with the
recorded ones; see :mod:`flycam_tools.openloop`. Prints ``identical: K steps, N agents`` (exit 0)
or ``first difference at step k, agent i, field f: recorded x, replayed y`` (exit 1).

Errors print one line ``flycam-replay: error: ...`` and exit 2; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from flycam_agent.common import contract
from flycam_agent.ros import ros_io

# The bag module's path checks and its list of errors of broken bags, so that replay reports a
# bad bag in the same words as the judge (flycam_tools.bag has no public reader of raw messages).
from flycam_tools.bag import CLOCK_TOPIC, NS_PER_S, bag_topics, iter_raw_messages
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import FlycamError, ReplayError
from flycam_tools.live_view import DEFAULT_HOST as LIVE_HOST
from flycam_tools.live_view import DEFAULT_PORT as LIVE_PORT
from flycam_tools.live_view import MAX_PORT, serve_bag
from flycam_tools.messages import message_class
from flycam_tools.openloop import OpenLoopOptions, default_output_dir, open_loop

__all__ = [
    "EXIT_DIFFERENT",
    "EXIT_ERROR",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "PlayOptions",
    "PlayResult",
    "ReplayError",
    "is_latched",
    "main",
    "message_class",
    "play",
    "replay_qos",
]

PROG = "flycam-replay"
EXIT_OK = 0
EXIT_DIFFERENT = 1
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
DEFAULT_RATE = 1.0
DEFAULT_ACK_TIMEOUT_S = 30.0
DEFAULT_WAIT_TIMEOUT_S = 60.0
RATE_MODE_DEPTH = 1000
WAIT_POLL_S = 0.01
LATCHED_SUFFIXES = (f"/{ros_io.MOUNTING}", f"/{ros_io.CAMERA_INFO}", ros_io.READY_TOPIC, contract.TF_STATIC_TOPIC)


def is_latched(topic: str) -> bool:
    """Topics published once and latched (transient local) in a run: camera mountings and infos, /flycam/ready."""
    return topic.endswith(LATCHED_SUFFIXES)


def replay_qos(topic: str, *, max_speed: bool, count: int) -> QoSProfile:
    """QoS of the replay publisher of ``topic``, which holds ``count`` messages in the bag.

    Reliable, keep-last. Latched topics are transient local with room for all their messages.
    Max speed: depth 1 (one message in flight). Rate mode: depth ``count`` up to
    :data:`RATE_MODE_DEPTH`. The depths are chosen so that the writer's history is full by the
    last message, which makes Fast DDS send the heartbeat with it and the final wait for the
    acknowledgements short (see the module docstring).
    """
    depth = 1 if max_speed and not is_latched(topic) else min(max(1, count), RATE_MODE_DEPTH)
    durability = DurabilityPolicy.TRANSIENT_LOCAL if is_latched(topic) else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


@dataclass(frozen=True)
class PlayOptions:
    """How to play a bag back.

    Attributes:
        rate: multiple of real time (> 0); None plays at maximum speed (one unacknowledged message per topic).
        topics: topics to play (default: all of the bag's).
        clock: publish /clock from the recorded stamps instead of the recorded /clock.
        wait_for: matched subscriptions every replayed topic needs before the start (>= 0).
        wait_timeout: seconds to wait for them [s], > 0.
        ack_timeout: seconds one wait for acknowledgements may take [s], > 0.
    """

    rate: float | None = DEFAULT_RATE
    topics: tuple[str, ...] | None = None
    clock: bool = False
    wait_for: int = 0
    wait_timeout: float = DEFAULT_WAIT_TIMEOUT_S
    ack_timeout: float = DEFAULT_ACK_TIMEOUT_S

    def __post_init__(self) -> None:
        if self.rate is not None and not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a positive multiple of real time, got {self.rate}")
        if self.wait_for < 0:
            raise ValueError(f"wait_for must be >= 0 subscriptions, got {self.wait_for}")
        for name in ("wait_timeout", "ack_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value}")


@dataclass(frozen=True)
class PlayResult:
    """What :func:`play` published: messages per topic (generated /clock included) and the wall time [s]."""

    counts: dict[str, int]
    wall_time_s: float
    sim_time_s: float
    skipped: tuple[str, ...] = ()
    """Topics of the bag left out because their message package is not installed (e.g. tf2_msgs: not on PyPI)."""

    @property
    def total(self) -> int:
        """Messages published."""
        return sum(self.counts.values())


def _wait_for_subscribers(publishers: dict[str, Publisher], options: PlayOptions) -> None:
    if options.wait_for == 0:
        return
    deadline = time.monotonic() + options.wait_timeout
    while True:
        short = {t: p.get_subscription_count() for t, p in publishers.items()
                 if p.get_subscription_count() < options.wait_for}
        if not short:
            return
        if time.monotonic() > deadline:
            listed = ", ".join(f"{t} ({n})" for t, n in sorted(short.items())[:4])
            raise ReplayError(
                f"after {options.wait_timeout:g} s {len(short)} topics still have fewer than {options.wait_for} "
                f"subscribers: {listed}{' ...' if len(short) > 4 else ''}"
            )
        time.sleep(WAIT_POLL_S)  # polling a fact (the matched count), not waiting for readiness blindly


def _wait_acked(publishers: Sequence[Publisher], timeout_s: float) -> None:
    for publisher in publishers:
        if not publisher.wait_for_all_acked(Duration(nanoseconds=round(timeout_s * NS_PER_S))):
            raise ReplayError(
                f"{publisher.topic_name}: the subscribers did not acknowledge the messages within {timeout_s:g} s"
            )


def play(node: Node, bag: str | Path, options: PlayOptions) -> PlayResult:
    """Play ``bag`` back through publishers of ``node`` (headless entry point of the playback mode)."""
    available = bag_topics(bag)
    skipped: list[str] = []
    if options.topics is None:  # every topic this installation has the message classes of
        topics = {}
        for topic, info in available.items():
            try:
                message_class(info.msgtype)
            except ReplayError:
                skipped.append(topic)
                continue
            topics[topic] = info
    else:
        unknown = sorted(set(options.topics) - set(available))
        if unknown:
            raise ReplayError(f"{bag}: no messages on {unknown}; the bag has {sorted(available)}")
        topics = {t: available[t] for t in options.topics}
    if options.clock:
        topics.pop(CLOCK_TOPIC, None)  # replaced by the generated clock
    if not topics:
        raise ReplayError(f"{bag}: nothing to replay")
    max_speed = options.rate is None
    publishers = {
        topic: node.create_publisher(message_class(info.msgtype), topic,
                                     replay_qos(topic, max_speed=max_speed, count=info.count))
        for topic, info in topics.items()
    }
    # the generated clock: one per recorded stamp, about as many as the busiest topic has messages
    clock_count = max(info.count for info in topics.values())
    clock_pub = node.create_publisher(
        Clock, CLOCK_TOPIC, replay_qos(CLOCK_TOPIC, max_speed=max_speed, count=clock_count)
    ) if options.clock else None
    waited = dict(publishers)
    if clock_pub is not None:
        waited[CLOCK_TOPIC] = clock_pub
    _wait_for_subscribers(waited, options)

    counts = {topic: 0 for topic in waited}
    start_wall = time.monotonic()
    first_ns: int | None = None
    last_ns: int | None = None
    for message in iter_raw_messages(bag, list(topics)):
        if first_ns is None:
            first_ns = message.timestamp_ns
        if options.rate is not None:
            due = start_wall + (message.timestamp_ns - first_ns) / NS_PER_S / options.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing at the requested rate
        if clock_pub is not None and message.timestamp_ns != last_ns:
            stamp = message.timestamp_ns
            if max_speed:
                _wait_acked([clock_pub], options.ack_timeout)
            clock_pub.publish(Clock(clock=Time(sec=stamp // NS_PER_S, nanosec=stamp % NS_PER_S)))
            counts[CLOCK_TOPIC] += 1
        last_ns = message.timestamp_ns
        publisher = publishers[message.topic]
        if max_speed and not is_latched(message.topic):
            _wait_acked([publisher], options.ack_timeout)  # the previous message of this topic is in
        publisher.publish(message.data)
        counts[message.topic] += 1
    _wait_acked(list(waited.values()), options.ack_timeout)
    sim = 0.0 if first_ns is None or last_ns is None else (last_ns - first_ns) / NS_PER_S
    return PlayResult(counts=counts, wall_time_s=time.monotonic() - start_wall, sim_time_s=sim,
                      skipped=tuple(sorted(skipped)))


# --------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog=PROG,
        description="Play a flycam run bag back onto its topics, or re-run the agents open loop on its inputs "
        "and compare their outputs with the recorded ones.",
    )
    parser.add_argument("bag", metavar="BAG", help="run bag: a rosbag2 directory (or a bare .mcap file)")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=None, help="multiple of real time (default 1)")
    speed.add_argument("--max-speed", action="store_true",
                       help="as fast as the subscribers acknowledge (one unacknowledged message per topic)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="T", help="only these topics")
    parser.add_argument("--clock", action="store_true", help="publish /clock from the recorded stamps")
    parser.add_argument("--wait-for", type=int, default=0, metavar="N",
                        help="wait until every replayed topic has N subscribers before starting (default 0)")
    parser.add_argument("--wait-timeout", type=float, default=DEFAULT_WAIT_TIMEOUT_S, metavar="S",
                        help=f"give up waiting for subscribers after S seconds (default {DEFAULT_WAIT_TIMEOUT_S:g})")
    live = parser.add_argument_group("live view (Foxglove)")
    live.add_argument("--live", action="store_true",
                      help="serve the bag to Foxglove over a WebSocket (like flycam-live-view) instead of ROS topics")
    live.add_argument("--port", type=int, default=None, metavar="P", help=f"live view port (default {LIVE_PORT})")
    live.add_argument("--host", default=None, metavar="H",
                      help=f"live view address (default {LIVE_HOST}; anything else is reachable by others)")
    loop = parser.add_argument_group("open-loop regression")
    loop.add_argument("--open-loop", action="store_true",
                      help="start fresh agents, feed them the recorded inputs, compare their outputs")
    loop.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="assignments",
                      help="override a value of the bag's scenario (repeatable), e.g. --set alpha=0.07")
    loop.add_argument("--out", type=Path, default=None, metavar="DIR",
                      help="scenario.yaml and the agents' logs (default: <BAG>_openloop beside the bag)")
    loop.add_argument("--record", type=Path, default=None, metavar="NEWBAG",
                      help="also write a bag of the recorded inputs with the replayed outputs")
    loop.add_argument("--steps", type=int, default=None, metavar="K", help="only the first K steps")
    loop.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                      help="seconds the agents may take to start and match (default 120)")
    loop.add_argument("--step-timeout", type=float, default=30.0, metavar="S",
                      help="seconds to wait for the outputs of one step (default 30)")
    return parser


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    playback_only = args.rate is not None or args.max_speed or args.topics is not None or args.clock \
        or args.wait_for != 0
    loop_only = bool(args.assignments) or args.out is not None or args.record is not None or args.steps is not None
    if args.open_loop and playback_only:
        parser.error("--rate, --max-speed, --topics, --clock and --wait-for are playback options, not --open-loop")
    if args.live and (args.open_loop or args.max_speed or args.topics is not None or args.clock or args.wait_for):
        parser.error("--live serves the bag at --rate; it does not take --open-loop, --max-speed, --topics, --clock "
                     "or --wait-for")
    if not args.live and (args.port is not None or args.host is not None):
        parser.error("--port and --host need --live")
    if args.port is not None and not 0 <= args.port <= MAX_PORT:
        parser.error(f"--port must be in 0..{MAX_PORT}, got {args.port}")
    if not args.open_loop and loop_only:
        parser.error("--set, --out, --record and --steps need --open-loop")


def _run_playback(node: Node, args: argparse.Namespace) -> int:
    options = PlayOptions(
        rate=None if args.max_speed else (DEFAULT_RATE if args.rate is None else args.rate),
        topics=None if args.topics is None else tuple(args.topics), clock=args.clock,
        wait_for=args.wait_for, wait_timeout=args.wait_timeout,
    )
    result = play(node, args.bag, options)
    speed = f"{result.sim_time_s / result.wall_time_s:.2f} x real time" if result.wall_time_s > 0 else "instant"
    print(f"replayed {result.total} messages on {len(result.counts)} topics in {result.wall_time_s:.2f} s "
          f"({result.sim_time_s:.2f} s of sim time, {speed})")
    if result.skipped:
        print(f"not replayed (their message packages are not installed here, e.g. tf2_msgs, which is not on PyPI): "
              f"{', '.join(result.skipped)}")
    return EXIT_OK


def _run_live(args: argparse.Namespace) -> int:
    """``--live``: serve the bag to Foxglove until Ctrl-C (no ROS)."""
    try:
        serve_bag(args.bag, rate=DEFAULT_RATE if args.rate is None else args.rate,
                  host=LIVE_HOST if args.host is None else args.host,
                  port=LIVE_PORT if args.port is None else args.port,
                  log=lambda line: print(f"{PROG}: {line}", flush=True))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (FlycamError, OSError, ValueError) as err:
        print(f"{PROG}: error: {FlycamError(str(err))}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK


def _run_open_loop(node: Node, args: argparse.Namespace) -> int:
    options = OpenLoopOptions(
        assignments=tuple(args.assignments),
        out_dir=args.out if args.out is not None else default_output_dir(args.bag),
        record=args.record, steps=args.steps, start_timeout=args.start_timeout, step_timeout=args.step_timeout,
    )
    result = open_loop(node, args.bag, options)
    print(result.summary_line())
    return EXIT_OK if result.identical else EXIT_DIFFERENT


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point: ``flycam-replay BAG ...`` (ROS arguments after ``--ros-args``)."""
    all_args = list(sys.argv if argv is None else [PROG, *argv])
    parser = _parser()
    args = parser.parse_args(remove_ros_args(all_args)[1:])
    _check_args(parser, args)
    if args.live:
        return _run_live(args)
    rclpy.init(args=all_args)
    node: Any = None
    try:
        node = rclpy.create_node("flycam_replay")
        return _run_open_loop(node, args) if args.open_loop else _run_playback(node, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (FlycamError, ValueError) as err:
        print(f"{PROG}: error: {FlycamError(str(err))}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
