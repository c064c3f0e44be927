"""The ROS edge shared by every flycam node: topic names, QoS, parameters, message conversions.

Everything that touches rclpy or message types and is needed by more than one node lives here,
so that nodes stay thin adapters over the pure cores. See docs/INTERFACES.md for the contract.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flycam_agent.common.contract import (  # the names every node uses, from the contract
    CAMERA_INFO,
    CONSENSUS,
    DETECTION,
    GOAL,
    GROUND_TRUTH_TOPIC,
    IMAGE,
    MOUNTING,
    NEIGHBOURS,
    NS_PER_S,
    ODOM,
    PREDICTED,
    PROJECTION,
    READY_TOPIC,
    STEP_ACK_TOPIC,
    agent_id_from_namespace,
    drone_namespace,
    drone_topic,
    ns_of_step,
)
from flycam_agent.common.geometry import FloatArray
from flycam_agent.common.scenario import FIELD_TYPES, Scenario, ScenarioError, from_mapping

__all__ = [
    "CAMERA_INFO",
    "CAMERA_INFO_QOS",
    "CONSENSUS",
    "DETECTION",
    "GOAL",
    "GROUND_TRUTH_TOPIC",
    "IMAGE",
    "LATCHED_QOS",
    "MOUNTING",
    "NEIGHBOURS",
    "ODOM",
    "PREDICTED",
    "PROJECTION",
    "READY_TOPIC",
    "RECORDER_QOS",
    "STEP_ACK_TOPIC",
    "STREAM_QOS",
    "InputError",
    "agent_id_from_namespace",
    "declare_scenario",
    "drone_namespace",
    "drone_topic",
    "finite_values",
    "log",
    "spin",
    "stamp_of_step",
    "wall_timer",
]

STREAM_QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
"""Every per-step topic between world and agents."""

RECORDER_QOS = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
"""The recorder's subscriptions: deep enough never to be the one that drops (lockstep waits for it)."""

LATCHED_QOS = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
"""Facts a late joiner needs: the camera mounting (rigid: once; stabilised: per step), the ready handshake."""

CAMERA_INFO_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
"""``camera/camera_info``: latched, published once and again only when the intrinsics change (the latest counts)."""


class InputError(ValueError):
    """A received message is unusable (NaN, wrong encoding, wrong sender or step); one line."""


def _ros_type(python_type: type) -> int:
    return {
        int: ParameterType.PARAMETER_INTEGER,
        float: ParameterType.PARAMETER_DOUBLE,
        str: ParameterType.PARAMETER_STRING,
        bool: ParameterType.PARAMETER_BOOL,
    }[python_type]


def declare_scenario(node: Node) -> Scenario:
    """Declare every :class:`Scenario` field as a typed parameter with its default and read them.

    The values come from the scenario params file (``--params-file``, shared under ``/**``).
    Raises :class:`ScenarioError` with one line on a bad value.
    """

    values: dict[str, Any] = {}
    defaults = Scenario()
    for field in dataclasses.fields(Scenario):
        python_type = FIELD_TYPES[field.name]
        descriptor = ParameterDescriptor(
            name=field.name, type=_ros_type(python_type), description=f"scenario value {field.name} (see Scenario)",
            dynamic_typing=python_type is float,  # YAML writes 15 for 15.0
        )
        try:
            param = node.declare_parameter(field.name, getattr(defaults, field.name), descriptor)
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            raise ScenarioError(f"scenario value {field.name}: {err}".splitlines()[0]) from err
        values[field.name] = param.value
    return from_mapping(values, source=f"parameters of {node.get_fully_qualified_name()}")


def stamp_of_step(step: int, control_period: float) -> Time:
    """Sim time of step k: exactly ``k * dk`` in integer nanoseconds (:func:`contract.ns_of_step`)."""
    nanoseconds = ns_of_step(step, control_period)
    return Time(sec=nanoseconds // NS_PER_S, nanosec=nanoseconds % NS_PER_S)


def log(node: Node, level: str, message: str) -> None:
    """Log one line through the node's ROS logger at ``level`` ("error", "warning" or anything else: info).

    One call site per severity: rclpy refuses a call site whose severity changes between calls.
    """
    logger = node.get_logger()
    if level == "error":
        logger.error(message)
    elif level == "warning":
        logger.warning(message)
    else:
        logger.info(message)


def finite_values(values: Sequence[float], what: str) -> FloatArray:
    """float64 numpy array of ``values`` (e.g. a vector decoded by :mod:`flycam_agent.ros.cdr`);
    :class:`InputError` on NaN or inf."""
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{what} holds a non-finite value {tuple(float(v) for v in values)}")
    return np.array(values, dtype=float)


SPIN_POLL_S = 0.2


def wall_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Any:
    """A timer on the steady wall clock. Node timers follow /clock under use_sim_time, and /clock does
    not tick before the world starts: handshakes and timeouts must not wait on it."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def spin(*nodes: Node, until: Callable[[], bool] | None = None) -> None:
    """Spin ``nodes`` with the EventsExecutor (the fastest here) until the context shuts down
    (or ``until()`` is true, checked after every event).

    ``EventsExecutor.spin()`` of these wheels busy-loops forever after SIGINT/SIGTERM (measured),
    so it is driven by ``spin_once`` with a timeout: a signal then ends the loop within 0.2 s and
    raises KeyboardInterrupt or ExternalShutdownException in the caller as usual.
    """
    executor = EventsExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not (until is not None and until()):
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    finally:
        executor.shutdown()
