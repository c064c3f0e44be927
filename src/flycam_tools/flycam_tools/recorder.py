"""The run recorder: every topic of a flycam run into a rosbag2 MCAP bag, losing nothing.

Subscribes with raw CDR (``raw=True``) and a deep reliable queue to every topic of the topic
contract (docs/INTERFACES.md) for the scenario's N, camera mode and camera mount, and writes the
bytes unchanged with rosbags. Messages are grouped by step (from their header stamp): when all
``7 N + 2`` messages of step k are in (``8 N + 2`` with a stabilised camera mount, whose
``camera/mounting`` comes every step; the camera info is latched and written once per drone),
they are written in a fixed topic order with their sim-time stamp as
record time, and ``/flycam/step_ack`` tells the world it may go on. So the lockstep never
outruns the recorder, and the same run gives the same bag, byte for byte.

Bag metadata (rosbag2 ``custom_data``): ``flycam.scenario`` (resolved scenario YAML),
``flycam.version`` and ``flycam.run_status``: ``complete`` when all K steps of the scenario were
stored, else ``stopped at step k of K`` (steps 0..k-1 stored; a Ctrl-C, a world that failed).

Progress: with ``--progress FILE`` the recorder keeps FILE up to date (steps stored, steps/s, the
view ratio of the last step; :mod:`flycam_tools.progress`), and logs the same line at every tenth
of the run. SIGINT and SIGTERM stop it cleanly: the bag is closed (pending steps written, status
set) while ROS is still up, so its last log lines reach /rosout too.

The 3D scene (:mod:`flycam_tools.scene3d`), made from messages it records anyway: ``/tf_static``
(world -> fc<i>/odom at the take-off points; base_link -> camera_optical of a rigid mount),
``/tf`` per step (fc<i>/odom -> fc<i>/base_link from odometry; base_link -> camera_optical from
the per-step camera/mounting of a stabilised mount; world -> target) and ``/flycam/markers`` per step (target,
drones, footprints, view rays, formation ring), so Foxglove's or RViz's 3D view can show a bag.

Counts in the closing log line: "received" are the messages of the run's topics that came in
(what the world and the agents published); the bag holds those plus what the recorder writes
itself: one /flycam/step_ack per complete step and the scene (/tf, /tf_static, /flycam/markers).

    python -m flycam_tools.recorder --out DIR/bag [--progress FILE] --ros-args --params-file scenario.yaml
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

import flycam_tools
from flycam_agent.common import contract
from flycam_agent.common.contract import STABILISED_MOUNTS
from flycam_agent.common.scenario import Scenario, scenario_to_yaml
from flycam_agent.common.wait_clock import logged_wait_clock
from flycam_agent.ros import cdr, ros_io
from flycam_msgs.msg import Detection, Goal, NeighbourReadings, StepAck, VelocityShare, WorldState
from flycam_tools.bag import RUN_COMPLETE, RUN_STATUS_KEY, RunWriter
from flycam_tools.cli import OneLineParser
from flycam_tools.errors import FlycamError
from flycam_tools.metrics import GroundTruthSeries, view_ratio
from flycam_tools.progress import WRITE_PERIOD_S, Progress, part_of_run, write_progress
from flycam_tools.scene3d import SCENE_TOPICS, SceneBuilder, SceneMessage
from flycam_world.core.trajectories import run_length

__all__ = ["RecordedTopic", "RecorderNode", "main", "run_topics"]

SILENCE_FACTOR = 2.0  # x share_timeout: when the recorder stops waiting for a drone's messages
AGENT_SUFFIXES = (ros_io.PREDICTED, ros_io.CONSENSUS, ros_io.DETECTION, ros_io.GOAL)  # what an agent publishes


@dataclass(frozen=True)
class RecordedTopic:
    """One topic of a run: name, rclpy class, rosbags type name, whether it comes once per step."""

    name: str
    msg_class: type
    msgtype: str
    per_step: bool = True


def _msgtype(cls: type) -> str:
    module = cls.__module__.split(".")[0]
    return f"{module}/msg/{cls.__name__}"


def run_topics(scenario: Scenario) -> list[RecordedTopic]:
    """Every topic of a run, in the fixed order in which a step's messages are written."""
    topics = [RecordedTopic(contract.CLOCK_TOPIC, Clock, _msgtype(Clock)),
              RecordedTopic(ros_io.GROUND_TRUTH_TOPIC, WorldState, _msgtype(WorldState))]
    camera = (ros_io.IMAGE, Image) if scenario.camera_mode == "rendered" else (ros_io.PROJECTION, Detection)
    stabilised = scenario.camera_mount in STABILISED_MOUNTS
    mounting: list[tuple[str, type]] = [(ros_io.MOUNTING, TransformStamped)] if stabilised else []
    per_drone: list[tuple[str, type]] = [
        *mounting, camera, (ros_io.CAMERA_INFO, CameraInfo), (ros_io.ODOM, Odometry),
        (ros_io.NEIGHBOURS, NeighbourReadings),
        (ros_io.PREDICTED, VelocityShare), (ros_io.CONSENSUS, VelocityShare), (ros_io.DETECTION, Detection),
        (ros_io.GOAL, Goal),
    ]
    for i in range(1, scenario.n_cameras + 1):  # camera info: latched, once (and again on a change)
        topics += [RecordedTopic(ros_io.drone_topic(i, suffix), cls, _msgtype(cls), per_step=cls is not CameraInfo)
                   for suffix, cls in per_drone]
    if not stabilised:  # a rigid camera's mounting comes once, latched
        for i in range(1, scenario.n_cameras + 1):
            topics.append(RecordedTopic(ros_io.drone_topic(i, ros_io.MOUNTING), TransformStamped,
                                        _msgtype(TransformStamped), per_step=False))
    return topics


