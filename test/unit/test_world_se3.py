"""SE(3) controller, mixer and pybullet quadrotor dynamics (flycam_world.core.se3 / quadrotor)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from flycam_agent.geometry import rot_z, yaw_of
from flycam_world.core.quadrotor import (
    Quadrotor,
    TrackingSetpoint,
    configure_physics,
    physics_period,
    run_control_step,
    substeps_for_rate,
)
from flycam_world.core.se3 import (
    QuadrotorParams,
    RigidBodyState,
    allocation_matrix,
    desired_rotation,
    desired_rotation_and_rate,
    limit_wrench,
    mix,
    se3_control,
    wrench_from_rotor_thrusts,
)

DK = 0.04
SUBSTEPS = 10
# measured: 1 m step (+0.3 rad yaw) -> error 8.7 cm at 1 s, 3.4 mm at 2 s, overshoot 5.9 mm
STEP_OVERSHOOT_BOUND_M = 0.02
STEP_SETTLE_BOUND_M = 0.02


@pytest.fixture()
def client() -> int:
    cid = p.connect(p.DIRECT)
    configure_physics(cid, physics_period(DK, SUBSTEPS))
    yield cid
    p.disconnect(physicsClientId=cid)


def _hover_state(position: tuple[float, float, float] = (0.0, 0.0, 10.0), yaw: float = 0.0) -> RigidBodyState:
    return RigidBodyState(position=np.array(position), velocity=np.zeros(3), rotation=rot_z(yaw))


def test_params_defaults_and_derived() -> None:
    params = QuadrotorParams()
    assert params.mass == 4.34
    assert params.inertia == (0.0820, 0.0845, 0.1377)
    assert params.rotor_max_thrust == pytest.approx(2.5 * 4.34 * 9.81 / 4.0)
    np.testing.assert_array_equal(np.diag(params.inertia_matrix), [0.0820, 0.0845, 0.1377])


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("mass", 0.0, "mass"),
        ("k_x", -1.0, "k_x"),
        ("inertia", (0.1, 0.1), "inertia"),
        ("max_thrust_to_weight", 0.9, "max_thrust_to_weight"),
        ("configuration", "h", "configuration"),
        ("gravity", math.nan, "gravity"),
    ],
)
def test_params_validation(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        QuadrotorParams(**{field: value})  # type: ignore[arg-type]


def test_equilibrium_gives_weight_and_no_moment() -> None:
    params = QuadrotorParams()
    state = _hover_state(yaw=0.7)
    heading = rot_z(0.7)[:, 0]
    f, m = se3_control(state, state.position, np.zeros(3), np.zeros(3), heading, params)
    assert f == pytest.approx(params.weight, rel=1e-12)
    np.testing.assert_allclose(m, 0.0, atol=1e-12)


def test_position_error_tilts_towards_goal() -> None:
    params = QuadrotorParams()
    state = _hover_state()
    f, m = se3_control(state, np.array([1.0, 0.0, 10.0]), np.zeros(3), np.zeros(3), np.array([1.0, 0, 0]), params)
    # goal ahead along +x: pitch the thrust forward, i.e. a positive moment about body y
    assert m[1] > 0.0
    assert abs(m[0]) < 1e-12 and abs(m[2]) < 1e-12
    assert f == pytest.approx(params.weight)  # b3 still vertical: f = A . e3 = m g


def test_desired_rotation_projects_heading() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        b3 = rng.normal(size=3)
        b3 /= np.linalg.norm(b3)
        b1 = rng.normal(size=3)
        r_d = desired_rotation(b3, b1, np.array([1.0, 0.0, 0.0]))
        np.testing.assert_allclose(r_d.T @ r_d, np.eye(3), atol=1e-12)
        assert np.linalg.det(r_d) == pytest.approx(1.0)
        np.testing.assert_allclose(r_d[:, 2], b3, atol=1e-12)
        # b1c is b1 projected orthogonally onto the plane normal to b3, normalised
        proj = b1 - (b1 @ b3) * b3
        np.testing.assert_allclose(r_d[:, 0], proj / np.linalg.norm(proj), atol=1e-12)


def test_desired_rotation_degenerate_heading_uses_fallback() -> None:
    fallback = np.array([0.0, 1.0, 0.0])
    for heading in (np.zeros(3), np.array([0.0, 0.0, 2.0])):
        r_d = desired_rotation(np.array([0.0, 0.0, 1.0]), heading, fallback)
        np.testing.assert_allclose(r_d[:, 0], fallback, atol=1e-12)


def test_desired_rate_matches_finite_difference() -> None:
    """dR_d/dt from desired_rotation_and_rate equals a finite difference along b3(t) = unit(a + b t)."""
    rng = np.random.default_rng(11)
    h = 1e-7
    for _ in range(10):
        a = np.array([0.0, 0.0, 3.0]) + rng.normal(size=3)
        b = rng.normal(size=3)
        heading = rng.normal(size=3)
        fallback = np.array([1.0, 0.0, 0.0])
        b3 = a / np.linalg.norm(a)
        b3_rate = b / np.linalg.norm(a) - a * (a @ b) / np.linalg.norm(a) ** 3
        r0, r_rate = desired_rotation_and_rate(b3, b3_rate, heading, fallback)
        a1 = a + h * b
        r1 = desired_rotation(a1 / np.linalg.norm(a1), heading, fallback)
        np.testing.assert_allclose((r1 - r0) / h, r_rate, atol=1e-5)
        # R_d^T dR_d/dt is skew-symmetric (so Omega_d is well defined)
        omega_hat = r0.T @ r_rate
        np.testing.assert_allclose(omega_hat, -omega_hat.T, atol=1e-12)


def test_without_desired_rate_the_step_response_is_poor(client: int) -> None:
    """Why Omega_d is computed: with e_Omega = Omega, Lee's gains leave the loop barely damped."""
    params = QuadrotorParams(desired_rate_feedforward=False)
    drone = Quadrotor(client, params, position=np.array([1.0, 0.0, 10.0]))
    goal = np.array([0.0, 0.0, 10.0])
    sp = TrackingSetpoint(position=goal, velocity=np.zeros(3), heading=np.array([1.0, 0.0, 0.0]))
    for _ in range(int(5.0 / DK)):
        run_control_step(client, [drone], [sp], control_period=DK, physics_substeps=SUBSTEPS)
    assert np.linalg.norm(drone.state().position - goal) > 10 * STEP_SETTLE_BOUND_M


