"""flycam-live-judge: the view ratio of a run while it runs.

A thin node over :class:`flycam_tools.live_metrics.LiveJudge`. It subscribes to
``/flycam/ground_truth`` and to ``/fc<i>/detection`` of the scenario's N drones, and for every
step publishes on ``/flycam/view_ratio`` a ``std_msgs/Float64MultiArray`` with
``data = [step, view_ratio, detection_ratio]`` (its layout names the three). When it is stopped
(Ctrl-C / SIGINT) it completes the pending steps and logs ``K steps: view ratio mean m min n,
detection ratio mean ... min ...``; ``--csv FILE`` also writes every step
(``step,view_ratio,detection_ratio,detections``).

    flycam-live-judge [--csv FILE] --ros-args --params-file scenario.yaml -p use_sim_time:=true

(or ``python -m flycam_tools.live_judge ...``). Start it before the world starts stepping: the
world does not wait for it, and the steps it misses are not in its summary (the summary says
how many steps it saw). The numbers are the offline judge's (``flycam-judge`` on the bag):
the same :mod:`flycam_tools.metrics` functions, on one step at a time.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from flycam_agent.common.contract import VIEW_RATIO_TOPIC
from flycam_agent.ros import ros_io
from flycam_msgs.msg import Detection, WorldState
from flycam_tools.cli import OneLineParser
from flycam_tools.live_metrics import DEFAULT_LAG_STEPS, LiveJudge, StepRatio, ground_truth_row

__all__ = ["RATIO_FIELDS", "VIEW_RATIO_TOPIC", "LiveJudgeNode", "main", "ratio_message"]

PROG = "flycam-live-judge"
RATIO_FIELDS = ("step", "view_ratio", "detection_ratio")
"""The entries of ``Float64MultiArray.data`` on /flycam/view_ratio, in order."""
CSV_COLUMNS = ("step", "view_ratio", "detection_ratio", "detections")
EXIT_ERROR = 2


def ratio_message(result: StepRatio) -> Float64MultiArray:
    """The /flycam/view_ratio message of one step: data = [step, view_ratio, detection_ratio]."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(RATIO_FIELDS), size=len(RATIO_FIELDS),
                                          stride=len(RATIO_FIELDS))]
    msg.data = [float(result.step), result.view_ratio, result.detection_ratio]
    return msg


class LiveJudgeNode(Node):
    """Subscribes to the ground truth and the detections; publishes each step's ratios."""

    def __init__(self, *, csv_path: Path | None = None) -> None:
        super().__init__("live_judge")
        self.scenario = ros_io.declare_scenario(self)
        self.judge = LiveJudge(lag_steps=DEFAULT_LAG_STEPS)
        self.csv_path = csv_path
        self.publisher = self.create_publisher(Float64MultiArray, VIEW_RATIO_TOPIC, ros_io.STREAM_QOS)
        self.create_subscription(WorldState, ros_io.GROUND_TRUTH_TOPIC, self._on_ground_truth, ros_io.RECORDER_QOS)
        for i in range(1, self.scenario.n_cameras + 1):
            self.create_subscription(Detection, ros_io.drone_topic(i, ros_io.DETECTION), self._detection_handler(i),
                                     ros_io.RECORDER_QOS)
        self.get_logger().info(f"live judge: N={self.scenario.n_cameras}, publishing {VIEW_RATIO_TOPIC}")

    def _publish(self, results: Sequence[StepRatio]) -> None:
        for result in results:
            self.publisher.publish(ratio_message(result))
            self.get_logger().debug(f"step {result.step}: view ratio {result.view_ratio:.3f}, "
                                    f"detection ratio {result.detection_ratio:.3f}")

    def _on_ground_truth(self, msg: WorldState) -> None:
        try:
            row = ground_truth_row(msg)
        except ValueError as err:
            self.judge.ignored += 1
            self.get_logger().error(f"rejected ground truth: {err}")
            return
        self._publish(self.judge.add_ground_truth(row))

    def _detection_handler(self, agent_id: int) -> Callable[[Detection], None]:
        def handler(msg: Detection) -> None:
            if int(msg.agent_id) != agent_id:
                self.judge.ignored += 1
                self.get_logger().error(f"rejected detection of drone {msg.agent_id} on drone {agent_id}'s topic")
                return
            self._publish(self.judge.add_detection(int(msg.step), agent_id, int(msg.status), msg.u, msg.v))
        return handler

    def finish(self) -> str:
        """Complete the pending steps (not published: the context may be gone), write the CSV, return the summary."""
        self.judge.flush()
        if self.csv_path is not None:
            with self.csv_path.open("w", newline="", encoding="utf-8") as stream:
                writer = csv.writer(stream)
                writer.writerow(CSV_COLUMNS)
                for r in sorted(self.judge.results, key=lambda r: r.step):
                    writer.writerow([r.step, repr(r.view_ratio), repr(r.detection_ratio), r.detections])
        return self.judge.summary().line()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point ``flycam-live-judge``: ``[--csv FILE]`` then ROS arguments."""
    all_args = list(sys.argv if argv is None else [PROG, *argv])
    parser = OneLineParser(prog=PROG, description="Per-step view ratio of a running flycam run.")
    parser.add_argument("--csv", type=Path, default=None, metavar="FILE", help="also write every step to FILE")
    options = parser.parse_args(remove_ros_args(all_args)[1:])
    rclpy.init(args=all_args)
    node: LiveJudgeNode | None = None
    code = 0
    try:
        node = LiveJudgeNode(csv_path=options.csv)
        ros_io.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as err:  # ScenarioError: one line
        print(f"{PROG}: error: {err}", file=sys.stderr)
        code = EXIT_ERROR
    finally:
        if node is not None:
            try:
                line = node.finish()
                print(f"{PROG}: {line}", flush=True)
            except OSError as err:
                print(f"{PROG}: error: cannot write {options.csv}: {err.strerror}", file=sys.stderr)
                code = EXIT_ERROR
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
