"""flycam-replay playback: every message arrives, per topic in step order, at 1x and at max speed.

A subscriber node lives in the test process; flycam-replay runs as a child process (stopped by
its PID if it is still alive at the end) and waits for the subscriber with ``--wait-for 1``.
Run through launch_scripts/run_tests.sh (env.sh: loopback DDS, a domain of this run).
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TransformStamped  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from flycam_msgs.msg import Detection, WorldState  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from replaybags import DK, write_stream_bag  # noqa: E402

STEPS, N = 50, 3
TIMEOUT_S = 45.0
KEEP_ALL = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def stream_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_stream_bag(tmp_path_factory.mktemp("replay") / "bag", steps=STEPS, n=N)


class Listener:
    """Subscribes to every topic of the stream bag (and /clock); keeps (topic, step, arrival time)."""

    def __init__(self) -> None:
        self.node = rclpy.create_node("replay_listener")
        self.got: list[tuple[str, int, float]] = []
        self.node.create_subscription(WorldState, "/flycam/ground_truth",
                                      lambda m: self._add("/flycam/ground_truth", m.step), KEEP_ALL)
        for i in range(1, N + 1):
            topic = f"/fc{i}/detection"
            self.node.create_subscription(Detection, topic, lambda m, t=topic: self._add(t, m.step), KEEP_ALL)
        self.node.create_subscription(TransformStamped, "/fc1/camera/mounting",
                                      lambda m: self._add("/fc1/camera/mounting", 0), LATCHED)
        self.node.create_subscription(
            Clock, "/clock",
            lambda m: self._add("/clock", round((m.clock.sec + m.clock.nanosec * 1e-9) / DK)), KEEP_ALL)

    def _add(self, topic: str, step: int) -> None:
        self.got.append((topic, int(step), time.monotonic()))

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for topic, _, _ in self.got:
            out[topic] = out.get(topic, 0) + 1
        return out

    def steps(self, topic: str) -> list[int]:
        return [s for t, s, _ in self.got if t == topic]

    def times(self, topic: str) -> list[float]:
        return [w for t, _, w in self.got if t == topic]


@pytest.fixture
def listener(ros_env: dict[str, str]) -> Iterator[Listener]:
    rclpy.init()
    node = Listener()
    try:
        yield node
    finally:
        node.node.destroy_node()
        rclpy.try_shutdown()


def replay(bag: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flycam_tools.replay", str(bag), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run_until_done(listener: Listener, proc: subprocess.Popen[str], expected: int) -> tuple[str, str]:
    """Spin the listener until the replay has exited and every expected message is in (or time is up)."""
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while time.monotonic() < deadline and (proc.poll() is None or len(listener.got) < expected):
            rclpy.spin_once(listener.node, timeout_sec=0.02)
        if proc.poll() is None:
            proc.kill()
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return out, err


def expected_counts(*, clock: bool) -> dict[str, int]:
    counts = {"/flycam/ground_truth": STEPS, "/fc1/camera/mounting": 1}
    counts.update({f"/fc{i}/detection": STEPS for i in range(1, N + 1)})
    if clock:
        counts["/clock"] = STEPS  # one per recorded stamp: 0, 40 ms, ... (the mounting shares stamp 0)
    return counts


def check_order(listener: Listener, counts: dict[str, int]) -> None:
    for topic in counts:
        if topic == "/fc1/camera/mounting":
            continue
        assert listener.steps(topic) == list(range(STEPS)), topic


def test_real_time_replay(stream_bag: Path, listener: Listener) -> None:
    proc = replay(stream_bag, "--rate", "1", "--clock", "--wait-for", "1", "--wait-timeout", "30")
    want = expected_counts(clock=True)
    out, err = run_until_done(listener, proc, sum(want.values()))
    assert proc.returncode == 0, err
    assert listener.counts() == want
    check_order(listener, want)
    # 1x: the last ground truth comes (K - 1) dk = 1.96 s after the first; never much earlier
    times = listener.times("/flycam/ground_truth")
    assert times[-1] - times[0] >= 0.9 * (STEPS - 1) * DK
    assert f"replayed {sum(want.values())} messages on {len(want)} topics" in out
    match = re.search(r"\(([\d.]+) s of sim time, ([\d.]+) x real time\)", out)
    assert match and float(match.group(1)) == pytest.approx((STEPS - 1) * DK)
    assert 0.5 < float(match.group(2)) <= 1.05


def test_max_speed_replay_loses_nothing(stream_bag: Path, listener: Listener) -> None:
    proc = replay(stream_bag, "--max-speed", "--wait-for", "1", "--wait-timeout", "30")
    want = expected_counts(clock=False)
    out, err = run_until_done(listener, proc, sum(want.values()))
    assert proc.returncode == 0, err
    assert listener.counts() == want
    check_order(listener, want)
    assert f"replayed {sum(want.values())} messages on {len(want)} topics" in out


def test_selected_topics(stream_bag: Path, listener: Listener) -> None:
    proc = replay(stream_bag, "--max-speed", "--topics", "/fc2/detection", "--wait-for", "1")
    _out, err = run_until_done(listener, proc, STEPS)
    assert proc.returncode == 0, err
    assert listener.counts() == {"/fc2/detection": STEPS}
    assert listener.steps("/fc2/detection") == list(range(STEPS))


def test_no_subscriber_in_time_is_an_error(stream_bag: Path, ros_env: dict[str, str]) -> None:
    proc = replay(stream_bag, "--topics", "/fc1/detection", "--wait-for", "1", "--wait-timeout", "0.5")
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert err.startswith("flycam-replay: error: after 0.5 s 1 topics still have fewer than 1 subscribers")
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--rate", "0"], "rate must be a positive multiple"),
        (["--topics", "/nope"], r"no messages on \['/nope'\]"),
    ],
)
def test_bad_options(stream_bag: Path, ros_env: dict[str, str], args: list[str], match: str) -> None:
    proc = replay(stream_bag, *args)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and re.search(match, err), err