def test_allocation_plus_layout_formula() -> None:
    params = QuadrotorParams()
    d, c = params.arm_length, params.c_tf
    expected = np.array([[1, 1, 1, 1], [0, d, 0, -d], [-d, 0, d, 0], [-c, c, -c, c]], dtype=float)
    np.testing.assert_allclose(allocation_matrix(params), expected, atol=1e-15)


@pytest.mark.parametrize("configuration", ["+", "x"])
def test_mixer_roundtrip_and_limits(configuration: str) -> None:
    params = QuadrotorParams(configuration=configuration)
    rng = np.random.default_rng(5)
    f_max = params.rotor_max_thrust
    # inside the limits: unchanged
    f, m = params.weight, np.array([0.3, -0.2, 0.01])
    rotors = mix(f, m, params)
    assert np.all((rotors > 0) & (rotors < f_max))
    f2, m2, r2 = limit_wrench(f, m, params)
    assert f2 == pytest.approx(f)
    np.testing.assert_allclose(m2, m, atol=1e-12)
    np.testing.assert_allclose(r2, rotors, atol=1e-12)
    # random demands, many far outside: every rotor stays in [0, f_max], the wrench is what the rotors give
    for _ in range(500):
        f = float(rng.uniform(-50.0, 200.0))
        m = rng.normal(scale=[5.0, 5.0, 2.0])
        f_out, m_out, rotors = limit_wrench(f, m, params)
        assert np.all(rotors >= 0.0) and np.all(rotors <= f_max + 1e-12)
        f_chk, m_chk = wrench_from_rotor_thrusts(rotors, params)
        assert f_out == pytest.approx(f_chk)
        np.testing.assert_allclose(m_out, m_chk, atol=1e-12)
        assert 0.0 <= f_out <= 4.0 * f_max + 1e-9


