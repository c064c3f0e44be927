"""Cameras: rendered red blob vs exact projection, pixel conventions, mounting, determinism."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from flycam_agent.geometry import look_at_optical, pixel_to_centred, rot_z
from flycam_world.core.cameras import (
    CameraModel,
    camera_pose,
    mounting_rotation,
    project_target,
    render_rgb,
)
from flycam_world.core.scene import World, WorldConfig, ground_texture

BLOB_TOLERANCE_PX = 1.5
# local red threshold (the agent's detector is written elsewhere): saturated red, shading allowed
RED_MIN = 80
OTHER_MAX = 40


def red_centroid(image: np.ndarray) -> tuple[float, float, int]:
    """Centroid (u, v) [px, centred] and pixel count of the red pixels."""
    r = image[:, :, 0].astype(int)
    g = image[:, :, 1].astype(int)
    b = image[:, :, 2].astype(int)
    mask = (r >= RED_MIN) & (g <= OTHER_MAX) & (b <= OTHER_MAX)
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return math.nan, math.nan, 0
    uv = pixel_to_centred(cols, rows, image.shape[1], image.shape[0])
    return float(uv[:, 0].mean()), float(uv[:, 1].mean()), int(rows.size)


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    with World(WorldConfig(n_cameras=6, camera_mode="rendered", steps=5)) as w:
        yield w


def test_camera_model_defaults_and_validation() -> None:
    model = CameraModel()
    assert model.focal_px == pytest.approx(50.0 / math.tan(math.pi / 10.0))
    assert model.focal_px == pytest.approx(153.884, abs=1e-3)
    with pytest.raises(ValueError, match="image_size"):
        CameraModel(image_size=0)
    with pytest.raises(ValueError, match="angle of view"):
        CameraModel(angle_of_view=math.pi)
    with pytest.raises(ValueError, match="near"):
        CameraModel(near=5.0, far=1.0)


def test_mounting_points_axis_at_target() -> None:
    rng = np.random.default_rng(2)
    model = CameraModel()
    for _ in range(10):
        body = rot_z(float(rng.uniform(-math.pi, math.pi)))
        eye = rng.uniform(-20, 20, size=3) + np.array([0.0, 0.0, 15.0])
        target = rng.uniform(-3, 3, size=3)
        r_c = mounting_rotation(body, eye, target)
        np.testing.assert_allclose(r_c.T @ r_c, np.eye(3), atol=1e-12)
        _, r_wc = camera_pose(eye, body, r_c)
        proj = project_target(target, eye, r_wc, model)
        assert proj.in_front and proj.in_image
        assert abs(proj.u) < 1e-9 and abs(proj.v) < 1e-9
        # image x axis horizontal (level horizon)
        assert abs(r_wc[2, 0]) < 1e-12


def test_projection_flags() -> None:
    model = CameraModel()
    eye = np.array([0.0, 0.0, 10.0])
    r_wc = look_at_optical(eye, np.array([10.0, 0.0, 10.0]))  # looking along +x, level
    behind = project_target(np.array([-5.0, 0.0, 10.0]), eye, r_wc, model)
    assert not behind.in_front and not behind.in_image and math.isnan(behind.u)
    # exactly on the right border: u = W/2 -> in the image (borders included)
    depth = 10.0
    border = project_target(np.array([depth, -50.0 / model.focal_px * depth, 10.0]), eye, r_wc, model)
    assert border.u == pytest.approx(50.0)
    assert border.in_image
    outside = project_target(np.array([depth, -51.0 / model.focal_px * depth, 10.0]), eye, r_wc, model)
    assert outside.in_front and not outside.in_image


def test_world_images_have_target_centred_at_k0(world: World) -> None:
    obs = world.sense()
    for agent in obs.agents.values():
        assert agent.image is not None
        assert agent.image.shape == (100, 100, 3) and agent.image.dtype == np.uint8
        u, v, count = red_centroid(agent.image)
        assert count > 20
        assert abs(u) <= BLOB_TOLERANCE_PX and abs(v) <= BLOB_TOLERANCE_PX


@pytest.mark.parametrize(
    ("du", "dv"),
    [(0.0, 0.0), (25.0, 0.0), (-30.0, 10.0), (10.0, 30.0), (0.0, -35.0), (38.0, -38.0), (-12.5, 23.7)],
)
def test_rendered_blob_matches_projection(world: World, du: float, dv: float) -> None:
    """Point the camera so the target lands at (du, dv): the red centroid is within 1.5 px of the projection."""
    model = world.camera
    target = world.trajectory.position[0]
    eye = np.array([14.0, 3.0, 10.0])
    base = look_at_optical(eye, target)
    # rotate the optical axis away from the target so that it projects at about (du, dv)
    f = model.focal_px
    aim = base @ np.array([-du / f, -dv / f, 1.0])
    r_wc = look_at_optical(eye, eye + aim)
    proj = project_target(target, eye, r_wc, model)
    assert proj.in_image
    image = render_rgb(world.client_id, eye, r_wc, model)
    u, v, count = red_centroid(image)
    assert count > 20
    assert abs(u - proj.u) <= BLOB_TOLERANCE_PX, (u, proj.u)
    assert abs(v - proj.v) <= BLOB_TOLERANCE_PX, (v, proj.v)


def test_pixel_conventions_row0_top_col0_left(world: World) -> None:
    """Target right of and below the optical axis shows at the right/bottom of the image array."""
    model = world.camera
    target = world.trajectory.position[0]
    eye = np.array([0.0, -15.0, 10.0])
    base = look_at_optical(eye, target)
    aim = base @ np.array([-30.0 / model.focal_px, -30.0 / model.focal_px, 1.0])
    r_wc = look_at_optical(eye, eye + aim)
    proj = project_target(target, eye, r_wc, model)
    assert proj.u > 20 and proj.v > 20
    image = render_rgb(world.client_id, eye, r_wc, model)
    _, _, count = red_centroid(image)
    rows, cols = np.nonzero((image[:, :, 0] >= RED_MIN) & (image[:, :, 1] <= OTHER_MAX))
    assert count > 0
    assert rows.min() > 60 and cols.min() > 60  # bottom-right quadrant of the array


def test_target_out_of_view_gives_no_red(world: World) -> None:
    target = world.trajectory.position[0]
    eye = np.array([15.0, 0.0, 10.0])
    r_wc = look_at_optical(eye, target + np.array([0.0, 15.0, 0.0]))
    proj = project_target(target, eye, r_wc, world.camera)
    assert not proj.in_image
    _, _, count = red_centroid(render_rgb(world.client_id, eye, r_wc, world.camera))
    assert count == 0


def test_render_is_deterministic(world: World) -> None:
    eye = np.array([10.0, 10.0, 10.0])
    r_wc = look_at_optical(eye, world.trajectory.position[0])
    a = render_rgb(world.client_id, eye, r_wc, world.camera)
    b = render_rgb(world.client_id, eye, r_wc, world.camera)
    np.testing.assert_array_equal(a, b)


def test_ground_texture_has_no_red() -> None:
    tex = ground_texture().astype(int)
    assert tex.shape == (256, 256, 3)
    # greens have R < G, greys R = G = B: nothing the red threshold could take
    assert np.all(tex[:, :, 0] <= tex[:, :, 1])
    assert np.all(tex[:, :, 0] <= np.maximum(tex[:, :, 1], tex[:, :, 2]))
    assert len(np.unique(tex.reshape(-1, 3), axis=0)) > 50  # textured, not flat


def test_ground_seen_in_images_is_not_red(world: World) -> None:
    eye = np.array([15.0, 0.0, 10.0])
    r_wc = look_at_optical(eye, np.array([5.0, 5.0, 0.0]))  # ground only
    image = render_rgb(world.client_id, eye, r_wc, world.camera)
    assert red_centroid(image)[2] == 0
    assert image.std() > 5.0


def test_ideal_detector_is_the_agents_detector_on_a_rendered_image(world: World) -> None:
    """The projection mode's ideal detector (silhouette.py) against detect_target on pybullet's render,
    over 200 random poses with the target anywhere in the image (border cuts included): the same
    pixels and the same centroid, bit for bit (measured: 187 of the 200 poses see the target)."""
    from flycam_agent.core.detection import detect_target, red_mask
    from flycam_world.core.silhouette import ideal_detection, target_mask

    rng = np.random.default_rng(20261215)
    model = world.camera
    target = world.trajectory.position[0]
    seen = 0
    for _ in range(200):
        # inside the ring of drones (radius 15 m), so that no drone body hides the target
        radius, bearing = rng.uniform(3.0, 12.0), rng.uniform(-math.pi, math.pi)
        eye = np.array([radius * math.cos(bearing), radius * math.sin(bearing), rng.uniform(5.0, 15.0)])
        base = look_at_optical(eye, target)
        du, dv = rng.uniform(-55.0, 55.0, 2)
        r_wc = look_at_optical(eye, eye + base @ np.array([-du / model.focal_px, -dv / model.focal_px, 1.0]))
        image = render_rgb(world.client_id, eye, r_wc, model)
        rendered = detect_target(image)
        ideal = ideal_detection(target, 1.0, eye, r_wc, model.focal_px, model.image_size)
        np.testing.assert_array_equal(red_mask(image), target_mask(target, 1.0, eye, r_wc, model.focal_px,
                                                                   model.image_size))
        assert rendered.detected == ideal.detected and rendered.pixel_count == ideal.pixel_count
        if ideal.detected:
            seen += 1
            assert (rendered.u, rendered.v) == (ideal.u, ideal.v)
    assert seen > 150
