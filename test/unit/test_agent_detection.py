"""Target detection (flycam_agent.core.detection) on synthetic images with known centroids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.common.geometry import focal_length_px, look_at_optical, project_points
from flycam_agent.core.detection import TargetDetection, detect_target, red_mask

W = 100
GREY = (128, 128, 128)
GREEN = (70, 130, 50)
CHECKER_PX = 10
CENTROID_TOL_PX = 0.5


def checkerboard(
    height: int = W, width: int = W, a: tuple[int, int, int] = GREY, b: tuple[int, int, int] = GREEN
) -> np.ndarray:
    rows, cols = np.mgrid[0:height, 0:width]
    board = ((rows // CHECKER_PX + cols // CHECKER_PX) % 2).astype(bool)
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[~board] = a
    img[board] = b
    return img


def draw_disc(
    img: np.ndarray, x0: float, y0: float, radius: float, rgb: tuple[int, int, int] = (255, 0, 0)
) -> np.ndarray:
    """Paint the pixels whose centres are within ``radius`` of (x0, y0) [image px, origin top-left corner]."""
    rows, cols = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    inside = (cols + 0.5 - x0) ** 2 + (rows + 0.5 - y0) ** 2 <= radius**2
    out = img.copy()
    out[inside] = rgb
    return out


@pytest.mark.parametrize(("x0", "y0"), [(50.0, 50.0), (71.3, 40.2), (20.7, 83.9), (12.0, 12.0)])
def test_disc_centroid_within_half_pixel(x0: float, y0: float) -> None:
    img = draw_disc(checkerboard(), x0, y0, 6.0)
    det = detect_target(img)
    assert det.detected
    assert det.u == pytest.approx(x0 - W / 2, abs=CENTROID_TOL_PX)
    assert det.v == pytest.approx(y0 - W / 2, abs=CENTROID_TOL_PX)
    assert det.pixel_count == pytest.approx(math.pi * 36, rel=0.15)


def test_centre_pixel_convention_single_pixel() -> None:
    img = checkerboard()
    img[0, 99] = (255, 0, 0)  # top-right pixel
    det = detect_target(img)
    assert (det.u, det.v, det.pixel_count) == (49.5, -49.5, 1)


def segment_centroid_offset(radius: float, c: float) -> tuple[float, float]:
    """Area and centroid offset (along the cut normal) of the part {x' >= c} of a disc at the origin."""
    area = radius**2 * math.acos(c / radius) - c * math.sqrt(radius**2 - c**2)
    return area, 2.0 * (radius**2 - c**2) ** 1.5 / (3.0 * area)


def test_disc_cut_by_left_border_gives_centroid_of_visible_part() -> None:
    radius, x0, y0 = 15.0, 4.0, 47.0  # centre 4 px inside the left border: 11 px of the disc are cut
    img = draw_disc(checkerboard(), x0, y0, radius)
    det = detect_target(img)
    area, offset = segment_centroid_offset(radius, -x0)  # visible: x - x0 >= -x0
    assert det.detected
    assert det.u == pytest.approx(x0 + offset - W / 2, abs=CENTROID_TOL_PX)
    assert det.u > x0 - W / 2 + 1.0  # pulled inwards, away from the true centre
    assert det.v == pytest.approx(y0 - W / 2, abs=CENTROID_TOL_PX)
    assert det.pixel_count == pytest.approx(area, rel=0.05)


def test_disc_centred_outside_the_image_still_detected_when_partly_visible() -> None:
    radius, x0, y0 = 10.0, 50.0, 104.0  # centre 4 px below the bottom edge
    img = draw_disc(checkerboard(), x0, y0, radius)
    det = detect_target(img)
    area, offset = segment_centroid_offset(radius, 4.0)  # visible part: y0 - y >= 4
    assert det.detected
    assert det.v == pytest.approx(y0 - offset - W / 2, abs=CENTROID_TOL_PX)
    assert det.v < W / 2
    assert det.u == pytest.approx(0.0, abs=CENTROID_TOL_PX)
    assert det.pixel_count == pytest.approx(area, rel=0.1)


def test_shaded_red_is_found_and_ground_colours_are_not() -> None:
    img = checkerboard()
    img[:20, :20] = (139, 69, 19)  # saddle brown
    img[:20, 20:40] = (160, 82, 45)  # sienna
    img[:20, 40:60] = (150, 75, 0)  # brown
    img[:20, 60:80] = (240, 240, 240)  # light grey
    img[:20, 80:] = (135, 206, 235)  # sky blue
    img[80:, :20] = (90, 60, 40)  # dark brown
    assert not detect_target(img).detected
    dark = draw_disc(img, 50.0, 50.0, 5.0, rgb=(90, 0, 0))  # red in deep shade
    det = detect_target(dark)
    assert det.detected
    assert (det.u, det.v) == pytest.approx((0.0, 0.0), abs=CENTROID_TOL_PX)


def test_bgr_red_is_not_taken_for_red() -> None:
    """An RGB image is expected: (0, 0, 255) is blue and must not be detected."""
    img = draw_disc(checkerboard(), 50.0, 50.0, 6.0, rgb=(0, 0, 255))
    assert not detect_target(img).detected
    assert not red_mask(img).any()


def test_no_red_is_not_detected() -> None:
    det = detect_target(checkerboard())
    assert not det.detected
    assert math.isnan(det.u) and math.isnan(det.v)
    assert det.pixel_count == 0


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((100, 100, 3), dtype=np.float32), "uint8 HxWx3.*float32"),
        (np.zeros((100, 100), dtype=np.uint8), r"uint8 HxWx3.*\(100, 100\)"),
        (np.zeros((100, 100, 4), dtype=np.uint8), r"\(100, 100, 4\)"),
        (np.zeros((0, 100, 3), dtype=np.uint8), r"non-empty.*\(0, 100, 3\)"),
        (np.zeros((100, 100, 3), dtype=np.uint16), "uint16"),
    ],
)
def test_bad_images_raise(image: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        detect_target(image)


def test_non_array_raises() -> None:
    with pytest.raises(ValueError, match="numpy uint8"):
        detect_target([[1, 2, 3]])  # type: ignore[arg-type]


def test_from_projection() -> None:
    det = TargetDetection.from_projection(12.5, -3.25)
    assert (det.detected, det.u, det.v, det.pixel_count) == (True, 12.5, -3.25, 1)
    assert TargetDetection.from_projection(50.0, -50.0, image_size=W).detected  # border is inside
    assert not TargetDetection.from_projection(50.01, 0.0, image_size=W).detected
    assert not TargetDetection.from_projection(math.nan, math.nan).detected  # behind the camera
    with pytest.raises(ValueError, match="finite"):
        TargetDetection.from_projection(math.inf, 0.0)
    with pytest.raises(ValueError, match="pixel_count"):
        TargetDetection.from_projection(0.0, 0.0, pixel_count=0)


def test_inconsistent_detection_rejected() -> None:
    with pytest.raises(ValueError, match="NaN"):
        TargetDetection(detected=False, u=1.0, v=2.0, pixel_count=0)
    with pytest.raises(ValueError, match="finite"):
        TargetDetection(detected=True, u=math.nan, v=0.0, pixel_count=3)


def test_pybullet_rendered_red_box_matches_the_pinhole_projection() -> None:
    """The real renderer's red box passes the threshold and lands where geometry.project_points says."""
    pybullet = pytest.importorskip("pybullet")
    client = pybullet.connect(pybullet.DIRECT)
    try:
        colours = ([0.45, 0.45, 0.45, 1.0], [0.3, 0.5, 0.2, 1.0], [0.55, 0.35, 0.2, 1.0])
        for i in range(-3, 3):
            for j in range(-3, 3):
                shape = pybullet.createVisualShape(
                    pybullet.GEOM_BOX,
                    halfExtents=[2.5, 2.5, 0.01],
                    rgbaColor=colours[(i + 2 * j) % 3],
                    physicsClientId=client,
                )
                pybullet.createMultiBody(0, -1, shape, [5 * i + 2.5, 5 * j + 2.5, -0.01], physicsClientId=client)
        box_centre = np.array([1.0, 0.5, 0.5])
        box = pybullet.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[0.5, 0.5, 0.5], rgbaColor=[1, 0, 0, 1], physicsClientId=client
        )
        pybullet.createMultiBody(0, -1, box, box_centre.tolist(), physicsClientId=client)
        eye, look = np.array([15.0, 0.0, 10.0]), np.zeros(3)
        view = pybullet.computeViewMatrix(eye.tolist(), look.tolist(), [0, 0, 1])
        proj = pybullet.computeProjectionMatrixFOV(36.0, 1.0, 0.1, 100.0)
        _, _, rgba, _, _ = pybullet.getCameraImage(
            W, W, view, proj, renderer=pybullet.ER_TINY_RENDERER, physicsClientId=client
        )
    finally:
        pybullet.disconnect(physicsClientId=client)
    image = np.reshape(np.asarray(rgba, dtype=np.uint8), (W, W, 4))[:, :, :3]
    det = detect_target(image)
    uv, _ = project_points(box_centre, eye, look_at_optical(eye, look), focal_length_px(W, math.pi / 5))
    assert det.detected
    assert det.pixel_count > 50
    # the visible faces' centroid is near, not at, the projected centre
    assert det.u == pytest.approx(uv[0, 0], abs=1.5)
    assert det.v == pytest.approx(uv[0, 1], abs=1.5)
