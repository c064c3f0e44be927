"""Exact field-by-field comparison of two decoded messages (for the open-loop regression of flycam-replay).

Messages are rosbags message objects (dataclasses, as ``Typestore.deserialize_cdr`` returns
them). :func:`message_fields` flattens one into ``(path, value)`` pairs in definition order
(``position.x``, ``relative_positions[1].y``, ``header.stamp.sec``); :func:`first_difference`
walks two of them and returns the first field whose values differ. Floats are compared
exactly (``==``), except that NaN equals NaN: a Detection that is not DETECTED carries NaN in
``u`` and ``v``, and the same NaN in a replay is no difference.

Pure Python + numpy: no rclpy, no rosbags import.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["MISSING_MESSAGE", "Difference", "first_difference", "format_value", "message_fields", "values_equal"]

MISSING_MESSAGE = "<no message>"
"""The value shown for a message that one side does not have."""


def values_equal(a: Any, b: Any) -> bool:
    """Exact equality of two leaf values; NaN equals NaN; ints and floats compare by value."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if type(a) is not type(b) and not (isinstance(a, (int, float)) and isinstance(b, (int, float))):
        return False
    return bool(a == b)


def _leaf(value: Any) -> Any:
    """numpy scalars -> Python scalars (exactly: float64 -> float, intN -> int, bool_ -> bool)."""
    if isinstance(value, np.generic):
        return value.item()
    return value


def message_fields(msg: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(path, value)`` of every leaf field of a rosbags message, depth first, in definition order.

    Sequences (numpy arrays or lists) give one entry per element, ``name[i]``, after a
    ``name.length`` entry (so sequences of different lengths differ there first).
    """
    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        for field in dataclasses.fields(msg):
            if field.name.startswith("__") or field.name.isupper():
                continue  # rosbags' __msgtype__ tag and the constants (ROS 2: constants upper case, fields lower)
            path = f"{prefix}.{field.name}" if prefix else field.name
            yield from message_fields(getattr(msg, field.name), path)
        return
    if isinstance(msg, (list, tuple, np.ndarray)):
        yield f"{prefix}.length", len(msg)
        for index, item in enumerate(msg):
            yield from message_fields(item, f"{prefix}[{index}]")
        return
    yield prefix, _leaf(msg)


@dataclass(frozen=True)
class Difference:
    """The first field where a replayed message differs from the recorded one.

    Attributes:
        field: dotted path of the field, prefixed by the topic suffix, e.g. ``goal.position.x``.
        recorded: the recorded value (:data:`MISSING_MESSAGE` when the bag has no such message).
        replayed: the replayed value (:data:`MISSING_MESSAGE` when the replay produced none).
    """

    field: str
    recorded: Any
    replayed: Any


def first_difference(recorded: Any | None, replayed: Any | None, *, prefix: str = "") -> Difference | None:
    """The first differing field of two messages of the same type, or None when they are identical.

    A missing message (None) on one side is a difference in the whole message (``field`` = ``prefix``).
    """
    if recorded is None and replayed is None:
        return None
    if recorded is None or replayed is None:
        return Difference(
            prefix or "message",
            MISSING_MESSAGE if recorded is None else "<message>",
            MISSING_MESSAGE if replayed is None else "<message>",
        )
    ours, theirs = list(message_fields(recorded, prefix)), list(message_fields(replayed, prefix))
    for (path, a), (other_path, b) in zip(ours, theirs, strict=False):
        if path != other_path:
            return Difference(f"{path} / {other_path}", a, b)  # different shapes: report where they part
        if not values_equal(a, b):
            return Difference(path, a, b)
    if len(ours) != len(theirs):
        longer = ours if len(ours) > len(theirs) else theirs
        path = longer[min(len(ours), len(theirs))][0]
        return Difference(path, MISSING_MESSAGE if len(ours) < len(theirs) else "<value>",
                          MISSING_MESSAGE if len(theirs) < len(ours) else "<value>")
    return None


def format_value(value: Any) -> str:
    """A value for the one-line report: floats with every digit (``repr``), strings quoted."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str) and value not in (MISSING_MESSAGE, "<message>", "<value>"):
        return repr(value)
    return str(value)
