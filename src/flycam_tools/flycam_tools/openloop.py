"""Open-loop regression of the agents against a recorded run (``flycam-replay BAG --open-loop``).

Fresh agent processes (one per drone, ``python -m flycam_agent.ros.node``, the scenario from the
bag's metadata plus the ``--set`` overrides) are fed the recorded inputs of every step and their
outputs are compared, field by field and exactly, with the recorded ones:

1. The scenario YAML stored in the bag (``flycam.scenario``) is resolved with the overrides and
   written to ``DIR/scenario.yaml``; every agent reads it (``--params-file``), logs to
   ``DIR/logs/fc<i>.log``.
2. A rigid camera's recorded mounting goes out once, latched (a stabilised mount's comes with
   every step, as recorded, with the other inputs of the step), and so does each drone's first
   recorded camera info (latched in the contract; a bag made before it was has one per step).
   The replay then waits (facts, not sleeps) for every agent's ``/flycam/ready``, for each of its
   input publishers to be matched and for each agent output it listens to to have its publisher.
3. Lockstep, step by step: the recorded /clock of step k, then per drone its camera mounting (a
   stabilised mount), image (or projection), odometry and neighbour readings of step k, as recorded
   (CDR bytes). The agents talk to each other live: their velocity shares are theirs, not the
   bag's. The replay waits until it holds all four outputs of every agent for step k
   (``velocity/predicted``, ``velocity/consensus``, ``detection``, ``goal``), compares them with
   the recorded ones (:func:`flycam_tools.compare.first_difference`: every field, header
   included; floats exactly, NaN equal to NaN), and only then feeds step k + 1.
4. Every step is run, also after a difference, so ``--record NEWBAG`` gets a complete bag: the
   recorded bag with the agents' outputs replaced by the replayed ones (and the resolved
   scenario in its metadata). Replaying that bag open loop with the same agent must give
   "identical".
5. The agents are stopped by their PIDs (SIGINT, then SIGKILL after a grace period) at the end,
   on an error and on Ctrl-C.

Steps are told apart by the record time stamps (step k at k * dk, as the recorder writes
them); the agents start at step 0, so the bag must too.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

import flycam_tools
from flycam_agent.common.contract import STABILISED_MOUNTS
from flycam_agent.common.scenario import Scenario, ScenarioError, load_scenario, scenario_to_yaml
from flycam_agent.ros import cdr, ros_io
from flycam_agent.ros.ros_io import drone_topic
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, VelocityShare
from flycam_tools.bag import (
    CLOCK_TOPIC,
    NS_PER_S,
    SCENARIO_KEY,
    BagMessage,
    RunWriter,
    flycam_typestore,
    iter_raw_messages,
    open_bag,
)
from flycam_tools.compare import Difference, first_difference, format_value
from flycam_tools.errors import ReplayError
from flycam_tools.outputs import beside_bag

__all__ = [
    "AGENT_OUTPUTS",
    "OpenLoopOptions",
    "OpenLoopResult",
    "StepDifference",
    "default_output_dir",
    "open_loop",
    "resolve_bag_scenario",
]

OUTPUT_SUFFIX = "_openloop"
AGENT_MODULE = "flycam_agent.ros.node"
AGENT_OUTPUTS: tuple[tuple[str, str], ...] = (
    (ros_io.PREDICTED, "flycam_msgs/msg/VelocityShare"),
    (ros_io.CONSENSUS, "flycam_msgs/msg/VelocityShare"),
    (ros_io.DETECTION, "flycam_msgs/msg/Detection"),
    (ros_io.GOAL, "flycam_msgs/msg/Goal"),
)
OUTPUT_CLASSES: dict[str, type] = {
    "flycam_msgs/msg/VelocityShare": VelocityShare, "flycam_msgs/msg/Detection": Detection,
    "flycam_msgs/msg/Goal": Goal,
}
"""What every agent publishes once per step (topic suffix, type), in the order they are compared."""
SPIN_S = 0.05
DEFAULT_START_TIMEOUT_S = 120.0
DEFAULT_STEP_TIMEOUT_S = 30.0
DEFAULT_STOP_TIMEOUT_S = 10.0
LOG_TAIL_CHARS = 400


def default_output_dir(bag: str | os.PathLike[str]) -> Path:
    """``<BAG>_openloop`` beside the bag (:func:`flycam_tools.outputs.beside_bag`)."""
    return beside_bag(bag, OUTPUT_SUFFIX)


@dataclass(frozen=True)
class OpenLoopOptions:
    """Options of :func:`open_loop`.

    Attributes:
        out_dir: where ``scenario.yaml`` and ``logs/fc<i>.log`` go (created; files overwritten).
        assignments: ``name=value`` overrides of the bag's scenario (``--set``).
        record: a new bag of the recorded inputs and the replayed outputs (must not exist), or None.
        steps: only the first ``steps`` steps (None: all of them), >= 1.
        start_timeout: seconds [s] the agents may take to start and match, > 0.
        step_timeout: seconds [s] to wait for the outputs of one step, > 0.
        stop_timeout: seconds [s] an agent gets to stop after SIGINT before SIGKILL, > 0.
        python: the interpreter that runs the agents (default: this one, with this environment).
    """

    out_dir: Path
    assignments: tuple[str, ...] = ()
    record: Path | None = None
    steps: int | None = None
    start_timeout: float = DEFAULT_START_TIMEOUT_S
    step_timeout: float = DEFAULT_STEP_TIMEOUT_S
    stop_timeout: float = DEFAULT_STOP_TIMEOUT_S
    python: str = field(default_factory=lambda: sys.executable)

    def __post_init__(self) -> None:
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        for name in ("start_timeout", "step_timeout", "stop_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value}")


@dataclass(frozen=True)
class StepDifference:
    """Where a replayed output first differs: step number, drone id and the field (``goal.position.x``)."""

    step: int
    agent_id: int
    difference: Difference


@dataclass(frozen=True)
class OpenLoopResult:
    """Outcome of :func:`open_loop`.

    Attributes:
        steps: steps replayed.
        n_agents: agents run.
        first: the first difference (lowest step, then agent order, then output order), None if none.
        differing_steps: steps with at least one difference.
        out_dir: where the scenario and the logs are.
        record: the bag written, if any.
    """

    steps: int
    n_agents: int
    first: StepDifference | None
    differing_steps: int
    out_dir: Path
    record: Path | None

    @property
    def identical(self) -> bool:
        """Every output of every step equals the recorded one."""
        return self.first is None

    def summary_line(self) -> str:
        """``identical: K steps, N agents``, or ``first difference at step k, agent i, field f: recorded x,
        replayed y`` and a second line with the number of differing steps."""
        if self.first is None:
            return f"identical: {self.steps} steps, {self.n_agents} agents"
        d = self.first.difference
        return (
            f"first difference at step {self.first.step}, agent {self.first.agent_id}, field {d.field}: "
            f"recorded {format_value(d.recorded)}, replayed {format_value(d.replayed)}\n"
            f"{self.differing_steps} of {self.steps} steps differ"
        )


def _bag_metadata(
    bag: Path,
) -> tuple[dict[str, str], dict[str, str], dict[int, BagMessage], dict[int, BagMessage]]:
    """(custom data, topic -> type, first mounting message per drone id, first camera info per drone id) of a bag."""
    firsts: dict[str, dict[int, BagMessage]] = {ros_io.MOUNTING: {}, ros_io.CAMERA_INFO: {}}
    with open_bag(bag) as reader:
        custom = {str(k): str(v) for k, v in dict(reader.storage.metadata.custom or {}).items()}
        types = {c.topic: c.msgtype for c in reader.connections if int(c.msgcount) > 0}
        for suffix, found in firsts.items():
            wanted = [c for c in reader.connections if c.topic.endswith(f"/{suffix}")]
            for conn, timestamp, data in reader.messages(connections=wanted) if wanted else ():
                agent = ros_io.agent_id_from_namespace(conn.topic.removesuffix(f"/{suffix}"))
                found.setdefault(agent, BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data)))
                if len(found) == len(wanted):
                    break
    return custom, types, firsts[ros_io.MOUNTING], firsts[ros_io.CAMERA_INFO]


def resolve_bag_scenario(
    scenario_yaml: str | None, assignments: Sequence[str], out_dir: Path, *, bag: Path
) -> Scenario:
    """The bag's scenario with the overrides, validated; the recorded text is kept as ``recorded_scenario.yaml``."""
    if not scenario_yaml:
        raise ReplayError(f"{bag}: no {SCENARIO_KEY} in the bag metadata: cannot know how the agents were set up")
    recorded = out_dir / "recorded_scenario.yaml"
    recorded.write_text(scenario_yaml, encoding="utf-8")
    try:
        return load_scenario(recorded, assignments=list(assignments))
    except ScenarioError as err:
        raise ReplayError(f"{bag}: scenario: {err}") from err


