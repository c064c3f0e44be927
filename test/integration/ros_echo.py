"""Tiny talker/listener for the environment test: `ros_echo.py talk TEXT` / `ros_echo.py listen`.

The talker publishes one StepAck carrying TEXT (transient-local, so a late listener still gets it)
and exits 0 once the listener has answered on a reply topic (1 after 30 s without an answer).
The listener prints `<TEXT> <step> <ROS_DOMAIN_ID> <SHM>` for the first message (SHM: how many Fast DDS
shared-memory ports, /dev/shm/fastrtps_port*, this process maps: the transport its data came through),
answers, and exits 0 once the talker has gone (1 on timeout).
"""

from __future__ import annotations

import os
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from flycam_msgs.msg import StepAck

TOPIC = "/flycam/echo_test"
REPLY_TOPIC = "/flycam/echo_test_reply"
QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TIMEOUT_S = 30.0


def talk(text: str) -> int:
    node = rclpy.create_node("echo_talker")
    pub = node.create_publisher(StepAck, TOPIC, QOS)
    msg = StepAck()
    msg.node = text
    msg.step = 7
    replies: list[StepAck] = []
    node.create_subscription(StepAck, REPLY_TOPIC, replies.append, QOS)
    pub.publish(msg)
    deadline = time.monotonic() + TIMEOUT_S
    while not replies and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return 0 if replies else 1


def listen() -> int:
    node = rclpy.create_node("echo_listener")
    got: list[StepAck] = []
    node.create_subscription(StepAck, TOPIC, got.append, QOS)
    deadline = time.monotonic() + TIMEOUT_S
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not got:
        return 1
    with open("/proc/self/maps") as maps:
        shm_ports = {line.split()[-1] for line in maps if "/dev/shm/fastrtps_port" in line}
    print(got[0].node, got[0].step, os.environ.get("ROS_DOMAIN_ID"), len(shm_ports), flush=True)
    reply = node.create_publisher(StepAck, REPLY_TOPIC, QOS)
    reply.publish(got[0])
    # stay until the talker has read the reply and left (its subscription disappears)
    while reply.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    while reply.get_subscription_count() > 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return 0


def main() -> int:
    rclpy.init()
    try:
        return talk(sys.argv[2]) if sys.argv[1] == "talk" else listen()
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
