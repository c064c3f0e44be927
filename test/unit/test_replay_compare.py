"""Exact field comparison of decoded messages (the open-loop regression's judge)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_tools.bag import flycam_typestore
from flycam_tools.compare import (
    MISSING_MESSAGE,
    Difference,
    first_difference,
    format_value,
    message_fields,
    values_equal,
)

TYPESTORE = flycam_typestore()
T = TYPESTORE.types


def goal(x: float = 1.0, heading_y: float = 0.0, branch: int = 1, step: int = 7) -> object:
    return T["flycam_msgs/msg/Goal"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=280_000_000),
                                        frame_id="fc2/odom"),
        agent_id=2, step=step,
        position=T["geometry_msgs/msg/Point"](x=x, y=2.0, z=0.0),
        heading=T["geometry_msgs/msg/Vector3"](x=1.0, y=heading_y, z=0.0),
        feedforward_velocity=T["geometry_msgs/msg/Vector3"](x=2.0, y=0.0, z=0.0),
        branch=branch,
    )


def round_trip(msg: object, msgtype: str) -> object:
    """Serialized and decoded again, as the replay compares them."""
    return TYPESTORE.deserialize_cdr(TYPESTORE.serialize_cdr(msg, msgtype), msgtype)


def readings(ids: list[int], ys: list[float]) -> object:
    return T["flycam_msgs/msg/NeighbourReadings"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="x"),
        agent_id=1, step=25, neighbour_ids=np.array(ids, dtype=np.uint32),
        relative_positions=[T["geometry_msgs/msg/Vector3"](x=0.0, y=y, z=0.0) for y in ys],
    )


def test_message_fields_in_definition_order() -> None:
    fields = list(message_fields(round_trip(goal(), "flycam_msgs/msg/Goal"), "goal"))
    names = [name for name, _ in fields]
    assert names == [
        "goal.header.stamp.sec", "goal.header.stamp.nanosec", "goal.header.frame_id", "goal.agent_id", "goal.step",
        "goal.position.x", "goal.position.y", "goal.position.z", "goal.heading.x", "goal.heading.y",
        "goal.heading.z", "goal.feedforward_velocity.x", "goal.feedforward_velocity.y",
        "goal.feedforward_velocity.z", "goal.branch",
    ]
    values = dict(fields)
    assert values["goal.header.stamp.nanosec"] == 280_000_000 and type(values["goal.branch"]) is int


def test_identical_messages() -> None:
    a = round_trip(goal(), "flycam_msgs/msg/Goal")
    b = round_trip(goal(), "flycam_msgs/msg/Goal")
    assert first_difference(a, b, prefix="goal") is None
    assert first_difference(None, None) is None


def test_the_smallest_float_change_is_found() -> None:
    x = 0.1 + 0.2
    a = round_trip(goal(x=x), "flycam_msgs/msg/Goal")
    b = round_trip(goal(x=math.nextafter(x, 1.0)), "flycam_msgs/msg/Goal")
    diff = first_difference(a, b, prefix="goal")
    assert diff == Difference("goal.position.x", x, math.nextafter(x, 1.0))
    assert format_value(diff.recorded) == "0.30000000000000004"


def test_first_of_several_differences_and_integers() -> None:
    a = round_trip(goal(heading_y=0.0, branch=1), "flycam_msgs/msg/Goal")
    b = round_trip(goal(heading_y=0.5, branch=2), "flycam_msgs/msg/Goal")
    assert first_difference(a, b, prefix="goal") == Difference("goal.heading.y", 0.0, 0.5)
    c = round_trip(goal(branch=2), "flycam_msgs/msg/Goal")
    assert first_difference(a, c, prefix="goal") == Difference("goal.branch", 1, 2)


def test_nan_equals_nan_but_not_a_number() -> None:
    det = T["flycam_msgs/msg/Detection"]
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="f")
    a = det(header=header, agent_id=1, step=0, status=1, u=math.nan, v=math.nan, pixel_count=0)
    b = det(header=header, agent_id=1, step=0, status=1, u=math.nan, v=math.nan, pixel_count=0)
    c = det(header=header, agent_id=1, step=0, status=0, u=3.0, v=math.nan, pixel_count=0)
    msgtype = "flycam_msgs/msg/Detection"
    assert first_difference(round_trip(a, msgtype), round_trip(b, msgtype)) is None
    diff = first_difference(round_trip(a, msgtype), round_trip(c, msgtype), prefix="detection")
    assert diff == Difference("detection.status", 1, 0)
    assert values_equal(math.nan, math.nan) and not values_equal(math.nan, 1.0) and not values_equal(0.0, "0")
    assert values_equal(1, 1.0)  # numbers by value


def test_sequences_compare_element_wise_and_by_length() -> None:
    msgtype = "flycam_msgs/msg/NeighbourReadings"
    a = round_trip(readings([2, 6], [1.0, -1.0]), msgtype)
    assert first_difference(a, round_trip(readings([2, 6], [1.0, -1.0]), msgtype)) is None
    assert first_difference(a, round_trip(readings([2, 5], [1.0, -1.0]), msgtype), prefix="n") == Difference(
        "n.neighbour_ids[1]", 6, 5)
    assert first_difference(a, round_trip(readings([2, 6], [1.0, -2.0]), msgtype), prefix="n") == Difference(
        "n.relative_positions[1].y", -1.0, -2.0)
    shorter = first_difference(a, round_trip(readings([2], [1.0]), msgtype), prefix="n")
    assert shorter == Difference("n.neighbour_ids.length", 2, 1)


def test_missing_messages() -> None:
    a = round_trip(goal(), "flycam_msgs/msg/Goal")
    assert first_difference(None, a, prefix="goal") == Difference("goal", MISSING_MESSAGE, "<message>")
    assert first_difference(a, None, prefix="goal") == Difference("goal", "<message>", MISSING_MESSAGE)
    assert format_value(MISSING_MESSAGE) == MISSING_MESSAGE and format_value("fc1/odom") == "'fc1/odom'"


@pytest.mark.parametrize("value", [1.0 / 3.0, -0.0, 1e-300, 2.0000172661162416])
def test_format_value_round_trips(value: float) -> None:
    assert float(format_value(value)) == value
