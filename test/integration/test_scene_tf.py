"""The 3D scene in a recorded bag: chaining the recorded transforms world -> fc<i>/odom ->
fc<i>/base_link -> fc<i>/camera_optical gives every camera's world pose of the ground truth.

For each camera mount (locked and follow: the mount report comes every step and goes to /tf;
rigid: once, latched, to /tf_static) a short distributed run is recorded; then for every step k
and drone i the transforms valid at t_k are looked up in the bag by frame names alone (as a TF
listener would) and composed. The camera position must be the drone position of
/flycam/ground_truth (the camera centre) within 1e-9 m, and the rotation its camera_orientations
quaternion within 1e-12 per matrix entry. Also: one /tf and one /flycam/markers per step, the
markers at the ground-truth target.
"""

from __future__ import annotations

import collections
import pathlib
from typing import Any

import numpy as np
import pytest

from flycam_agent.common.geometry import quat_to_matrix
from flycam_tools.bag import iter_messages

from .runs import run_formation

pytestmark = [pytest.mark.ros]

N = 4
STEPS = 20
POSITION_TOL_M = 1e-9
ROTATION_TOL = 1e-12
Pose = tuple[np.ndarray, np.ndarray]  # translation (3,), rotation matrix (3, 3): child pose in the parent frame


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _pose(t: Any) -> Pose:
    tr, q = t.transform.translation, t.transform.rotation
    return np.array([tr.x, tr.y, tr.z]), quat_to_matrix((q.x, q.y, q.z, q.w))


def _compose(a: Pose, b: Pose) -> Pose:
    return a[0] + a[1] @ b[0], a[1] @ b[1]


@pytest.mark.parametrize("mount", ["locked", "follow", "rigid"])
def test_chained_transforms_give_the_ground_truth_camera_poses(tmp_path: pathlib.Path, ros_env: dict[str, str],
                                                               mount: str) -> None:
    out = tmp_path / "run"
    run_formation(out, ["--camera", "projection", "--n", str(N), "--mount", mount, "--set", f"steps={STEPS}"],
                  env=ros_env)
    static: dict[tuple[str, str], Pose] = {}
    dynamic: dict[tuple[str, str, int], Pose] = {}
    truth: dict[int, Any] = {}
    per_step: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    targets: dict[int, tuple[float, float, float]] = {}
    for topic, _type, record_ns, msg in iter_messages(out / "bag", topics=["/tf", "/tf_static", "/flycam/markers",
                                                                           "/flycam/ground_truth"]):
        if topic == "/flycam/ground_truth":
            truth[_ns(msg.header.stamp)] = msg
        elif topic == "/flycam/markers":
            per_step[topic][record_ns] += 1
            (target,) = [m for m in msg.markers if m.ns == "target"]
            p = target.pose.position
            targets[record_ns] = (p.x, p.y, p.z)
        else:
            per_step[topic][record_ns] += 1
            for t in msg.transforms:
                key = (t.header.frame_id, t.child_frame_id)
                if topic == "/tf_static":
                    static[key] = _pose(t)
                else:
                    dynamic[(*key, _ns(t.header.stamp))] = _pose(t)

    def lookup(parent: str, child: str, stamp: int) -> Pose:
        found = static.get((parent, child)) or dynamic.get((parent, child, stamp))
        assert found is not None, f"no transform {parent} -> {child} at {stamp} ns"
        return found

    assert len(truth) == STEPS
    assert set(per_step["/tf"].values()) == {1} and len(per_step["/tf"]) == STEPS
    assert set(per_step["/flycam/markers"].values()) == {1} and len(per_step["/flycam/markers"]) == STEPS
    stabilised = mount != "rigid"
    assert (("fc1/base_link", "fc1/camera_optical") in static) is not stabilised  # where the mount report went
    worst_position = worst_rotation = 0.0
    for stamp, msg in truth.items():
        p = msg.target_position
        assert targets[stamp] == (p.x, p.y, p.z)
        target_frame = lookup("world", "target", stamp)
        assert tuple(target_frame[0]) == (p.x, p.y, p.z) and np.array_equal(target_frame[1], np.eye(3))
        for col, agent in enumerate(msg.agent_ids):
            chain = _compose(_compose(lookup("world", f"fc{agent}/odom", stamp),
                                      lookup(f"fc{agent}/odom", f"fc{agent}/base_link", stamp)),
                             lookup(f"fc{agent}/base_link", f"fc{agent}/camera_optical", stamp))
            position = msg.drone_poses[col].position
            q = msg.camera_orientations[col]
            worst_position = max(worst_position,
                                 float(np.abs(chain[0] - [position.x, position.y, position.z]).max()))
            worst_rotation = max(worst_rotation, float(np.abs(chain[1] - quat_to_matrix((q.x, q.y, q.z, q.w))).max()))
    assert worst_position <= POSITION_TOL_M, worst_position
    assert worst_rotation <= ROTATION_TOL, worst_rotation
    print(f"{mount}: {STEPS} steps x {N} cameras: largest error {worst_position:.1e} m, rotation {worst_rotation:.1e}")
