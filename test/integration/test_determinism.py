"""The same scenario and seed give the same bag: two distributed runs, compared message by message.

Decoded (rosbags) and in record order, floats compared by their bytes, every topic of the bag:
sensors, agent outputs, ground truth, the recorder's acks and 3D scene. The CDR bytes may differ
only in alignment padding (Fast CDR leaves it uninitialised; docs/DESIGN.md). A rigid camera is
used because its one latched mounting per drone arrives in DDS delivery order: the recorder must
write those in a fixed order for the bag to be the same.
"""

from __future__ import annotations

import pathlib

import pytest

from .runs import decoded_messages, run_formation

pytestmark = [pytest.mark.ros]

ARGS = ["--scenario", "st", "--n", "6", "--camera", "projection", "--mount", "rigid", "--heading", "velocity",
        "--set", "steps=40", "--seed", "4", "--set", "noise_pn=0.02", "--set", "proximity_noise=0.05"]


def test_two_runs_give_the_same_bag(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    bags = []
    for name in ("first", "second"):
        run_formation(tmp_path / name, ARGS, env=ros_env)
        bags.append(decoded_messages(tmp_path / name / "bag"))
    first, second = bags
    assert len(first) == len(second) > 40 * (7 * 6 + 2)  # 7 N + 2 per step with a rigid camera
    for index, (a, b) in enumerate(zip(first, second, strict=True)):
        assert a == b, f"message {index} differs: {a[0]} at {a[1]} ns vs {b[0]} at {b[1]} ns"
    assert sum(1 for topic, _, _ in first if topic.endswith("/camera/mounting")) == 6
    assert sum(1 for topic, _, _ in first if topic.endswith("/camera/camera_info")) == 6  # latched, once
