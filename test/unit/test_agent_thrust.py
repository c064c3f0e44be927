"""Vision-based thrust control, Eq. 1-4 (flycam_agent.core.thrust)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.common.geometry import look_at_optical, matrix_to_quat, rot_z
from flycam_agent.core.noise import DetectionStatus, NoisyDetection
from flycam_agent.core.thrust import VisionThrust, ground_axes, thrust_direction, thrust_gain

SIGMA_M = 50.0
ALPHA = 0.05
S = math.sqrt(0.5)
# Body frame FLU (x forward, y left, z up). Camera looking forward and 45 deg down:
# optical z (forward) = (S, 0, -S), optical x (image right) = (0, -1, 0) (the body's right),
# optical y (image down) = z cross x = (-S, 0, -S).
R_C_45 = np.column_stack([[0.0, -1.0, 0.0], [-S, 0.0, -S], [S, 0.0, -S]])
LEVEL = (0.0, 0.0, 0.0, 1.0)
V_PREV = np.array([2.0, 0.0, 0.0])


def seen(u: float, v: float) -> NoisyDetection:
    return NoisyDetection(DetectionStatus.DETECTED, u, v, 10)


LOST = NoisyDetection(DetectionStatus.NOT_VISIBLE, math.nan, math.nan, 0)
DROPPED = NoisyDetection(DetectionStatus.DROPPED, math.nan, math.nan, 10)


def test_gain_values() -> None:
    assert thrust_gain(0.0, 0.0, SIGMA_M) == 0.0
    assert thrust_gain(10.0, 0.0, SIGMA_M) == pytest.approx(1.0 - math.exp(-0.5 * 100.0 / 50.0))
    assert thrust_gain(10.0, 0.0, SIGMA_M) == pytest.approx(0.6321205588)
    assert thrust_gain(0.0, -10.0, SIGMA_M) == thrust_gain(10.0, 0.0, SIGMA_M)
    assert thrust_gain(50.0, 0.0, SIGMA_M) == pytest.approx(1.0, abs=1e-10)
    assert thrust_gain(6.0, 8.0, SIGMA_M) == pytest.approx(0.6321205588)  # |x~| = 10 px
    with pytest.raises(ValueError, match="sigma_m"):
        thrust_gain(1.0, 1.0, 0.0)


@pytest.mark.parametrize(
    ("u", "v", "sx", "sy"), [(10, 5, 1, 1), (-10, 5, -1, 1), (10, -5, 1, -1), (-3, -4, -1, -1), (0, 7, 0, 1)]
)
def test_direction_signs(u: float, v: float, sx: int, sy: int) -> None:
    a_x, a_y = thrust_direction(u, v, SIGMA_M)
    m = thrust_gain(u, v, SIGMA_M)
    assert (a_x, a_y) == (sx * m, sy * m)


def test_hand_built_mounting_matches_look_at() -> None:
    eye, target = np.array([0.0, 0.0, 10.0]), np.array([10.0, 0.0, 0.0])
    assert np.allclose(look_at_optical(eye, target), R_C_45)


def test_ground_axes_45_degree_camera() -> None:
    h_x, h_y = ground_axes(LEVEL, R_C_45)
    assert np.allclose(h_x, [0.0, -1.0, 0.0])  # image right = the body's right
    assert np.allclose(h_y, [-1.0, 0.0, 0.0])  # image down = back towards the camera
    yawed = matrix_to_quat(rot_z(math.pi / 2))  # body x now along ENU y
    h_x, h_y = ground_axes(yawed, R_C_45)
    assert np.allclose(h_x, [1.0, 0.0, 0.0])
    assert np.allclose(h_y, [0.0, -1.0, 0.0])


def test_ground_axes_are_normalised_when_tilted() -> None:
    pitch = 0.3  # nose down about body y (positive rotation about y tilts x towards -z)
    c, s = math.cos(pitch), math.sin(pitch)
    tilted = matrix_to_quat(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))
    h_x, h_y = ground_axes(tilted, R_C_45)
    assert np.linalg.norm(h_x) == pytest.approx(1.0)
    assert np.linalg.norm(h_y) == pytest.approx(1.0)
    assert h_x[2] == 0.0 and h_y[2] == 0.0
    assert np.allclose(h_x, [0.0, -1.0, 0.0])
    assert np.allclose(h_y, [-1.0, 0.0, 0.0])


def test_degenerate_vertical_axis_gives_zero_direction() -> None:
    r_c_horizontal = look_at_optical(np.zeros(3), np.array([1.0, 0.0, 0.0]))  # image down = world down
    h_x, h_y = ground_axes(LEVEL, r_c_horizontal)
    assert np.allclose(h_x, [0.0, -1.0, 0.0])
    assert np.array_equal(h_y, np.zeros(3))
    thrust = VisionThrust(alpha=ALPHA, tau_a=4, sigma_m=SIGMA_M)
    out = thrust.step(seen(0.0, 20.0), LEVEL, r_c_horizontal, V_PREV)
    assert np.array_equal(out.velocity, V_PREV)  # pushes along a zero direction only


@pytest.mark.parametrize(
    ("u", "v", "direction"),
    [
        (10.0, 0.0, [0.0, -1.0, 0.0]),  # right -> +h_x
        (-10.0, 0.0, [0.0, 1.0, 0.0]),  # left -> -h_x
        (0.0, 10.0, [-1.0, 0.0, 0.0]),  # below -> +h_y (slow down)
        (0.0, -10.0, [1.0, 0.0, 0.0]),  # above -> -h_y (speed up)
    ],
)
def test_eq4_direction(u: float, v: float, direction: list[float]) -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=4, sigma_m=SIGMA_M)
    out = thrust.step(seen(u, v), LEVEL, R_C_45, V_PREV)
    m = 1.0 - math.exp(-1.0)
    assert np.allclose(out.velocity, V_PREV + ALPHA * m * np.array(direction))
    assert out.velocity[2] == 0.0


def test_eq3_pushes_only_while_moving_away() -> None:
    tau_a = 4
    thrust = VisionThrust(alpha=ALPHA, tau_a=tau_a, sigma_m=SIGMA_M)
    # steady off-centre target: pushes for tau_a steps (missing past counts as 0), then stops
    outs = [thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, V_PREV) for _ in range(tau_a + 2)]
    pushed = [not np.array_equal(o.velocity, V_PREV) for o in outs]
    assert pushed == [True] * tau_a + [False, False]
    assert outs[tau_a].da_x == 0.0
    assert outs[0].da_y == 0.0 and outs[0].a_y == 0.0


def test_eq3_target_moving_towards_centre_gives_no_push() -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=2, sigma_m=SIGMA_M)
    us = [30.0, 28.0, 25.0, 20.0, 15.0, 10.0, 5.0]
    outs = [thrust.step(seen(u, 0.0), LEVEL, R_C_45, V_PREV) for u in us]
    for out in outs[2:]:
        assert out.da_x < 0.0
        assert np.array_equal(out.velocity, V_PREV)
    # and it pushes again as soon as the target moves away compared to tau_a steps ago
    again = thrust.step(seen(12.0, 0.0), LEVEL, R_C_45, V_PREV)
    assert again.da_x > 0.0
    assert again.velocity[1] < 0.0  # +h_x = ENU -y


def test_eq3_uses_exactly_tau_a_steps_back() -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=3, sigma_m=SIGMA_M)
    us = [5.0, 10.0, 15.0, 20.0, 25.0]
    outs = [thrust.step(seen(u, 0.0), LEVEL, R_C_45, V_PREV) for u in us]
    m = [thrust_gain(u, 0.0, SIGMA_M) for u in us]
    assert outs[2].da_x == pytest.approx(m[2] - 0.0)
    assert outs[3].da_x == pytest.approx(m[3] - m[0])
    assert outs[4].da_x == pytest.approx(m[4] - m[1])


def test_lost_target_keeps_velocity_and_enters_history_as_zero() -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=1, sigma_m=SIGMA_M)
    first = thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, V_PREV)
    steady = thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, V_PREV)
    lost = thrust.step(LOST, LEVEL, R_C_45, V_PREV)
    dropped = thrust.step(DROPPED, LEVEL, R_C_45, V_PREV)
    back = thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, V_PREV)
    assert not np.array_equal(first.velocity, V_PREV)
    assert np.array_equal(steady.velocity, V_PREV)
    for out in (lost, dropped):
        assert (out.a_x, out.a_y) == (0.0, 0.0)
        assert np.array_equal(out.velocity, V_PREV)
    assert np.allclose(back.velocity, first.velocity)


def test_vertical_component_is_forced_to_zero() -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=4, sigma_m=SIGMA_M)
    out = thrust.step(LOST, LEVEL, R_C_45, np.array([1.0, 2.0, 0.7]))
    assert np.array_equal(out.velocity, [1.0, 2.0, 0.0])


def test_bad_inputs_do_not_touch_history() -> None:
    thrust = VisionThrust(alpha=ALPHA, tau_a=1, sigma_m=SIGMA_M)
    with pytest.raises(ValueError, match="previous_velocity"):
        thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="attitude_xyzw"):
        thrust.step(seen(10.0, 0.0), (0.0, 0.0, 0.0, 0.0), R_C_45, V_PREV)
    with pytest.raises(ValueError, match="camera_mounting"):
        thrust.step(seen(10.0, 0.0), LEVEL, 2.0 * R_C_45, V_PREV)
    out = thrust.step(seen(10.0, 0.0), LEVEL, R_C_45, V_PREV)
    assert out.da_x == pytest.approx(thrust_gain(10.0, 0.0, SIGMA_M))  # history still all zero


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"alpha": -0.1}, "alpha"), ({"tau_a": 0}, "tau_a"), ({"tau_a": 2.5}, "tau_a"), ({"sigma_m": 0.0}, "sigma_m")],
)
def test_bad_parameters_raise(kwargs: dict[str, float], match: str) -> None:
    params: dict[str, float] = {"alpha": ALPHA, "tau_a": 4, "sigma_m": SIGMA_M}
    params.update(kwargs)
    with pytest.raises(ValueError, match=match):
        VisionThrust(**params)  # type: ignore[arg-type]
