"""The live view's pure parts and its WebSocket sink with a real client (flycam_tools.live_view, live_client)."""

from __future__ import annotations

import json
import socket
from typing import Any

import numpy as np
import pytest
from bagfixtures import random_run

from flycam_agent.common.scenario import load_scenario
from flycam_agent.ros import cdr
from flycam_tools.bag import flycam_typestore
from flycam_tools.live_client import LiveClient, decode
from flycam_tools.live_view import (
    VIEW_RATIO_TOPIC,
    LiveServer,
    StepAssembler,
    input_topics,
    served_topics,
    view_ratio_record,
)
from flycam_tools.metrics import DETECTED, NOT_VISIBLE, view_ratio
from flycam_tools.scene3d import TF_STATIC_TOPIC, TF_TOPIC, ground_truth_of_cdr


@pytest.fixture(scope="module")
def typestore() -> Any:
    return flycam_typestore()


# ----------------------------------------------------------------------------------------------- assembler
def test_a_step_goes_out_when_every_topic_is_in() -> None:
    assembler = StepAssembler(["a", "b"])
    assert assembler.add("a", 0, b"a0") == []
    out = assembler.add("b", 0, b"b0")
    assert [(s.step, s.messages) for s in out] == [(0, {"a": b"a0", "b": b"b0"})]
    assert assembler.add("a", 0, b"again") == []  # a step already handed out
    assert assembler.ignored == 1


def test_steps_go_out_in_order_and_an_incomplete_one_after_the_lag() -> None:
    assembler = StepAssembler(["a", "b"], lag_steps=2)
    assembler.add("a", 0, b"")  # step 0 never gets "b" (a silent drone)
    assert [s.step for s in assembler.add("a", 1, b"") + assembler.add("b", 1, b"")] == []  # waits for step 0
    out = assembler.add("a", 2, b"")  # two steps later: step 0 goes out with what it has, then step 1
    assert [s.step for s in out] == [0, 1]
    assert assembler.partial == 1


def test_a_view_that_fell_behind_skips_old_steps() -> None:
    assembler = StepAssembler(["a"], max_lag=3)
    assembler.add("b", 0, b"")  # step 0 incomplete ("b" is not expected; "a" of step 0 never comes)
    out = assembler.add("a", 10, b"")  # far ahead: step 0 is stale, dropped; step 10 goes out
    assert [s.step for s in out] == [10]
    assert assembler.dropped == 1


# ----------------------------------------------------------------------------------------------- topics
def test_inputs_and_channels_follow_camera_mode_and_mount() -> None:
    rendered = load_scenario("lt", overrides={"n_cameras": 3, "camera_mode": "rendered", "camera_mount": "locked"})
    per_step, latched = input_topics(rendered)
    assert "/fc3/camera/image_raw" in per_step and "/fc1/camera/mounting" in per_step
    assert set(latched) == {f"/fc{i}/camera/camera_info" for i in (1, 2, 3)}
    rigid = load_scenario("lt", overrides={"n_cameras": 3, "camera_mode": "projection", "camera_mount": "rigid"})
    per_step, latched = input_topics(rigid)
    assert not any(t.endswith("image_raw") for t in per_step)
    assert "/fc2/camera/mounting" in latched
    served = served_topics({**per_step, **latched})
    assert {TF_TOPIC, TF_STATIC_TOPIC, "/flycam/markers", "/fc1/detection"} <= set(served)
    assert not any(t.endswith(("odom", "mounting")) for t in served)  # in the TF tree instead


def test_view_ratio_record_is_the_judges_number(typestore: Any) -> None:
    gt, _ = random_run(3, n_steps=4, n_agents=5)
    for row in range(gt.n_steps):
        data = cdr.encode_world_state(
            round(float(gt.time[row]) * 1e9), "world", int(gt.steps[row]), gt.target_position[row], (0, 0, 0),
            [int(i) for i in gt.agent_ids], [(*p, *q) for p, q in zip(gt.drone_position[row], gt.drone_orientation[row],
                                                                        strict=True)],
            [(0.0, 0.0, 0.0)] * gt.n_agents, [_quat_of(r) for r in gt.camera_rotation[row]],
            [(0.0, 0.0, 0.0)] * gt.n_agents, gt.focal_px, gt.width, gt.height)
        truth = ground_truth_of_cdr(typestore, data)
        statuses: list[int | None] = [DETECTED, NOT_VISIBLE, DETECTED, None, DETECTED]
        record = view_ratio_record(truth, statuses)
        assert record["step"] == int(gt.steps[row])
        assert record["view_ratio"] == pytest.approx(float(view_ratio(truth)[0]), abs=0)
        assert record["detection_ratio"] is None  # one detection missing
        assert view_ratio_record(truth, [DETECTED, NOT_VISIBLE, DETECTED, DETECTED, NOT_VISIBLE])[
            "detection_ratio"] == pytest.approx(0.6)
        assert sum(record["in_view"]) / 5 == record["view_ratio"]


