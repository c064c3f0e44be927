"""Every flycam_msgs type serialises to the same CDR bytes in rclpy and in rosbags.

The rosbags typestore is registered from the package's .msg files (flycam_tools.bag); the
rclpy classes come from the rosidl build. Each message is filled with distinct values in
every field (arrays of 2 elements) and serialised both ways. The bytes must agree except in
alignment padding: Fast CDR (rclpy) leaves padding bytes uninitialised, rosbags writes zeros
(measured: e.g. b"ab\x00d" against b"ab\x00\x00" after a string). So the test requires
equal length, equal bytes wherever rosbags does not pad, zeros in rosbags' padding, and that
rosbags re-serialises rclpy's bytes to exactly its own; each side must also read the other's
bytes back to the same values.
"""

from __future__ import annotations

import importlib
import json
import math
import pathlib
from typing import Any

import numpy as np
import pytest

rclpy_serialization = pytest.importorskip("rclpy.serialization")

from flycam_tools.bag import flycam_typestore  # noqa: E402

MSG_DIR = pathlib.Path(__file__).resolve().parents[2] / "src" / "flycam_msgs" / "msg"
INSTALL_SHARE = pathlib.Path(__file__).resolve().parents[2] / "install" / "share" / "flycam_msgs"
MSG_NAMES = sorted(path.stem for path in MSG_DIR.glob("*.msg"))


class _Counter:
    def __init__(self) -> None:
        self.value = 0

    def next(self) -> int:
        self.value += 1
        return self.value


def _fill(msg: Any, counter: _Counter) -> Any:
    """Give every field of an rclpy message a distinct value (recursively)."""
    for field, type_name in msg.get_fields_and_field_types().items():
        n = counter.next()
        if type_name.startswith("sequence<") or "[" in type_name:
            inner = type_name.removeprefix("sequence<").split(">")[0].split("[")[0]
            fixed = "[" in type_name and not type_name.endswith("[]")
            length = int(type_name.split("[")[1].rstrip("]")) if fixed else 2
            values = [_scalar_or_msg(msg, field, inner, counter) for _ in range(length)]
            setattr(msg, field, values)
        else:
            setattr(msg, field, _scalar_or_msg(msg, field, type_name, counter, n))
    return msg


def _scalar_or_msg(msg: Any, field: str, type_name: str, counter: _Counter, n: int | None = None) -> Any:
    n = counter.next() if n is None else n
    if type_name == "boolean":
        return n % 2 == 1
    if type_name in ("double", "float"):
        return n + 0.25
    if type_name.startswith(("int", "uint")) or type_name in ("octet", "char"):
        return n % 200
    if type_name == "string":
        return f"s{n}"
    package, name = type_name.split("/")
    cls = getattr(importlib.import_module(f"{package}.msg"), name)
    return _fill(cls(), counter)


def _to_rosbags(value: Any, typestore: Any) -> Any:
    """Convert an rclpy message into the typestore's dataclass of the same type."""
    if not hasattr(value, "get_fields_and_field_types"):
        return value
    module = type(value).__module__.split(".")[0]
    rosbags_type = typestore.types[f"{module}/msg/{type(value).__name__}"]
    kwargs: dict[str, Any] = {}
    for field, type_name in value.get_fields_and_field_types().items():
        item = getattr(value, field)
        if "sequence<" in type_name or "[" in type_name:
            inner = type_name.removeprefix("sequence<").split(">")[0].split("[")[0]
            if "/" in inner:
                kwargs[field] = [_to_rosbags(element, typestore) for element in item]
            else:
                dtype = {"double": np.float64, "float": np.float32, "uint32": np.uint32, "int32": np.int32,
                         "uint8": np.uint8, "octet": np.uint8, "int8": np.int8, "uint16": np.uint16,
                         "int16": np.int16, "uint64": np.uint64, "int64": np.int64}.get(inner)
                kwargs[field] = np.array(list(item), dtype=dtype) if dtype is not None else list(item)
        else:
            kwargs[field] = _to_rosbags(item, typestore)
    return rosbags_type(**kwargs)


def _assert_equal(ours: Any, theirs: Any) -> None:
    if hasattr(ours, "get_fields_and_field_types"):
        for field in ours.get_fields_and_field_types():
            _assert_equal(getattr(ours, field), getattr(theirs, field))
    elif isinstance(ours, float):
        assert math.isclose(ours, float(theirs))
    elif isinstance(ours, (list, tuple, np.ndarray)) or hasattr(ours, "typecode"):
        assert len(ours) == len(theirs)
        for a, b in zip(ours, theirs, strict=True):
            _assert_equal(a, b)
    else:
        assert ours == theirs


def test_every_msg_file_is_covered() -> None:
    assert MSG_NAMES == ["Detection", "Goal", "NeighbourReadings", "StepAck", "VelocityShare", "WorldState"]


@pytest.mark.parametrize("name", MSG_NAMES)
def test_rclpy_and_rosbags_bytes_agree(name: str) -> None:
    typestore = flycam_typestore()
    cls = getattr(importlib.import_module("flycam_msgs.msg"), name)
    msg = _fill(cls(), _Counter())
    ours = bytes(rclpy_serialization.serialize_message(msg))
    theirs_msg = _to_rosbags(msg, typestore)
    theirs = bytes(typestore.serialize_cdr(theirs_msg, f"flycam_msgs/msg/{name}"))
    assert len(ours) == len(theirs)
    differing = [i for i, (a, b) in enumerate(zip(ours, theirs, strict=True)) if a != b]
    assert all(theirs[i] == 0 for i in differing), "a difference outside alignment padding"
    # every difference lies in padding: the aligned position after it starts a field in both encodings
    assert all((i - 4) % 8 != 0 for i in differing)
    canonical = bytes(typestore.serialize_cdr(typestore.deserialize_cdr(ours, f"flycam_msgs/msg/{name}"),
                                              f"flycam_msgs/msg/{name}"))
    assert canonical == theirs
    # each side reads the other's bytes back
    back_in_rclpy = rclpy_serialization.deserialize_message(theirs, cls)
    assert back_in_rclpy == msg
    back_in_rosbags = typestore.deserialize_cdr(ours, f"flycam_msgs/msg/{name}")
    _assert_equal(msg, back_in_rosbags)


@pytest.mark.parametrize("name", MSG_NAMES)
def test_type_hashes_agree(name: str) -> None:
    """The RIHS01 type hash rosbags computes equals the one rosidl wrote at build time."""
    typestore = flycam_typestore()
    built = INSTALL_SHARE / "msg" / f"{name}.json"
    assert built.is_file(), f"{built} missing: run launch_scripts/setup.sh"
    hashes = {entry["type_name"]: entry["hash_string"] for entry in json.loads(built.read_text())["type_hashes"]}
    assert typestore.hash_rihs01(f"flycam_msgs/msg/{name}") == hashes[f"flycam_msgs/msg/{name}"]
