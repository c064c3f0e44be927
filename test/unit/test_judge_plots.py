"""flycam_tools.plots: footprint geometry (analytic) and that every figure is written."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bagfixtures import DOWN, UP, border_case_ground_truth

from flycam_agent.common.geometry import focal_length_px, look_at_optical
from flycam_tools.metrics import formation_speed, view_ratio
from flycam_tools.plots import (
    CAMERA_STATES,
    camera_states,
    choose_view_rows,
    footprint,
    ground_hit,
    plot_camera_timeline,
    plot_formation,
    plot_ratios,
    plot_speeds,
    plot_top_view,
    ratio_figure,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_footprint_of_a_downward_camera_is_the_analytic_square() -> None:
    altitude, width = 10.0, 100
    focal = focal_length_px(width, math.pi / 5)
    half = altitude * (width / 2) / focal  # = A tan(phi / 2)
    poly = footprint(np.array([3.0, -2.0, altitude]), DOWN, focal, width, width)
    assert poly.shape[1] == 2 and np.array_equal(poly[0], poly[-1])  # closed
    np.testing.assert_allclose(poly.min(axis=0), [3.0 - half, -2.0 - half], atol=1e-12)
    np.testing.assert_allclose(poly.max(axis=0), [3.0 + half, -2.0 + half], atol=1e-12)
    assert half == pytest.approx(altitude * math.tan(math.pi / 10), rel=1e-12)


def test_footprint_of_an_oblique_camera_contains_the_target_and_is_cut_at_range() -> None:
    eye = np.array([15.0, 0.0, 10.0])
    rot = look_at_optical(eye, np.zeros(3))
    poly = footprint(eye, rot, focal_length_px(100, math.pi / 5), 100, 100)
    xs = poly[:, 0]
    assert xs.min() < 0.0 < xs.max()  # the target at the origin is inside
    horizon = look_at_optical(eye, np.array([-100.0, 0.0, 10.0]))  # looks at the horizon
    cut = footprint(eye, horizon, 153.9, 100, 100, max_range=40.0)
    assert np.max(np.hypot(*(cut - eye[:2]).T)) <= 40.0 + 1e-9


def test_camera_looking_up_has_no_footprint() -> None:
    assert footprint(np.array([0.0, 0.0, 2.0]), UP, 100.0, 100, 100).shape == (0, 2)


def test_ground_hit() -> None:
    np.testing.assert_allclose(ground_hit(np.array([1.0, 2.0, 10.0]), np.array([1.0, 0.0, -1.0])), [11.0, 2.0])
    np.testing.assert_allclose(
        ground_hit(np.array([0.0, 0.0, 10.0]), np.array([1.0, 0.0, 0.0]), max_range=7.0), [7.0, 0.0]
    )
    np.testing.assert_allclose(ground_hit(np.array([4.0, 5.0, 10.0]), np.array([0.0, 0.0, 1.0])), [4.0, 5.0])


def test_choose_view_rows() -> None:
    assert choose_view_rows(200, 4) == [0, 66, 133, 199]
    assert choose_view_rows(2, 4) == [0, 1]
    assert choose_view_rows(1) == [0]
    with pytest.raises(ValueError, match="at least one step, got 0"):
        choose_view_rows(0)


def test_every_plot_writes_a_png(tmp_path: Path) -> None:
    gt = border_case_ground_truth()
    drones, target = formation_speed(gt)
    ratio = view_ratio(gt)
    written = [
        plot_ratios(gt.steps, {"view": ratio, "skipped": None}, tmp_path / "r.png"),
        plot_speeds(gt.steps, drones, target, tmp_path / "s.png"),
        plot_formation(gt.steps, np.zeros(4), np.ones(4), tmp_path / "f.png"),
        plot_top_view(gt, tmp_path / "t.png", view_ratio=ratio),
    ]
    for path in written:
        assert path.read_bytes().startswith(PNG_MAGIC)


def test_long_ratio_series_gets_a_moving_mean(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    steps = np.arange(1000)
    ratio = rng.integers(4, 7, size=1000) / 6.0
    path = plot_ratios(steps, {"view": ratio}, tmp_path / "long.png")
    assert path.stat().st_size > 10_000


def _axes_pixels(fig: object) -> np.ndarray:
    """RGB pixels (H, W, 3) inside the (single) axes of a drawn figure."""
    fig.canvas.draw()  # type: ignore[attr-defined]
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)  # type: ignore[attr-defined]
    box = fig.axes[0].get_window_extent()  # type: ignore[attr-defined]
    height = rgb.shape[0]
    return rgb[int(height - box.y1) + 2:int(height - box.y0) - 2, int(box.x0) + 2:int(box.x1) - 2]


def test_detection_curve_is_visible_on_a_perfect_run() -> None:
    """Both ratios at 1 for every step: the detection line (orange, C1) must show inside the view-ratio band."""
    steps = np.arange(60)
    fig = ratio_figure(steps, {"view ratio": np.ones(60), "detection ratio": np.ones(60)})
    pixels = _axes_pixels(fig)
    orange = (pixels[..., 0] > 220) & (pixels[..., 1] > 100) & (pixels[..., 1] < 160) & (pixels[..., 2] < 60)
    bluish = (pixels[..., 2] > pixels[..., 0] + 40)  # the pale C0 band of the view ratio
    assert orange.sum() > 200, "the detection ratio is hidden"
    assert bluish.sum() > 200, "the view ratio is hidden"


def test_camera_states() -> None:
    visible = np.array([[1, 1, 0, 0, 1]], dtype=float)
    detected = np.array([[1, 0, 0, 1, np.nan]])
    states = camera_states(visible, detected)
    labels = [CAMERA_STATES[s][0] for s in states[0]]
    assert labels == ["target in view, detected", "target in view, not detected", "target out of view",
                      "target out of view, yet detected", "no detection message"]
    assert [CAMERA_STATES[s][0] for s in camera_states(None, detected)[0]] == [
        "detected", "not detected", "not detected", "detected", "no detection message"]
    assert [CAMERA_STATES[s][0] for s in camera_states(visible, None)[0]] == [
        "target in view", "target in view", "target out of view", "target out of view", "target in view"]
    with pytest.raises(ValueError, match="needs visibility, detections or both"):
        camera_states(None, None)


def test_camera_timeline_shows_which_camera_lost_the_target(tmp_path: Path) -> None:
    """Camera 2 loses the target in the second half: its row turns red there, the others stay green."""
    k, n = 40, 3
    visible = np.ones((k, n))
    visible[20:, 1] = 0.0
    detected = visible.copy()
    path = plot_camera_timeline(np.arange(k), [1, 2, 3], visible, detected, tmp_path / "c.png")
    assert path.read_bytes().startswith(PNG_MAGIC)
    import matplotlib.image

    rgb = (matplotlib.image.imread(path)[..., :3] * 255).astype(int)
    red = (rgb[..., 0] > 190) & (rgb[..., 1] < 70) & (rgb[..., 2] < 70)  # #d62728
    green = (rgb[..., 1] > 140) & (rgb[..., 0] < 80) & (rgb[..., 2] < 80)  # #2ca02c
    rows_red, cols_red = np.nonzero(red)
    rows_green, _ = np.nonzero(green)
    assert red.sum() > 500 and green.sum() > 5 * red.sum() / 2
    # the red block is one row band (camera 2, in the middle) in the right half of the plot
    assert rows_green.min() < rows_red.min() and rows_red.max() < rows_green.max()
    assert cols_red.min() > rgb.shape[1] * 0.4
