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
    choose_view_rows,
    footprint,
    ground_hit,
    plot_formation,
    plot_ratios,
    plot_speeds,
    plot_top_view,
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
