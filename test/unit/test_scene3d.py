"""flycam_tools.scene3d and footprints: the markers and transforms the recorder writes for Foxglove/RViz."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from bagfixtures import ALTITUDE_M, border_case_ground_truth, random_run

from flycam_tools.bag import flycam_typestore
from flycam_tools.footprints import GROUND_Z_M, footprint, ground_hit, ground_hits
from flycam_tools.scene3d import (
    CUBE,
    DELETE,
    LINE_LIST,
    LINE_STRIP,
    MARKER_TYPE,
    TF_TYPE,
    scene_markers,
    tf_message,
    transform,
)


@pytest.fixture(scope="module")
def typestore() -> Any:
    return flycam_typestore()


def _xyz(point: Any) -> tuple[float, float, float]:
    return (point.x, point.y, point.z)


def _by_ns(array: Any) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for marker in array.markers:
        out.setdefault(marker.ns, []).append(marker)
    return out


def test_markers_of_a_step(typestore: Any) -> None:
    gt = border_case_ground_truth()
    array = scene_markers(typestore, gt, 0, target_size=0.5)
    markers = _by_ns(array)
    (target,) = markers["target"]
    assert target.type == CUBE and _xyz(target.pose.position) == (0.0, 0.0, 0.0)
    assert _xyz(target.scale) == (0.5, 0.5, 0.5)
    assert [_xyz(m.pose.position) for m in markers["drones"]] == [tuple(p) for p in gt.drone_position[0]]
    assert [m.text for m in markers["labels"]] == ["fc1", "fc2", "fc3", "fc4"]
    for col, marker in enumerate(markers["footprints"]):  # every camera looks straight down at step 0
        assert marker.type == LINE_STRIP
        expected = footprint(gt.drone_position[0, col], gt.camera_rotation[0, col], gt.focal_px, gt.width, gt.height)
        points = np.array([_xyz(p) for p in marker.points])
        np.testing.assert_array_equal(points[:, :2], expected)
        assert np.all(points[:, 2] > GROUND_Z_M) and np.all(points[:, 2] < GROUND_Z_M + 0.05)
        # 2 m above the ground, focal 100 px, 100 px image: the footprint is 2 m x 2 m around the drone
        np.testing.assert_allclose(points[:, 0].max() - points[:, 0].min(), 2.0 * ALTITUDE_M / 2.0, atol=1e-12)
    (rays,) = markers["view_rays"]
    assert rays.type == LINE_LIST and len(rays.points) == 2 * 4
    ends = np.array([_xyz(p) for p in rays.points[1::2]])
    np.testing.assert_allclose(ends[:, :2], gt.drone_position[0, :, :2], atol=1e-12)  # straight down
    (ring,) = markers["formation"]
    ring_points = [_xyz(p) for p in ring.points]
    assert ring_points[0] == ring_points[-1] and ring_points[:-1] == [tuple(p) for p in gt.drone_position[0]]
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in array.markers}
    assert stamps == {(0, 0)} and {m.header.frame_id for m in array.markers} == {"world"}


def test_a_camera_that_sees_no_ground_has_its_footprint_deleted(typestore: Any) -> None:
    gt = border_case_ground_truth()  # step 1: camera 3 looks straight up
    footprints = _by_ns(scene_markers(typestore, gt, 1, target_size=1.0))["footprints"]
    assert [m.id for m in footprints] == [0, 1, 2, 3]
    assert [m.action for m in footprints] == [0, 0, DELETE, 0]
    stamp = footprints[0].header.stamp
    assert (stamp.sec, stamp.nanosec) == (0, 40_000_000)


def test_messages_serialize_with_the_standard_definitions(typestore: Any) -> None:
    gt, _det = random_run(3)
    markers = scene_markers(typestore, gt, 2, target_size=1.0)
    data = typestore.serialize_cdr(markers, MARKER_TYPE)
    back = typestore.deserialize_cdr(data, MARKER_TYPE)
    assert [m.ns for m in back.markers] == [m.ns for m in markers.markers]
    drones = [m for m in back.markers if m.ns == "drones"]
    np.testing.assert_array_equal([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                                    m.pose.orientation.w] for m in drones], gt.drone_orientation[2])
    tf = tf_message(typestore, [transform(typestore, "world", "fc1/odom", 123, (1.0, 2.0, 3.0))])
    back_tf = typestore.deserialize_cdr(typestore.serialize_cdr(tf, TF_TYPE), TF_TYPE)
    (t,) = back_tf.transforms
    assert (t.header.frame_id, t.child_frame_id, t.header.stamp.nanosec) == ("world", "fc1/odom", 123)
    assert _xyz(t.transform.translation) == (1.0, 2.0, 3.0) and t.transform.rotation.w == 1.0


def test_vectorised_ground_hits_are_the_single_ray_ones_exactly() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        position = rng.normal(size=3) * 5.0
        position[2] = abs(position[2]) + 0.5
        directions = rng.normal(size=(6, 3))
        directions[0, :2] = 0.0  # vertical rays
        directions[1, 2] = 0.0  # horizontal
        single = np.array([ground_hit(position, d) for d in directions])
        np.testing.assert_array_equal(ground_hits(position, directions), single)


def test_the_cdr_encoders_give_the_standard_serialisation_byte_for_byte(typestore: Any) -> None:
    """The bag and the live view write the scene with flycam_agent.ros.cdr; rosbags' serialiser of the standard
    definitions is the reference."""
    from flycam_agent.ros import cdr
    from flycam_tools.scene3d import WORLD_FRAME, scene_marker_fields

    cases = [(border_case_ground_truth(), 0.5)] + [(random_run(seed, n_steps=4, n_agents=3 + seed)[0], 0.7)
                                                   for seed in range(5)]
    for gt, size in cases:
        for row in range(gt.n_steps):
            stamp = round(float(gt.time[row]) * 1e9)
            fast = cdr.encode_marker_array(stamp, WORLD_FRAME, scene_marker_fields(gt, row, target_size=size))
            reference = bytes(typestore.serialize_cdr(scene_markers(typestore, gt, row, target_size=size), MARKER_TYPE))
            assert fast == reference, (row, len(fast), len(reference))
    rng = np.random.default_rng(3)
    fields = [cdr.TransformFields(int(rng.integers(0, 10**12)), f"fc{i}/odom", f"fc{i}/base_link",
                                  tuple(rng.normal(size=3)), tuple(rng.normal(size=4))) for i in range(5)]
    objects = [transform(typestore, f.frame_id, f.child_frame_id, f.stamp_ns, f.translation, f.rotation)
               for f in fields]
    assert cdr.encode_tf_message(fields) == bytes(typestore.serialize_cdr(tf_message(typestore, objects), TF_TYPE))
    assert cdr.encode_tf_message([]) == bytes(typestore.serialize_cdr(tf_message(typestore, []), TF_TYPE))