@dataclass
class _Agent:
    agent_id: int
    process: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]


def _log_tail(path: Path) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    return " | ".join(text[-LOG_TAIL_CHARS:].strip().splitlines()[-3:])


class _OpenLoop:
    """The replay's publishers, subscriptions, agent processes and the step loop."""

    def __init__(self, node: Node, bag: Path, scenario: Scenario, options: OpenLoopOptions, params: Path) -> None:
        self.node = node
        self.bag = bag
        self.scenario = scenario
        self.options = options
        self.params = params
        self.ids = tuple(range(1, scenario.n_cameras + 1))
        self.period_ns = round(scenario.control_period * NS_PER_S)
        rendered = scenario.camera_mode == "rendered"
        self.camera_suffix = ros_io.IMAGE if rendered else ros_io.PROJECTION
        self.stabilised = scenario.camera_mount in STABILISED_MOUNTS
        inputs: list[tuple[str, type]] = [
            (self.camera_suffix, Image if rendered else Detection), (ros_io.ODOM, Odometry),
            (ros_io.NEIGHBOURS, NeighbourReadings),
        ]
        self.mounting = {
            i: node.create_publisher(TransformStamped, drone_topic(i, ros_io.MOUNTING), ros_io.LATCHED_QOS)
            for i in self.ids
        }
        self.camera_info = {
            i: node.create_publisher(CameraInfo, drone_topic(i, ros_io.CAMERA_INFO), ros_io.CAMERA_INFO_QOS)
            for i in self.ids
        }
        self.inputs = {
            drone_topic(i, suffix): node.create_publisher(cls, drone_topic(i, suffix), ros_io.STREAM_QOS)
            for i in self.ids for suffix, cls in inputs
        }
        if self.stabilised:  # the mount's report is a per-step input, first of its step
            inputs.insert(0, (ros_io.MOUNTING, TransformStamped))
            self.inputs.update({drone_topic(i, ros_io.MOUNTING): self.mounting[i] for i in self.ids})
        self.input_suffixes = tuple(s for s, _ in inputs)
        self.clock = node.create_publisher(Clock, CLOCK_TOPIC, ros_io.STREAM_QOS)
        self.received: dict[tuple[int, str], dict[int, bytes]] = {
            (i, suffix): {} for i in self.ids for suffix, _ in AGENT_OUTPUTS
        }
        self.outputs = [
            node.create_subscription(OUTPUT_CLASSES[msgtype], drone_topic(i, suffix),
                                     self._output_handler(i, suffix), ros_io.RECORDER_QOS, raw=True)
            for i in self.ids for suffix, msgtype in AGENT_OUTPUTS
        ]
        self.ready: set[str] = set()
        node.create_subscription(StepAck, ros_io.READY_TOPIC, self._on_ready, ros_io.LATCHED_QOS)
        self.executor = EventsExecutor()
        self.executor.add_node(node)
        self.agents: list[_Agent] = []
        self.typestore = flycam_typestore()

    def _on_ready(self, msg: StepAck) -> None:
        self.ready.add(str(msg.node))

    # ------------------------------------------------------------------ processes
    def start_agents(self) -> None:
        logs = self.options.out_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        for i in self.ids:
            log_path = logs / f"fc{i}.log"
            log = log_path.open("wb")
            command = [self.options.python, "-m", AGENT_MODULE, "--ros-args", "-r", f"__ns:=/fc{i}",
                       "--params-file", str(self.params), "-p", "use_sim_time:=true",
                       "-p", "wait_for_recorder:=false"]  # the replay reads their outputs, no recorder
            try:
                process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                           start_new_session=True)  # Ctrl-C reaches us; we stop them by PID
            except OSError as err:
                log.close()
                raise ReplayError(f"cannot start agent fc{i} ({' '.join(command[:3])}): {err}") from err
            self.agents.append(_Agent(i, process, log_path, log))

    def stop_agents(self) -> None:
        for agent in self.agents:
            if agent.process.poll() is None:
                agent.process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.options.stop_timeout
        for agent in self.agents:
            try:
                agent.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                agent.process.kill()
                agent.process.wait()
            agent.log.close()
        self.agents = []

    def _check_agents(self) -> None:
        for agent in self.agents:
            code = agent.process.poll()
            if code is not None:
                raise ReplayError(f"agent fc{agent.agent_id} exited with status {code}; see {agent.log_path}: "
                                  f"{_log_tail(agent.log_path)}")

    # ------------------------------------------------------------------ waiting on facts
    def _spin_until(self, done: Callable[[], bool], timeout_s: float, describe: Callable[[], str]) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            if not rclpy.ok():
                raise ExternalShutdownException()
            self._check_agents()
            if time.monotonic() > deadline:
                raise ReplayError(describe())
            self.executor.spin_once(timeout_sec=SPIN_S)

    def _output_handler(self, agent_id: int, suffix: str) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            step = round(cdr.stamp_ns(data, suffix) / self.period_ns)
            self.received[(agent_id, suffix)].setdefault(step, bytes(data))
        return handler

    def wait_ready(self, mountings: dict[int, BagMessage], camera_infos: dict[int, BagMessage]) -> None:
        if not self.stabilised:  # a rigid camera's mounting, once
            for i in self.ids:
                self.mounting[i].publish(mountings[i].data)
        for i, info in camera_infos.items():  # latched, once
            if i in self.camera_info:
                self.camera_info[i].publish(info.data)
        names = {f"fc{i}" for i in self.ids}

        def done() -> bool:
            return (names <= self.ready
                    and all(p.get_subscription_count() >= 1 for p in self.inputs.values())
                    and all(s.get_publisher_count() >= 1 for s in self.outputs))

        def describe() -> str:
            unmatched = [t for t, p in self.inputs.items() if p.get_subscription_count() < 1]
            unmatched += [s.topic_name for s in self.outputs if s.get_publisher_count() < 1]
            return (f"agents not ready after {self.options.start_timeout:g} s: not ready "
                    f"{sorted(names - self.ready)}, unmatched {unmatched[:4]}; logs in {self.options.out_dir / 'logs'}")

        self._spin_until(done, self.options.start_timeout, describe)

    # ------------------------------------------------------------------ one step
    def _decode(self, data: bytes | None, msgtype: str) -> Any:
        return None if data is None else self.typestore.deserialize_cdr(data, msgtype)

    def run_step(self, step: int, group: Sequence[BagMessage], writer: RunWriter | None) -> StepDifference | None:
        """Feed step ``step``, wait for every output, compare; returns the first difference (if any)."""
        first: dict[str, BagMessage] = {}
        for message in group:
            first.setdefault(message.topic, message)
        clock = first.get(CLOCK_TOPIC)
        stamp = step * self.period_ns
        if clock is not None:
            self.clock.publish(clock.data)
        else:
            self.clock.publish(Clock(clock=Time(sec=stamp // NS_PER_S, nanosec=stamp % NS_PER_S)))
        for i in self.ids:
            for suffix in self.input_suffixes:
                topic = drone_topic(i, suffix)
                given = first.get(topic)
                if given is None:
                    raise ReplayError(f"{self.bag}: no {topic} message of step {step}: cannot feed agent {i}")
                self.inputs[topic].publish(given.data)

        def done() -> bool:
            return all(step in got for got in self.received.values())

        def describe() -> str:
            missing = sorted({i for (i, _), got in self.received.items() if step not in got})
            return (f"step {step}: no outputs from agents {missing} within {self.options.step_timeout:g} s; "
                    f"logs in {self.options.out_dir / 'logs'}")

        self._spin_until(done, self.options.step_timeout, describe)
        replayed = {key: got.pop(step) for key, got in self.received.items()}
        for got in self.received.values():  # anything older is a late duplicate
            for old in [s for s in got if s < step]:
                del got[old]

        result: StepDifference | None = None
        for i in self.ids:
            for suffix, msgtype in AGENT_OUTPUTS:
                recorded = first.get(drone_topic(i, suffix))
                difference = first_difference(
                    self._decode(None if recorded is None else recorded.data, msgtype),
                    self._decode(replayed[(i, suffix)], msgtype),
                    prefix=suffix,
                )
                if difference is not None and result is None:
                    result = StepDifference(step, i, difference)
        if writer is not None:
            outputs = {drone_topic(i, suffix) for i in self.ids for suffix, _ in AGENT_OUTPUTS}
            for message in group:
                if message.topic not in outputs:
                    writer.write_raw(message.topic, message.msgtype, message.data, timestamp_ns=message.timestamp_ns)
            for i in self.ids:
                for suffix, msgtype in AGENT_OUTPUTS:
                    writer.write_raw(drone_topic(i, suffix), msgtype, replayed[(i, suffix)], timestamp_ns=stamp)
        return result


def _check_topics(bag: Path, types: dict[str, str], mountings: dict[int, BagMessage], scenario: Scenario) -> None:
    ids = range(1, scenario.n_cameras + 1)
    camera = ros_io.IMAGE if scenario.camera_mode == "rendered" else ros_io.PROJECTION
    missing = [drone_topic(i, s) for i in ids for s in (camera, ros_io.ODOM, ros_io.NEIGHBOURS)
               if drone_topic(i, s) not in types]
    if missing:
        other = ros_io.PROJECTION if camera == ros_io.IMAGE else ros_io.IMAGE
        hint = (f" (the bag has {drone_topic(1, other)}: was it recorded with another camera_mode?)"
                if drone_topic(1, other) in types else "")
        raise ReplayError(f"{bag}: no recorded inputs on {missing[:3]}{' ...' if len(missing) > 3 else ''} for "
                          f"N={scenario.n_cameras}, camera_mode={scenario.camera_mode}{hint}")
    no_mount = [i for i in ids if i not in mountings]
    if no_mount:
        raise ReplayError(f"{bag}: no camera/mounting of drones {no_mount}: the agents cannot start without R_c")


def open_loop(node: Node, bag: str | os.PathLike[str], options: OpenLoopOptions) -> OpenLoopResult:
    """Run the open-loop regression of ``bag`` (module docstring); ``node`` carries the replay's endpoints."""
    path = Path(bag)
    custom, types, mountings, camera_infos = _bag_metadata(path)
    out = options.out_dir
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReplayError(f"{out}: cannot create the output directory: {err.strerror or err}") from err
    scenario = resolve_bag_scenario(custom.get(SCENARIO_KEY), options.assignments, out, bag=path)
    _check_topics(path, types, mountings, scenario)
    if options.record is not None and options.record.exists():
        raise ReplayError(f"{options.record} exists already: choose another --record")
    params = (out / "scenario.yaml").resolve()
    params.write_text(scenario_to_yaml(scenario), encoding="utf-8")

    loop = _OpenLoop(node, path, scenario, options, params)
    writer: RunWriter | None = None
    first: StepDifference | None = None
    differing = steps = 0
    try:
        loop.start_agents()
        loop.wait_ready(mountings, camera_infos)
        if options.record is not None:
            writer = RunWriter(options.record, scenario_yaml=scenario_to_yaml(scenario),
                               version=str(getattr(flycam_tools, "__version__", "unknown"))).open()
            if not loop.stabilised:
                for message in mountings.values():
                    writer.write_raw(message.topic, message.msgtype, message.data, timestamp_ns=message.timestamp_ns)
        mounting_topics = set() if loop.stabilised else {m.topic for m in mountings.values()}
        outputs = {drone_topic(i, s) for i in loop.ids for s, _ in AGENT_OUTPUTS}
        wanted = [t for t in types if t not in mounting_topics] if writer is not None else sorted(
            {t for t in types if t in outputs or t == CLOCK_TOPIC or t in loop.inputs})
        current: int | None = None
        group: list[BagMessage] = []

        def finish(step: int) -> None:
            nonlocal first, differing, steps
            if steps == 0 and step != 0:
                raise ReplayError(f"{path}: the first recorded step is {step}; the agents start at step 0")
            if step != steps:
                raise ReplayError(f"{path}: no recorded inputs of step {steps} (next recorded step: {step})")
            difference = loop.run_step(step, group, writer)
            if difference is not None:
                differing += 1
                if first is None:
                    first = difference
            steps += 1

        for message in iter_raw_messages(path, wanted):
            step = round(message.timestamp_ns / loop.period_ns)
            if current is None:
                current = step
            if step < current:  # a late duplicate the recorder kept: not part of any step we feed
                continue
            if step > current:
                finish(current)
                if options.steps is not None and steps >= options.steps:
                    group = []
                    break
                current, group = step, []
            group.append(message)
        if group and current is not None:
            finish(current)
        if writer is not None:
            writer.close()
            writer = None
    finally:
        if writer is not None:
            writer.abort()
        loop.stop_agents()
    return OpenLoopResult(steps=steps, n_agents=len(loop.ids), first=first, differing_steps=differing,
                          out_dir=out, record=options.record)