class RecorderNode(Node):
    """Records a run; acknowledges each complete step on /flycam/step_ack."""

    def __init__(self, output: str, *, progress_file: str | None = None) -> None:
        super().__init__(contract.RECORDER_NODE)
        self.scenario = ros_io.declare_scenario(self)
        self.total_steps = run_length(self.scenario.trajectory, self.scenario.steps)
        self.progress_file = progress_file
        self.first_step_wall: float | None = None
        self.progress_written_wall = -float("inf")
        self.progress_logged_tenth = -1
        self.topics = run_topics(self.scenario)
        self.per_step = [t for t in self.topics if t.per_step]
        self.period_ns = round(self.scenario.control_period * 1e9)
        self.writer = RunWriter(output, scenario_yaml=scenario_to_yaml(self.scenario), version=flycam_tools.__version__)
        self.writer.open()
        for topic in self.topics:  # fixed connection order: same run, same bag
            self.writer.add_topic(topic.name, topic.msgtype)
        self.writer.add_topic(ros_io.STEP_ACK_TOPIC, _msgtype(StepAck))  # its own acks, written as sent
        for name, msgtype in SCENE_TOPICS:
            self.writer.add_topic(name, msgtype)  # the 3D scene it makes from what it records
        self.scene = SceneBuilder(self.writer.typestore, range(1, self.scenario.n_cameras + 1),
                                  stabilised=self.scenario.camera_mount in STABILISED_MOUNTS,
                                  target_size=self.scenario.target_size)
        self.scene_written = 0  # messages of the scene (/tf, /tf_static, /flycam/markers) written
        self.pending: dict[int, dict[str, bytes]] = {}
        # latched messages (camera infos, a rigid camera's mountings) arrive in DDS delivery order: they are held
        # until every one is in (or step 0 is written) and written in topic order, so the same run
        # gives the same bag
        self.latched_topics = [t for t in self.topics if not t.per_step]
        self.latched_pending: dict[str, list[bytes]] = {}
        self.latched_written = not self.latched_topics
        self.bucket_started: dict[int, float] = {}  # wait-clock time of each pending step's first message
        # the silence below is timed on a WaitClock: a stall of this process or of the machine is not silence
        self.wait_clock = logged_wait_clock(lambda level, message: ros_io.log(self, level, message))
        # drones whose messages stopped (a killed agent; free-running, also a lost vehicle whose own drivers
        # publish its odometry and camera mount), with the topics that stopped: a step is complete without them
        self.silent: dict[int, set[str]] = {}
        # what may go silent per drone: its agent's outputs; free-running, every per-step topic of the drone (on a
        # real drone or PX4 its sensors are its own; in lockstep the world publishes them and times out itself)
        suffixes = AGENT_SUFFIXES if self.scenario.lockstep else tuple(
            t.name.split("/", 2)[2] for t in self.topics if t.per_step and t.name.startswith("/fc1/"))
        self.drone_topics = {i: {ros_io.drone_topic(i, suffix) for suffix in suffixes}
                             for i in range(1, self.scenario.n_cameras + 1)}
        self.next_step = 0  # first step not yet written
        self.counts = {t.name: 0 for t in self.topics}
        self.acks_sent = 0
        self.stop_requested = False
        self.subscriptions_made: list[Any] = []
        for topic in self.topics:
            qos = ros_io.LATCHED_QOS if not topic.per_step else ros_io.RECORDER_QOS
            self.subscriptions_made.append(
                self.create_subscription(topic.msg_class, topic.name, self._handler(topic), qos, raw=True))
        self.pub_ack = self.create_publisher(StepAck, ros_io.STEP_ACK_TOPIC, ros_io.STREAM_QOS)
        self.pub_ready = self.create_publisher(StepAck, ros_io.READY_TOPIC, ros_io.LATCHED_QOS)
        self.ready_sent = False
        self.ready_timer = ros_io.wall_timer(self, 0.02, self._check_ready)
        self.silence_timer = ros_io.wall_timer(self, 0.05, self._check_silence)
        self.get_logger().info(f"recording {len(self.topics)} topics into {output}")

    def _check_ready(self) -> None:
        """Ready once every per-step topic has its publisher (world or agent) matched by our subscription
        (the reader's own match, not only the graph's list), and our step acks their reader (the world)."""
        if self.ready_sent:
            return
        if any(sub.get_publisher_count() < 1
               for topic, sub in zip(self.topics, self.subscriptions_made, strict=True) if topic.per_step):
            return
        if self.pub_ack.get_subscription_count() < 1:
            return
        self.pub_ready.publish(StepAck(node=contract.RECORDER_NODE, step=0, message_count=0))
        self.ready_sent = True
        self.ready_timer.cancel()
        self.get_logger().info("all topics matched: ready")

    def _handler(self, topic: RecordedTopic) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            self.counts[topic.name] += 1
            stamp = cdr.stamp_ns(data, topic.name)
            if not topic.per_step:
                self.latched_pending.setdefault(topic.name, []).append(bytes(data))
                if self.latched_written or len(self.latched_pending) == len(self.latched_topics):
                    self._write_latched()
                return
            step = round(stamp / self.period_ns)
            if step < self.next_step:  # a late duplicate of a written step: keep it, after the fact
                self.get_logger().warning(f"{topic.name}: message of step {step} after that step was written")
                self.writer.write_raw(topic.name, topic.msgtype, data, timestamp_ns=stamp)
                return
            for i in [i for i, stopped in self.silent.items() if topic.name in stopped]:
                del self.silent[i]
                self.get_logger().info(f"drone {i} is heard again ({topic.name} of step {step})")
            if step not in self.pending:
                self.bucket_started[step] = self.wait_clock()
            bucket = self.pending.setdefault(step, {})
            if topic.name in bucket:
                self.get_logger().warning(f"{topic.name}: second message of step {step}; keeping both")
                self.writer.write_raw(topic.name, topic.msgtype, bucket[topic.name], timestamp_ns=stamp)
            bucket[topic.name] = bytes(data)
            self._flush_complete()
        return handler

    def _expected(self) -> int:
        """Messages a complete step holds: every topic, less those that stopped of silent drones."""
        return len(self.per_step) - sum(len(stopped) for stopped in self.silent.values())

    def _flush_complete(self) -> None:
        while len(self.pending.get(self.next_step, {})) >= self._expected() and self.next_step in self.pending:
            self._write_step(self.next_step)

    def _check_silence(self) -> None:
        """A drone whose agent messages (free-running: any of its messages) are missing 2 x share_timeout after
        the step's first message, while everything else of the step is in, is silent (its agent died, its
        vehicle was lost): the step is complete without those. (Twice share_timeout: that long the dead agent's
        neighbours wait before they send theirs. Timed per step, so the next step's messages do not postpone
        it.)"""
        now = self.wait_clock()  # read at every poll: a WaitClock sees stalls between reads
        bucket = self.pending.get(self.next_step)
        started = self.bucket_started.get(self.next_step)
        if not bucket or started is None or now - started < SILENCE_FACTOR * self.scenario.share_timeout:
            return
        missing = {t.name for t in self.per_step} - set(bucket)
        late = {i for i, topics in self.drone_topics.items() if (missing & topics) - self.silent.get(i, set())}
        if not late or any(not any(name in topics for topics in self.drone_topics.values()) for name in missing):
            return  # nothing new, or a world message is missing: that is the world's to time out
        for i in late:
            self.silent[i] = self.silent.get(i, set()) | (missing & self.drone_topics[i])
        self.get_logger().warning(f"step {self.next_step}: nothing from drones {sorted(late)} for "
                                  f"{SILENCE_FACTOR * self.scenario.share_timeout:.1f} s: recording without them")
        self._flush_complete()

    def _write_latched(self) -> None:
        """Write the latched messages held so far, in topic order (a rigid mounting also as /tf_static)."""
        for topic in self.latched_topics:
            for data in self.latched_pending.pop(topic.name, []):
                stamp = cdr.stamp_ns(data, topic.name)
                self.writer.write_raw(topic.name, topic.msgtype, data, timestamp_ns=stamp)
                if topic.msg_class is TransformStamped:  # a rigid camera's mounting: a static transform
                    self._write_scene_message(self.scene.latched_mounting(data, stamp), stamp)
        self.latched_written = True

    def _write_step(self, step: int) -> None:
        if not self.latched_written:
            self._write_latched()
        bucket = self.pending.pop(step, {})
        self.bucket_started.pop(step, None)
        stamp = step * self.period_ns
        for topic in self.per_step:
            data = bucket.get(topic.name)
            if data is not None:
                self.writer.write_raw(topic.name, topic.msgtype, data, timestamp_ns=stamp)
        if len(bucket) >= self._expected():
            ack = cdr.encode_step_ack(stamp, "", contract.RECORDER_NODE, step, len(bucket))  # once: sent and written
            self.pub_ack.publish(ack)
            self.writer.write_raw(ros_io.STEP_ACK_TOPIC, _msgtype(StepAck), ack, timestamp_ns=stamp)
            self.acks_sent += 1
        self.next_step = step + 1
        truth = self._truth(bucket.get(ros_io.GROUND_TRUTH_TOPIC), step)
        for message in self.scene.step(bucket, stamp, truth):
            self._write_scene_message(message, stamp)
        self._progress(truth)

    def _truth(self, data: bytes | None, step: int) -> GroundTruthSeries | None:
        """The ground truth of a step as a one-step series; None when it is missing or unusable."""
        if data is None:
            return None
        try:
            return self.scene.truth(data)
        except ValueError as err:
            self.get_logger().warning(f"step {step}: ground truth unusable for the 3D scene: {err}")
            return None

    def _write_scene_message(self, message: SceneMessage, stamp: int) -> None:
        self.writer.write_raw(message.topic, message.msgtype, message.data, timestamp_ns=stamp)
        self.scene_written += 1

    def _progress(self, truth: GroundTruthSeries | None) -> None:
        """Update the progress file (at most every WRITE_PERIOD_S, and at the last step) and the log."""
        now = time.monotonic()
        if self.first_step_wall is None:
            self.first_step_wall = now
        done = self.next_step
        last = done >= self.total_steps
        tenth = part_of_run(done, self.total_steps)
        due_file = self.progress_file is not None and (last or now - self.progress_written_wall >= WRITE_PERIOD_S)
        due_log = tenth > self.progress_logged_tenth
        if not (due_file or due_log):
            return
        ratio = float(view_ratio(truth)[0]) if truth is not None else None
        elapsed = now - self.first_step_wall
        rate = (done - 1) / elapsed if elapsed > 0 and done > 1 else 0.0
        progress = Progress(step=done, total=self.total_steps, steps_per_s=rate, view_ratio=ratio)
        if due_file and self.progress_file is not None:
            try:
                write_progress(self.progress_file, progress)
            except OSError as err:
                self.get_logger().warning(f"cannot write the progress file {self.progress_file}: {err}")
                self.progress_file = None
            self.progress_written_wall = now
        if due_log:
            self.progress_logged_tenth = tenth
            self.get_logger().info(progress.line())

    def run_status(self) -> str:
        """``complete`` when every step of the scenario is stored, else ``stopped at step k of K``."""
        if self.next_step >= self.total_steps:
            return RUN_COMPLETE
        return f"stopped at step {self.next_step} of {self.total_steps}"

    def close(self) -> None:
        """Mark the run complete or stopped, write what is pending (incomplete steps at a stop), finish the bag."""
        status = self.run_status()  # before the incomplete steps are written: they do not count
        self.writer.set_custom_data(RUN_STATUS_KEY, status)
        for step in sorted(self.pending):
            self._write_step(step)
        self._write_latched()
        self.writer.close()
        received = sum(self.counts.values())
        self.get_logger().info(
            f"bag closed ({status}): {received} messages received from the run's topics, plus what the recorder "
            f"wrote itself: {self.acks_sent} step acks and {self.scene_written} of the 3D scene (/tf, /tf_static, "
            f"/flycam/markers) = {self.writer.message_count} messages in the bag; {self.acks_sent} complete steps")


def main(argv: list[str] | None = None) -> int:
    """Entry point ``flycam-recorder``: ``--out BAG_DIR`` then ROS arguments."""
    args = sys.argv if argv is None else argv
    parser = OneLineParser(prog="flycam-recorder", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="bag directory to create (must not exist)")
    parser.add_argument("--progress", default=None, metavar="FILE", help="keep FILE up to date with the progress")
    options = parser.parse_args(remove_ros_args(args)[1:])
    # Our own SIGINT/SIGTERM handling: stop spinning, close the bag, then shut ROS down (rclpy's
    # handlers would shut the context down first, and the closing log lines could not reach /rosout).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None

    def request_stop(_signum: int, _frame: Any) -> None:
        if node is not None:
            node.stop_requested = True
        else:
            raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    try:
        node = RecorderNode(options.out, progress_file=options.progress)
        ros_io.spin(node, until=lambda: node is not None and node.stop_requested)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FlycamError, ValueError) as err:
        print(f"flycam-recorder: error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
