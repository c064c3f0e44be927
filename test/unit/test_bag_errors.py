"""flycam_tools.bag: every broken input is a BagError with a one-line message naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bagfixtures import border_case_detections, border_case_ground_truth, write_run
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from flycam_tools.bag import GROUND_TRUTH_TOPIC, flycam_msg_dir, open_run_writer, read_run
from flycam_tools.errors import BagError, FlycamError

SEED = 20240611


def good_bag(tmp_path: Path) -> Path:
    return write_run(tmp_path / "good", border_case_ground_truth(), border_case_detections())


def mcap_of(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def check_one_line(err: pytest.ExceptionInfo[BagError], path: Path) -> None:
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message
    assert isinstance(err.value, FlycamError)


def test_missing_path(tmp_path: Path) -> None:
    path = tmp_path / "no_such_run"
    with pytest.raises(BagError, match="no such file or directory") as err:
        read_run(path)
    check_one_line(err, path)


def test_text_file_is_not_a_bag(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("this is not a bag\n")
    with pytest.raises(BagError, match=r"not a bag \(expected a rosbag2 directory or an \.mcap file\)") as err:
        read_run(path)
    check_one_line(err, path)


def test_random_bytes_mcap_file(tmp_path: Path) -> None:
    path = tmp_path / "noise.mcap"
    path.write_bytes(np.random.default_rng(SEED).bytes(4096))
    with pytest.raises(BagError, match="not an MCAP file") as err:
        read_run(path)
    check_one_line(err, path)


def test_random_bytes_inside_a_bag_directory(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    mcap_of(bag).write_bytes(np.random.default_rng(SEED).bytes(4096))
    with pytest.raises(BagError, match="not an MCAP file") as err:
        read_run(bag)
    check_one_line(err, mcap_of(bag))


def test_directory_without_metadata(tmp_path: Path) -> None:
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"not a rosbag2 bag directory \(no metadata.yaml\)"):
        read_run(tmp_path / "empty_dir")


def test_garbage_metadata_yaml(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    (bag / "metadata.yaml").write_text("{{{ not: yaml: at all\n  - [")
    with pytest.raises(BagError, match="not a readable rosbag2 bag: ReaderError") as err:
        read_run(bag)
    check_one_line(err, bag)


def test_metadata_of_another_format(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    (bag / "metadata.yaml").write_text("hello: world\n")
    with pytest.raises(BagError, match=r"not a readable rosbag2 bag: .*metadata key is missing"):
        read_run(bag)


def test_empty_mcap_file(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    mcap_of(bag).write_bytes(b"")
    with pytest.raises(BagError, match=r"empty file \(0 bytes\)"):
        read_run(bag)


def test_empty_bag(tmp_path: Path) -> None:
    with open_run_writer(tmp_path / "empty", scenario_yaml="", version="x") as writer:
        writer.add_topic(GROUND_TRUTH_TOPIC, "flycam_msgs/msg/WorldState")
    with pytest.raises(BagError, match=r"empty bag \(no messages\)") as err:
        read_run(tmp_path / "empty")
    check_one_line(err, tmp_path / "empty")


def test_truncated_bag_cut_in_half(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    data = mcap_of(bag).read_bytes()
    mcap_of(bag).write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="truncated MCAP file") as err:
        read_run(bag)
    check_one_line(err, mcap_of(bag))


def test_corrupt_middle_with_intact_end_is_still_a_bag_error(tmp_path: Path) -> None:
    # first half + the last 64 bytes: both magics are there, so rosbags itself has to fail
    bag = good_bag(tmp_path)
    data = mcap_of(bag).read_bytes()
    mcap_of(bag).write_bytes(data[: len(data) // 2] + data[-64:])
    with pytest.raises(BagError, match="not a readable rosbag2 bag") as err:
        read_run(bag)
    check_one_line(err, bag)


def test_wrong_type_on_ground_truth_topic(tmp_path: Path) -> None:
    with open_run_writer(tmp_path / "wrong", scenario_yaml="", version="x") as writer:
        writer.write(GROUND_TRUTH_TOPIC, writer.typestore.types["std_msgs/msg/String"](data="hi"), timestamp_ns=0)
    with pytest.raises(
        BagError, match=r"topic /flycam/ground_truth has type std_msgs/msg/String, expected flycam_msgs/msg/WorldState"
    ) as err:
        read_run(tmp_path / "wrong")
    check_one_line(err, tmp_path / "wrong")


def test_wrong_type_on_detection_topic(tmp_path: Path) -> None:
    with open_run_writer(tmp_path / "wrong", scenario_yaml="", version="x") as writer:
        writer.write("/fc2/detection", writer.typestore.types["std_msgs/msg/String"](data="hi"), timestamp_ns=0)
    with pytest.raises(BagError, match="topic /fc2/detection has type std_msgs/msg/String"):
        read_run(tmp_path / "wrong")


def test_other_definition_of_world_state(tmp_path: Path) -> None:
    """Same type name, different fields (an older flycam_msgs): the hash tells them apart."""
    old = get_typestore(Stores.ROS2_JAZZY)
    text = (flycam_msg_dir() / "WorldState.msg").read_text().replace("uint32 image_height", "")
    old.register(get_types_from_msg(text, "flycam_msgs/msg/WorldState"))
    with open_run_writer(tmp_path / "old", scenario_yaml="", version="x", typestore=old) as writer:
        writer.add_topic(GROUND_TRUTH_TOPIC, "flycam_msgs/msg/WorldState")
        writer.write_raw(GROUND_TRUTH_TOPIC, "flycam_msgs/msg/WorldState", b"\x00\x01\x00\x00", timestamp_ns=0)
    with pytest.raises(BagError, match="recorded with another definition of flycam_msgs/msg/WorldState"):
        read_run(tmp_path / "old")


def test_undecodable_message(tmp_path: Path) -> None:
    with open_run_writer(tmp_path / "bad", scenario_yaml="", version="x") as writer:
        writer.write_raw(GROUND_TRUTH_TOPIC, "flycam_msgs/msg/WorldState", b"\x00\x01\x00\x00\x05", timestamp_ns=0)
    with pytest.raises(BagError, match="cannot decode a flycam_msgs/msg/WorldState message on /flycam/ground_truth"):
        read_run(tmp_path / "bad")


def test_detection_on_the_wrong_namespace(tmp_path: Path) -> None:
    from bagfixtures import AGENT_IDS

    from flycam_tools.bag import detection_message

    det = border_case_detections()
    with open_run_writer(tmp_path / "ns", scenario_yaml="", version="x") as writer:
        writer.write("/fc9/detection", detection_message(writer.typestore, det, 0, 0, time_s=0.0))
    assert AGENT_IDS[0] == 1
    with pytest.raises(BagError, match="/fc9/detection carries a detection of agent_id 1"):
        read_run(tmp_path / "ns")
