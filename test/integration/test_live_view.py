"""The live view with a real WebSocket client: a formation run with --live, and a bag served by flycam-replay --live.

A client connects to the run's live view, checks the advertised channels and their schemas, subscribes
to everything and decodes what comes; a second client subscribes to the images and never reads (slow),
a third one connects and leaves: the run must complete anyway. One step's /tf and markers must be the
bag's, byte for byte (one builder, two sinks). Then the bag is served by ``flycam-replay --live`` and a
seek to a chosen step must bring that step's /tf.
"""

from __future__ import annotations

import itertools
import json
import pathlib
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from flycam_tools.bag import flycam_typestore, iter_raw_messages
from flycam_tools.live_client import PAUSE, PLAY, LiveClient, Received, decode
from flycam_tools.scene3d import MARKERS_TOPIC, TF_STATIC_TOPIC, TF_TOPIC

from .runs import run_formation

N = 3
STEPS = 60
PERIOD_NS = 40_000_000
MIN_CONSECUTIVE = 20
PER_STEP = [TF_TOPIC, MARKERS_TOPIC, "/flycam/view_ratio",
            *(f"/fc{i}/{s}" for i in range(1, N + 1) for s in ("camera/image_raw", "detection"))]
LATCHED = [TF_STATIC_TOPIC, *(f"/fc{i}/camera/camera_info" for i in range(1, N + 1))]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveRun:
    out: pathlib.Path
    received: list[Received]
    channels: dict[str, Any]
    slow_client_closed: bool


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory, ros_env: dict[str, str]) -> Iterator[LiveRun]:
    out = tmp_path_factory.mktemp("live") / "run"
    port = _free_port()
    failure: list[BaseException] = []

    def run() -> None:
        try:
            run_formation(out, ["--n", str(N), "--camera", "rendered", "--set", f"steps={STEPS}",
                                "--live-port", str(port)], env=ros_env, timeout_s=400)
        except BaseException as err:  # reported by the test
            failure.append(err)

    thread = threading.Thread(target=run)
    thread.start()
    url = f"ws://127.0.0.1:{port}"
    client = LiveClient.open(url, timeout_s=120)
    client.wait_for_channels([*PER_STEP, *LATCHED], timeout_s=30)
    slow = LiveClient.open(url)
    slow.wait_for_channels([*PER_STEP, *LATCHED])
    slow.subscribe([t for t in PER_STEP if t.endswith("image_raw")])  # and never reads
    leaver = LiveClient.open(url)
    leaver.wait_for_channels([TF_TOPIC])
    leaver.subscribe()
    leaver.close()
    client.subscribe()
    received = client.read(lambda _m: False, timeout_s=400)  # until the live view stops at the end of the run
    thread.join(timeout=120)
    slow.close()
    if failure:
        raise failure[0]
    yield LiveRun(out, received, {c.topic: c for c in client.channels.values()}, client.closed)