def test_mixer_yaw_has_lowest_priority() -> None:
    """A large yaw demand at hover keeps the thrust and the roll/pitch moment, clipping only yaw."""
    params = QuadrotorParams()
    f_out, m_out, _ = limit_wrench(params.weight, np.array([0.2, -0.1, -5.0]), params)
    assert f_out == pytest.approx(params.weight)
    np.testing.assert_allclose(m_out[:2], [0.2, -0.1], atol=1e-12)
    assert -5.0 < m_out[2] < 0.0
    assert abs(m_out[2]) <= params.c_tf * params.weight + 1e-12


def test_substeps_for_rate() -> None:
    assert substeps_for_rate(0.04, 250.0) == 10
    assert physics_period(0.04, 10) == pytest.approx(0.004)
    with pytest.raises(ValueError, match="whole multiple"):
        substeps_for_rate(0.04, 240.0)
    with pytest.raises(ValueError, match="physics_substeps"):
        physics_period(0.04, 0)


def test_body_has_mass_inertia_and_no_damping(client: int) -> None:
    params = QuadrotorParams()
    drone = Quadrotor(client, params, position=np.array([0.0, 0.0, 10.0]))
    info = p.getDynamicsInfo(drone.body_id, -1, physicsClientId=client)
    assert info[0] == pytest.approx(params.mass)
    np.testing.assert_allclose(info[2], params.inertia)
    # linear and angular damping are not returned by getDynamicsInfo; check them by gliding:
    # hover thrust, start at 3 m/s, no drag -> exactly uniform motion
    drone2 = Quadrotor(client, params, position=np.array([0.0, 5.0, 10.0]), velocity=np.array([3.0, 0.0, 0.0]))
    for k in range(50):
        goal = np.array([3.0 * DK * (k + 1), 5.0, 10.0])
        sp = TrackingSetpoint(position=goal, velocity=np.array([3.0, 0, 0]), heading=np.array([1.0, 0, 0]))
        run_control_step(client, [drone2], [sp], control_period=DK, physics_substeps=SUBSTEPS)
    s = drone2.state()
    np.testing.assert_allclose(s.position, [3.0 * DK * 50, 5.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(s.velocity, [3.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("configuration", ["+", "x"])
def test_step_response_converges(client: int, configuration: str) -> None:
    """1 m off in x to a hover goal: < 2 cm within 5 s, overshoot below the measured bound."""
    params = QuadrotorParams(configuration=configuration)
    drone = Quadrotor(client, params, position=np.array([1.0, 0.0, 10.0]), yaw=0.3)
    goal = np.array([0.0, 0.0, 10.0])
    sp = TrackingSetpoint(position=goal, velocity=np.zeros(3), heading=np.array([1.0, 0.0, 0.0]))
    min_x = 1.0
    errors = []
    for _ in range(int(5.0 / DK)):
        run_control_step(client, [drone], [sp], control_period=DK, physics_substeps=SUBSTEPS)
        s = drone.state()
        min_x = min(min_x, float(s.position[0]))
        errors.append(float(np.linalg.norm(s.position - goal)))
    assert errors[-1] < STEP_SETTLE_BOUND_M
    assert max(errors[int(2.5 / DK) :]) < STEP_SETTLE_BOUND_M
    assert -min_x < STEP_OVERSHOOT_BOUND_M
    assert max(drone.last_rotor_thrusts) <= params.rotor_max_thrust
    # the yaw error of 0.3 rad is removed too
    assert abs(yaw_of(drone.state().rotation)) < math.radians(2.0)


def test_altitude_hold_in_steady_flight(client: int) -> None:
    """Start at 2 m/s, track a goal moving at 3 m/s along x with feed-forward velocity.

    Steady flight (after 2 s): altitude within 5 cm of 10 m and on the moving goal. The
    acceleration transient itself (measured max dip ~11 cm) stays below 20 cm.
    """
    params = QuadrotorParams()
    drone = Quadrotor(client, params, position=np.array([0.0, 0.0, 10.0]), velocity=np.array([2.0, 0.0, 0.0]))
    velocity = np.array([3.0, 0.0, 0.0])
    heights = []
    goal = np.zeros(3)
    for k in range(int(8.0 / DK)):
        goal = np.array([3.0 * DK * (k + 1), 0.0, 10.0])
        sp = TrackingSetpoint(position=goal, velocity=velocity, heading=np.array([1.0, 0.0, 0.0]))
        run_control_step(client, [drone], [sp], control_period=DK, physics_substeps=SUBSTEPS)
        heights.append(float(drone.state().position[2]))
    steady = heights[int(2.0 / DK) :]
    assert max(abs(h - 10.0) for h in steady) < 0.05
    assert max(abs(h - 10.0) for h in heights) < 0.2
    s = drone.state()
    assert s.velocity[0] == pytest.approx(3.0, abs=0.01)
    assert np.linalg.norm(s.position - goal) < 0.02


def test_wind_is_rejected_with_offset(client: int) -> None:
    """A constant wind pushes the drone off the goal (no integral action) by ~F / k_x / m."""
    params = QuadrotorParams()
    drone = Quadrotor(client, params, position=np.array([0.0, 0.0, 10.0]))
    goal = np.array([0.0, 0.0, 10.0])
    sp = TrackingSetpoint(position=goal, velocity=np.zeros(3), heading=np.array([1.0, 0.0, 0.0]))
    wind = np.array([0.0, 2.0, 0.0])
    for _ in range(int(6.0 / DK)):
        run_control_step(client, [drone], [sp], control_period=DK, physics_substeps=SUBSTEPS, wind_force=wind)
    offset = drone.state().position - goal
    assert offset[1] == pytest.approx(2.0 / (params.k_x * params.mass), rel=0.05)


def test_setpoint_validation_and_reference() -> None:
    sp = TrackingSetpoint(position=np.array([1.0, 0, 0]), velocity=np.array([2.0, 0, 0]), heading=np.array([1.0, 0, 0]))
    np.testing.assert_allclose(sp.reference_at(0.0, DK), [1.0 - 2.0 * DK, 0, 0])
    np.testing.assert_allclose(sp.reference_at(DK, DK), [1.0, 0, 0])
    with pytest.raises(ValueError, match="position"):
        TrackingSetpoint(position=np.array([np.nan, 0, 0]), velocity=np.zeros(3), heading=np.ones(3))
    with pytest.raises(ValueError, match="setpoints"):
        run_control_step(0, [], [sp], control_period=DK, physics_substeps=SUBSTEPS)


def test_clients_are_independent() -> None:
    """Two pybullet clients in one process do not disturb each other (physicsClientId everywhere)."""
    finals = []
    for _ in range(2):
        cid = p.connect(p.DIRECT)
        try:
            configure_physics(cid, physics_period(DK, SUBSTEPS))
            drones = [Quadrotor(cid, QuadrotorParams(), position=np.array([float(i), 0.0, 10.0])) for i in range(2)]
            sp = [
                TrackingSetpoint(
                    position=np.array([float(i), 1.0, 10.0]), velocity=np.zeros(3), heading=np.array([1.0, 0, 0])
                )
                for i in range(2)
            ]
            for _ in range(10):
                run_control_step(cid, drones, sp, control_period=DK, physics_substeps=SUBSTEPS)
            finals.append(np.array([d.state().position for d in drones]))
        finally:
            p.disconnect(physicsClientId=cid)
    np.testing.assert_array_equal(finals[0], finals[1])
