"""flycam_tools.bag: typestore, writer -> reader round trips, message counts, missing topics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from bagfixtures import (
    AGENT_IDS,
    SCENARIO_YAML,
    VERSION,
    border_case_detections,
    border_case_ground_truth,
    random_run,
    write_placeholder,
    write_run,
)

from flycam_tools import bag as bagmod
from flycam_tools.bag import (
    AGENT_TOPICS,
    GLOBAL_TOPICS,
    GROUND_TRUTH_TOPIC,
    SCENARIO_KEY,
    VERSION_KEY,
    expected_topics,
    flycam_msg_dir,
    flycam_typestore,
    open_run_writer,
    read_run,
    write_detections,
    write_ground_truth,
)
from flycam_tools.errors import BagError, MessageDefinitionError
from flycam_tools.metrics import DETECTED, MISSING

REPO_ROOT = Path(__file__).resolve().parents[2]
FLYCAM_TYPES = ("Detection", "Goal", "NeighbourReadings", "StepAck", "VelocityShare", "WorldState")


# ----------------------------------------------------------------------------- typestore


def test_typestore_has_every_flycam_message_and_the_jazzy_ones() -> None:
    store = flycam_typestore()
    for name in FLYCAM_TYPES:
        assert f"flycam_msgs/msg/{name}" in store.types
    for msgtype in {*GLOBAL_TOPICS.values(), *AGENT_TOPICS.values()}:
        assert msgtype in store.types
    assert store.types["flycam_msgs/msg/Detection"].DROPPED == 2


@pytest.mark.parametrize("name", FLYCAM_TYPES)
def test_typestore_hashes_match_the_rosidl_build(name: str) -> None:
    built = REPO_ROOT / "install" / "share" / "flycam_msgs" / "msg" / f"{name}.json"
    if not built.is_file():
        pytest.skip("flycam_msgs is not built (launch_scripts/setup.sh)")
    hashes = json.loads(built.read_text())["type_hashes"]
    want = next(h["hash_string"] for h in hashes if h["type_name"] == f"flycam_msgs/msg/{name}")
    assert flycam_typestore().hash_rihs01(f"flycam_msgs/msg/{name}") == want


def test_msg_dir_prefers_ament_prefix_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    share = tmp_path / "prefix" / "share" / "flycam_msgs" / "msg"
    share.mkdir(parents=True)
    for msg in (REPO_ROOT / "src" / "flycam_msgs" / "msg").glob("*.msg"):
        (share / msg.name).write_text(msg.read_text())
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'empty'}:{tmp_path / 'prefix'}")
    assert flycam_msg_dir() == share
    assert "flycam_msgs/msg/WorldState" in flycam_typestore().types


def test_msg_dir_falls_back_to_the_source_tree(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    assert flycam_msg_dir() == REPO_ROOT / "src" / "flycam_msgs" / "msg"


def test_msg_dir_not_found_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bagmod, "_msg_dir_candidates", lambda: [tmp_path / "nowhere"])
    with pytest.raises(MessageDefinitionError, match=r"cannot find the flycam_msgs \.msg files; looked in .*nowhere"):
        flycam_typestore()


# ----------------------------------------------------------------------------- round trip


def test_round_trip_random_run(tmp_path: Path) -> None:
    gt, det = random_run(seed=3)
    record = read_run(write_run(tmp_path / "bag", gt, det))
    got = record.ground_truth
    assert got is not None
    np.testing.assert_array_equal(got.steps, gt.steps)
    np.testing.assert_array_equal(got.agent_ids, gt.agent_ids)
    for name in ("target_position", "target_velocity", "drone_position", "drone_velocity", "drone_orientation"):
        np.testing.assert_array_equal(getattr(got, name), getattr(gt, name), err_msg=name)
    np.testing.assert_array_equal(got.odom_origin, gt.odom_origin)
    np.testing.assert_allclose(got.time, gt.time, rtol=0, atol=1e-12)
    # rotation -> quaternion -> rotation
    np.testing.assert_allclose(got.camera_rotation, gt.camera_rotation, rtol=0, atol=1e-12)
    assert (got.focal_px, got.width, got.height) == (gt.focal_px, gt.width, gt.height)
    rdet = record.detections
    assert rdet is not None
    np.testing.assert_array_equal(rdet.steps, det.steps)
    np.testing.assert_array_equal(rdet.status, det.status)
    np.testing.assert_array_equal(rdet.uv, det.uv)  # NaN where not detected, on both sides
    assert np.isnan(rdet.uv[det.status != DETECTED]).all()


def test_round_trip_custom_data_and_counts(tmp_path: Path) -> None:
    gt, det = border_case_ground_truth(), border_case_detections()
    record = read_run(write_run(tmp_path / "bag", gt, det))
    assert record.custom_data[SCENARIO_KEY] == SCENARIO_YAML
    assert record.custom_data[VERSION_KEY] == VERSION
    assert record.scenario_yaml == SCENARIO_YAML and record.version == VERSION
    assert yaml.safe_load(record.scenario_yaml)["n_drones"] == 4
    # 4 ground-truth messages; one detection message per non-MISSING status
    per_agent = (det.status != MISSING).sum(axis=0)
    assert record.message_counts[GROUND_TRUTH_TOPIC] == 4
    for agent, count in zip(AGENT_IDS, per_agent, strict=True):
        assert record.message_counts[f"/fc{agent}/detection"] == count
    assert record.message_counts["/fc4/detection"] == 3  # MISSING at step 1 wrote nothing
    assert record.topic_types[GROUND_TRUTH_TOPIC] == "flycam_msgs/msg/WorldState"
    assert record.detections is not None and record.detections.status[1, 3] == MISSING
    assert record.agent_ids == AGENT_IDS


def test_metadata_yaml_holds_custom_data_as_rosbag2_does(tmp_path: Path) -> None:
    path = write_run(tmp_path / "bag", border_case_ground_truth(), None)
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"] == {SCENARIO_KEY: SCENARIO_YAML, VERSION_KEY: VERSION}
    assert meta["storage_identifier"] == "mcap"
    assert [p.name for p in path.iterdir() if p.suffix == ".mcap"] == meta["relative_file_paths"]


def test_bare_mcap_file_and_file_inside_bag_dir(tmp_path: Path) -> None:
    path = write_run(tmp_path / "bag", border_case_ground_truth(), None)
    mcap = next(path.glob("*.mcap"))
    inside = read_run(mcap)  # an .mcap of a bag directory reads the whole directory
    assert inside.custom_data[SCENARIO_KEY] == SCENARIO_YAML
    lone = tmp_path / "lone.mcap"
    lone.write_bytes(mcap.read_bytes())
    bare = read_run(lone)
    assert bare.custom_data == {}
    assert bare.ground_truth is not None and bare.ground_truth.n_steps == 4


def test_detections_without_ground_truth(tmp_path: Path) -> None:
    record = read_run(write_run(tmp_path / "bag", None, border_case_detections()))
    assert record.ground_truth is None
    det = record.detections
    assert det is not None
    np.testing.assert_array_equal(det.steps, [0, 1, 2, 3])
    np.testing.assert_array_equal(det.agent_ids, AGENT_IDS)
    assert GROUND_TRUTH_TOPIC in record.missing_topics
    np.testing.assert_allclose(det.time, [0.0, 0.04, 0.08, 0.12], atol=1e-12)


def test_detections_on_steps_without_ground_truth_are_ignored(tmp_path: Path) -> None:
    gt, det = border_case_ground_truth(), border_case_detections()
    with open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer:
        for row in (0, 2):
            writer.write(GROUND_TRUTH_TOPIC, bagmod.world_state_message(writer.typestore, gt, row))
        write_detections(writer, det)
    record = read_run(tmp_path / "bag")
    assert record.ground_truth is not None and record.ground_truth.steps.tolist() == [0, 2]
    assert record.detections is not None
    np.testing.assert_array_equal(record.detections.status, det.status[[0, 2]])


def test_repeated_ground_truth_step_keeps_first(tmp_path: Path) -> None:
    gt = border_case_ground_truth()
    with open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer:
        write_ground_truth(writer, gt)
        again = bagmod.world_state_message(writer.typestore, gt, 3)
        again.step = 0
        writer.write(GROUND_TRUTH_TOPIC, again)
    got = read_run(tmp_path / "bag").ground_truth
    assert got is not None
    np.testing.assert_array_equal(got.drone_position, gt.drone_position)


# ----------------------------------------------------------------------------- missing topics


def test_missing_topics_lists_what_was_not_recorded(tmp_path: Path) -> None:
    record = read_run(write_run(tmp_path / "bag", border_case_ground_truth(), border_case_detections()))
    want = sorted(t for t in expected_topics(AGENT_IDS) if t != GROUND_TRUTH_TOPIC and not t.endswith("/detection"))
    assert list(record.missing_topics) == want
    assert "/clock" in want and "/fc3/goal" in want and len(want) == 2 + 4 * 7


@pytest.mark.parametrize("camera", ["camera/image_raw", "camera/projection"])
def test_complete_run_has_no_missing_topics(tmp_path: Path, camera: str) -> None:
    gt, det = border_case_ground_truth(), border_case_detections()
    topics = {t: ty for t, ty in expected_topics(AGENT_IDS).items() if t != GROUND_TRUTH_TOPIC}
    if camera == "camera/projection":  # the simulation's projection mode: no images
        for agent in AGENT_IDS:
            del topics[f"/fc{agent}/camera/image_raw"]
            topics[f"/fc{agent}/camera/projection"] = "flycam_msgs/msg/Detection"
    with open_run_writer(tmp_path / "bag", scenario_yaml=SCENARIO_YAML, version=VERSION) as writer:
        write_ground_truth(writer, gt)
        write_detections(writer, det)
        for topic, msgtype in topics.items():
            if not topic.endswith("/detection"):
                write_placeholder(writer, topic, msgtype, steps=2)
    record = read_run(tmp_path / "bag")
    assert record.missing_topics == ()
    assert record.message_counts["/clock"] == 2


def test_expected_topics_contract() -> None:
    topics = expected_topics([2])
    assert topics == {
        "/clock": "rosgraph_msgs/msg/Clock",
        "/flycam/ground_truth": "flycam_msgs/msg/WorldState",
        "/flycam/step_ack": "flycam_msgs/msg/StepAck",
        "/fc2/camera/image_raw": "sensor_msgs/msg/Image",
        "/fc2/camera/camera_info": "sensor_msgs/msg/CameraInfo",
        "/fc2/odom": "nav_msgs/msg/Odometry",
        "/fc2/neighbours": "flycam_msgs/msg/NeighbourReadings",
        "/fc2/velocity/predicted": "flycam_msgs/msg/VelocityShare",
        "/fc2/velocity/consensus": "flycam_msgs/msg/VelocityShare",
        "/fc2/detection": "flycam_msgs/msg/Detection",
        "/fc2/goal": "flycam_msgs/msg/Goal",
    }


# ----------------------------------------------------------------------------- writer


def test_writer_refuses_existing_path_and_type_change(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    with pytest.raises(BagError, match=r"taken: cannot create bag: .*exists"):
        open_run_writer(tmp_path / "taken", scenario_yaml="", version="x")
    with open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer:
        writer.write_raw("/a", "std_msgs/msg/String", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", timestamp_ns=0)
        with pytest.raises(BagError, match="topic /a already has type std_msgs/msg/String"):
            writer.add_topic("/a", "std_msgs/msg/Int32")
        with pytest.raises(BagError, match="unknown message type no_pkg/msg/Nope"):
            writer.add_topic("/b", "no_pkg/msg/Nope")
        with pytest.raises(ValueError, match="has no header: pass timestamp_ns"):
            writer.write("/c", writer.typestore.types["std_msgs/msg/String"](data="hi"))
    assert writer.message_count == 1


def test_writer_aborts_on_exception(tmp_path: Path) -> None:
    with (
        pytest.raises(RuntimeError, match="boom"),
        open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer,
    ):
        write_ground_truth(writer, border_case_ground_truth())
        raise RuntimeError("boom")
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    with pytest.raises(BagError, match=r"no metadata\.yaml"):
        read_run(tmp_path / "bag")


def test_record_timestamps_are_header_stamps(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    path = write_run(tmp_path / "bag", border_case_ground_truth(), None)
    with Reader(path) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert stamps == [0, 40_000_000, 80_000_000, 120_000_000]


def test_registered_but_silent_topics_are_missing(tmp_path: Path) -> None:
    with open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer:
        writer.add_topics(expected_topics(AGENT_IDS))
        write_ground_truth(writer, border_case_ground_truth())
    record = read_run(tmp_path / "bag")
    assert record.message_counts["/fc1/goal"] == 0
    assert "/fc1/goal" in record.missing_topics and "/fc1/detection" in record.missing_topics
    assert GROUND_TRUTH_TOPIC not in record.missing_topics


def test_rclpy_serialized_messages_read_back(tmp_path: Path) -> None:
    """The recorder path: CDR bytes from rclpy.serialization go in through write_raw."""
    msgs = pytest.importorskip("flycam_msgs.msg", reason="flycam_msgs not on the path (source env.sh)")
    serialization = pytest.importorskip("rclpy.serialization")
    geometry = pytest.importorskip("geometry_msgs.msg")
    state = msgs.WorldState(
        step=7,
        agent_ids=[1, 2],
        drone_poses=[geometry.Pose(), geometry.Pose()],
        drone_velocities=[geometry.Vector3(x=1.0, y=2.0), geometry.Vector3()],
        camera_orientations=[geometry.Quaternion(), geometry.Quaternion()],
        odom_origins=[geometry.Point(), geometry.Point()],
        focal_length_px=153.9,
        image_width=100,
        image_height=100,
    )
    state.target_position.x = 5.0
    detection = msgs.Detection(agent_id=2, step=7, status=msgs.Detection.DETECTED, u=1.5, v=-2.0)
    with open_run_writer(tmp_path / "bag", scenario_yaml="", version="x") as writer:
        writer.write_raw(
            GROUND_TRUTH_TOPIC, "flycam_msgs/msg/WorldState", serialization.serialize_message(state), timestamp_ns=0
        )
        writer.write_raw(
            "/fc2/detection", "flycam_msgs/msg/Detection", serialization.serialize_message(detection), timestamp_ns=0
        )
    record = read_run(tmp_path / "bag")
    assert record.ground_truth is not None and record.detections is not None
    assert record.ground_truth.steps.tolist() == [7]
    assert record.ground_truth.target_position[0].tolist() == [5.0, 0.0, 0.0]
    assert record.ground_truth.drone_velocity[0, 0].tolist() == [1.0, 2.0, 0.0]
    assert record.detections.status.tolist() == [[MISSING, DETECTED]]
    assert record.detections.uv[0, 1].tolist() == [1.5, -2.0]