def _steps(received: list[Received], topic: str) -> list[int]:
    return sorted({m.log_time_ns // PERIOD_NS for m in received if m.topic == topic})


def _longest_run(steps: list[int]) -> int:
    best = run = 1 if steps else 0
    for a, b in itertools.pairwise(steps):
        run = run + 1 if b == a + 1 else 1
        best = max(best, run)
    return best


def test_every_channel_is_advertised_with_its_schema(live_run: LiveRun) -> None:
    schemas = {t: (c.schema_name, c.encoding) for t, c in live_run.channels.items()}
    assert schemas[TF_TOPIC] == ("tf2_msgs/msg/TFMessage", "cdr")
    assert schemas[MARKERS_TOPIC] == ("visualization_msgs/msg/MarkerArray", "cdr")
    assert schemas["/fc2/camera/image_raw"] == ("sensor_msgs/msg/Image", "cdr")
    assert schemas["/flycam/view_ratio"] == ("flycam.ViewRatio", "json")
    assert live_run.channels[TF_TOPIC].schema_encoding == "ros2msg"


def test_the_client_gets_every_channel_for_consecutive_steps_despite_a_slow_and_a_closed_client(
        live_run: LiveRun) -> None:
    summary = json.loads((live_run.out / "summary.json").read_text())
    assert summary["steps"] == STEPS  # the run completed with the slow and the closed client
    for topic in PER_STEP:
        steps = _steps(live_run.received, topic)
        assert _longest_run(steps) >= MIN_CONSECUTIVE, f"{topic}: steps {steps}"
    for topic in LATCHED:
        assert any(m.topic == topic for m in live_run.received), topic
    assert live_run.slow_client_closed  # the server closed the connection when the run ended


def test_decoded_messages_and_the_view_ratio_are_the_runs(live_run: LiveRun) -> None:
    ts = flycam_typestore()
    images = [decode(live_run.channels[m.topic], m.payload, ts) for m in live_run.received
              if m.topic == "/fc1/camera/image_raw"]
    assert images and all(img.encoding == "rgb8" and img.width > 0 for img in images)
    records = [json.loads(m.payload) for m in live_run.received if m.topic == "/flycam/view_ratio"]
    by_step = {r["step"]: r for r in records}
    assert all(len(r["in_view"]) == N and r["view_ratio"] == sum(r["in_view"]) / N for r in records)
    summary = json.loads((live_run.out / "summary.json").read_text())
    if len(by_step) == STEPS:  # every step seen: the mean is the judge's
        assert sum(r["view_ratio"] for r in records) / STEPS == pytest.approx(summary["view_ratio_mean"], abs=1e-12)
    assert min(r["view_ratio"] for r in records) >= summary["view_ratio_min"]


def _bag_at(bag: pathlib.Path, topic: str) -> dict[int, bytes]:
    return {m.timestamp_ns: m.data for m in iter_raw_messages(bag, topics=[topic])}


def test_a_steps_tf_and_markers_are_the_bags_byte_for_byte(live_run: LiveRun) -> None:
    bag = live_run.out / "bag"
    for topic in (TF_TOPIC, MARKERS_TOPIC):
        recorded = _bag_at(bag, topic)
        live = {m.log_time_ns: m.payload for m in live_run.received if m.topic == topic}
        common = sorted(set(recorded) & set(live))
        assert len(common) >= MIN_CONSECUTIVE
        assert all(live[t] == recorded[t] for t in common), topic


def test_replay_live_serves_the_bag_and_seeks_to_a_step(live_run: LiveRun) -> None:
    bag = live_run.out / "bag"
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "flycam_tools.replay", str(bag), "--live", "--port", str(port),
                             "--rate", "0.5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        client = LiveClient.open(f"ws://127.0.0.1:{port}", timeout_s=60)
        assert "playbackControl" in client.server_info["capabilities"], client.server_info
        client.wait_for_channels([TF_TOPIC, MARKERS_TOPIC, "/flycam/view_ratio", "/fc1/camera/image_raw"])
        client.subscribe([TF_TOPIC, "/flycam/view_ratio"])
        first = client.read(lambda m: m.topic == TF_TOPIC, timeout_s=30)
        assert any(m.topic == TF_TOPIC for m in first)
        recorded = _bag_at(bag, TF_TOPIC)
        target_ns = 37 * PERIOD_NS
        client.playback_control(PAUSE)
        client.playback_control(PLAY, seek_ns=target_ns)
        after = client.read(lambda m: m.topic == TF_TOPIC and m.log_time_ns == target_ns, timeout_s=30)
        seen = [m for m in after if m.topic == TF_TOPIC and m.log_time_ns == target_ns]
        assert seen, f"no /tf at the seek time; got {[m.log_time_ns for m in after if m.topic == TF_TOPIC][-5:]}"
        assert seen[0].payload == recorded[target_ns]
        client.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, stderr = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, stderr = proc.communicate()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
