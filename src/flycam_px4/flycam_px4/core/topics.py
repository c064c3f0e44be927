"""Names of a PX4 run: PX4's per-vehicle topics and the bridges' names in the ready handshake (pure).

PX4's uXRCE-DDS client publishes ``/fmu/out/*`` and subscribes ``/fmu/in/*``, under ``/px4_<n>`` for
SITL instance n > 0 (instance 0 has no namespace; a real vehicle's namespace is its ``UXRCE_DDS_NS``).
A message whose definition has a version above 0 carries it in the topic name
(``/fmu/out/vehicle_status_v2``): :func:`find_topic` picks the name the graph actually has, so a PX4
release that bumps a version needs no change here.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

__all__ = ["BRIDGE_NODE", "DEFAULT_PX4_NAMESPACE", "bridge_ready_name", "find_topic", "px4_namespace"]

BRIDGE_NODE = "px4_bridge"
"""The bridge node's name (in its drone's namespace ``/fc<i>``)."""
DEFAULT_PX4_NAMESPACE = "/px4_{i}"
"""Drone i flies PX4 SITL instance i (``px4 -i i``), whose topics are under ``/px4_<i>``."""

_NAMESPACE_RE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")


def bridge_ready_name(agent_id: int) -> str:
    """The bridge's name in the ready handshake (``StepAck.node`` on /flycam/ready): ``fc<i>/px4_bridge``,
    sent once its vehicle hovers at the take-off point."""
    return f"fc{int(agent_id)}/{BRIDGE_NODE}"


def px4_namespace(pattern: str, agent_id: int) -> str:
    """The PX4 namespace of drone ``agent_id`` from a pattern such as ``/px4_{i}`` (``""``: no namespace).

    Raises ``ValueError`` (one line) when the result is not a ROS namespace.
    """
    try:
        text = pattern.format(i=agent_id).rstrip("/")
    except (KeyError, IndexError, ValueError) as err:
        raise ValueError(f"px4_namespace {pattern!r}: only {{i}} (the drone id) may be substituted") from err
    if text and not _NAMESPACE_RE.fullmatch(text):
        raise ValueError(f"px4_namespace {pattern!r} gives {text!r} for drone {agent_id}, not a ROS namespace "
                         f"(e.g. /px4_{{i}})")
    return text


def find_topic(names: Iterable[str], namespace: str, base: str) -> str | None:
    """The topic ``{namespace}/fmu/{base}`` as the graph has it: the unversioned name, or the highest
    ``_v<N>`` version of it; None when there is none yet."""
    pattern = re.compile(re.escape(f"{namespace}/fmu/{base}") + r"(?:_v(\d+))?")
    best: tuple[int, str] | None = None
    for name in names:
        match = pattern.fullmatch(name)
        if match:
            version = int(match.group(1) or 0)
            if best is None or version > best[0]:
                best = (version, name)
    return None if best is None else best[1]
