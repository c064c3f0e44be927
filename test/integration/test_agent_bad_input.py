"""A running agent rejects bad messages with one logged line each and keeps working.

The test plays the world and two neighbours for agent fc1 (N = 3): it sends a wrong-encoding
image, a wrong-size image, NaN odometry, bytes that are not an Odometry (the agent decodes raw
CDR), NaN and forged velocity shares, a message from the future, neighbour readings naming a
non-neighbour, then one good step, and checks that
(1) each bad input is named in the agent's log, (2) there is no traceback, (3) the good step
still gives a predicted velocity of step 0.
"""

from __future__ import annotations

import math
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TransformStamped, Vector3  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from flycam_agent.common.geometry import look_at_optical, matrix_to_quat  # noqa: E402
from flycam_agent.common.scenario import load_scenario, scenario_to_yaml  # noqa: E402
from flycam_agent.ros import ros_io  # noqa: E402
from flycam_msgs.msg import NeighbourReadings, VelocityShare  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT_S = 30.0


def _image(encoding: str = "rgb8", size: int = 100, step: int = 0) -> Image:
    msg = Image(height=size, width=size, encoding=encoding, step=3 * size)
    msg.header.stamp = ros_io.stamp_of_step(step, 0.04)
    pixels = np.full((size, size, 3), 90, dtype=np.uint8)
    pixels[45:55, 45:55] = (255, 0, 0)
    msg.data = pixels.tobytes()
    return msg


def _odom(step: int, x: float = 0.0) -> Odometry:
    msg = Odometry()
    msg.header.stamp = ros_io.stamp_of_step(step, 0.04)
    msg.pose.pose.position.x = x
    msg.pose.pose.orientation.w = 1.0
    return msg


def _share(agent_id: int, step: int, value: float, kind: int = VelocityShare.PREDICTED) -> VelocityShare:
    msg = VelocityShare(agent_id=agent_id, step=step, kind=kind, velocity=Vector3(x=value, y=0.0, z=0.0))
    msg.header.stamp = ros_io.stamp_of_step(step, 0.04)
    return msg


def test_agent_rejects_bad_messages_and_keeps_working(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    params = tmp_path / "scenario.yaml"
    params.write_text(scenario_to_yaml(load_scenario("lt", overrides={"n_cameras": 3})))
    log = tmp_path / "fc1.log"
    with log.open("w") as handle:
        agent = subprocess.Popen(
            [sys.executable, "-m", "flycam_agent.ros.node", "--ros-args", "--params-file", str(params),
             "-r", "__ns:=/fc1"], env=ros_env, stdout=handle, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("bad_input_probe")
    try:
        qos = ros_io.STREAM_QOS
        pub_image = node.create_publisher(Image, "/fc1/camera/image_raw", qos)
        pub_odom = node.create_publisher(Odometry, "/fc1/odom", qos)
        pub_neigh = node.create_publisher(NeighbourReadings, "/fc1/neighbours", qos)
        pub_mount = node.create_publisher(TransformStamped, "/fc1/camera/mounting", ros_io.LATCHED_QOS)
        pub_share3 = node.create_publisher(VelocityShare, "/fc3/velocity/predicted", qos)
        pub_share2 = node.create_publisher(VelocityShare, "/fc2/velocity/predicted", qos)
        got: list[VelocityShare] = []
        node.create_subscription(VelocityShare, "/fc1/velocity/predicted", got.append, qos)
        deadline = time.monotonic() + TIMEOUT_S
        publishers = (pub_image, pub_odom, pub_neigh, pub_share2, pub_share3)
        while any(p.get_subscription_count() < 1 for p in publishers) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert all(p.get_subscription_count() >= 1 for p in publishers), "agent did not subscribe"
        mounting = TransformStamped()
        q = matrix_to_quat(look_at_optical(np.zeros(3), np.array([1.0, 0.0, -1.0])))
        mounting.transform.rotation.x, mounting.transform.rotation.y, mounting.transform.rotation.z, \
            mounting.transform.rotation.w = (float(c) for c in q)
        pub_mount.publish(mounting)
        # the bad inputs
        pub_image.publish(_image(encoding="bgr8"))
        pub_image.publish(_image(size=64))
        bad_odom = _odom(0)
        bad_odom.pose.pose.position.y = math.nan
        pub_odom.publish(bad_odom)
        pub_odom.publish(serialize_message(_odom(0))[:-8])  # bytes that are not a whole Odometry (raw CDR)
        pub_share3.publish(_share(3, 0, math.inf))
        pub_share3.publish(_share(2, 0, 1.0))  # drone 2 on drone 3's topic
        pub_share2.publish(_share(2, 50, 1.0))  # far ahead
        pub_neigh.publish(NeighbourReadings(agent_id=1, step=0, neighbour_ids=[3, 7],
                                            relative_positions=[Vector3(x=1.0), Vector3(x=2.0)]))
        # one good step
        pub_image.publish(_image())
        pub_odom.publish(_odom(0))
        pub_neigh.publish(NeighbourReadings(agent_id=1, step=0, neighbour_ids=[3, 2],
                                            relative_positions=[Vector3(x=-5.0), Vector3(y=5.0)]))
        while not got and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert got, "the agent published no predicted velocity after the good step"
        assert got[0].agent_id == 1 and got[0].step == 0 and math.isfinite(got[0].velocity.x)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        agent.send_signal(2)
        try:
            agent.wait(timeout=15)
        except subprocess.TimeoutExpired:
            agent.kill()
            agent.wait()
    text = log.read_text()
    expected = [
        "image encoding 'bgr8' is not supported",
        "image is 64x64 px, expected 100x100",
        "odometry position holds a non-finite value",
        "rejected odometry: Odometry: truncated at byte",
        "holds a non-finite value (inf",
        "sent on drone 3's topic by drone 2",
        "step 50 is from the future",
        "drone 7 is not a neighbour of drone 1",
    ]
    for line in expected:
        assert line in text, f"{line!r} not in the agent log:\n{text}"
    assert "Traceback" not in text
    assert agent.returncode == 0, text


@pytest.mark.parametrize(
    ("namespace", "message"),
    [("/fc9", "agent id 9 is outside 1..n_cameras=6"), ("/drone", "is not /fc<i> with i >= 1")],
)
def test_agent_with_a_bad_identity_exits_2(tmp_path: pathlib.Path, ros_env: dict[str, str], namespace: str,
                                           message: str) -> None:
    params = tmp_path / "scenario.yaml"
    params.write_text(scenario_to_yaml(load_scenario("lt")))
    result = subprocess.run(
        [sys.executable, "-m", "flycam_agent.ros.node", "--ros-args", "--params-file", str(params), "-r",
         f"__ns:={namespace}"], env=ros_env, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