def _quat_of(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """xyzw of a rotation matrix (Shepperd, enough for the fixture's proper rotations)."""
    m = rotation
    w = np.sqrt(max(1e-12, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    return ((m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w), w)


# ----------------------------------------------------------------------------------------------- server + client
def test_a_client_receives_the_bytes_as_logged_and_latched_messages_again(typestore: Any) -> None:
    topics = {TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage", "/fc1/detection": "flycam_msgs/msg/Detection"}
    server = LiveServer(topics, typestore, port=0, latched=[TF_STATIC_TOPIC])
    try:
        static = bytes(typestore.serialize_cdr(typestore.types["tf2_msgs/msg/TFMessage"](transforms=[]),
                                               "tf2_msgs/msg/TFMessage"))
        server.log(TF_STATIC_TOPIC, static, 5)  # before anyone is connected
        client = LiveClient.open(f"ws://127.0.0.1:{server.port}", timeout_s=10)
        channels = client.wait_for_channels([*topics, VIEW_RATIO_TOPIC])
        by_topic = {c.topic: c for c in channels.values()}
        assert by_topic["/fc1/detection"].schema_encoding == "ros2msg"
        assert "\nstd_msgs/Header header\n" in by_topic["/fc1/detection"].schema
        assert "MSG: std_msgs/Header\n" in by_topic["/fc1/detection"].schema
        assert by_topic[VIEW_RATIO_TOPIC].encoding == "json"
        client.subscribe()
        detection = cdr.encode_detection(40_000_000, "fc1/camera_optical", 1, 1, DETECTED, 1.5, -2.0, 42)
        deadline_hits: list[Any] = []
        for _ in range(50):  # the subscription reaches the server's thread a moment after it is sent
            if server.wants("/fc1/detection"):
                break
            deadline_hits += client.read(lambda _m: True, timeout_s=0.05)
        assert server.wants("/fc1/detection")
        server.resend_latched()
        server.log("/fc1/detection", detection, 40_000_000)
        server.log_view_ratio({"step": 1, "view_ratio": 1.0}, 40_000_000)
        got = deadline_hits + client.read(lambda m: m.topic == VIEW_RATIO_TOPIC, timeout_s=5)
        payloads = {m.topic: m for m in got}
        assert payloads[TF_STATIC_TOPIC].payload == static and payloads[TF_STATIC_TOPIC].log_time_ns == 5
        assert payloads["/fc1/detection"].payload == detection
        decoded = decode(by_topic["/fc1/detection"], detection, typestore)
        assert (decoded.agent_id, decoded.u, decoded.v) == (1, 1.5, -2.0)
        assert json.loads(payloads[VIEW_RATIO_TOPIC].payload) == {"step": 1, "view_ratio": 1.0}
        client.close()
    finally:
        server.close()


def test_a_port_in_use_is_one_line(typestore: Any) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        with pytest.raises(OSError, match=f"cannot serve on 127.0.0.1:{port}") as err:
            LiveServer({}, typestore, port=port)
        assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------------------------- command lines
@pytest.mark.parametrize(("args", "error"), [
    (["bag", "--port", "9000"], "--port and --host need --live"),
    (["bag", "--live", "--max-speed"], "--live serves the bag at --rate"),
    (["bag", "--live", "--port", "70000"], "--port must be in 0..65535, got 70000"),
])
def test_replay_live_options_are_checked_in_one_line(args: list[str], error: str,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_tools.replay import main

    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert error in err and len(err.splitlines()) == 1


def test_replay_live_of_a_missing_bag_is_one_line(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from flycam_tools.replay import main

    assert main([str(tmp_path / "nothing"), "--live", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flycam-replay: error:") and "nothing" in err and len(err.splitlines()) == 1
