"""SE(3) controller, mixer and pybullet quadrotor dynamics (flycam_world.core.se3 / quadrotor)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from flycam_agent.geometry import quat_to_matrix, rot_z, yaw_of
from flycam_world.core.quadrotor import (
    Quadrotor,
    TrackingSetpoint,
    configure_physics,
    physics_period,
    rotations_of_quaternions,
    run_control_step,
    substeps_for_rate,
)
from flycam_world.core.se3 import (
    QuadrotorParams,
    RigidBodyState,
    allocation_matrix,
    desired_rotation,
    desired_rotation_and_rate,
    desired_rotation_and_rate_batch,
    limit_wrench,
    limit_wrench_batch,
    mix,
    se3_control,
    se3_control_batch,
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


# ------------------------------------------------------------------------------------------
# The batch (vectorised) controller against the per-drone functions: exact equality.

BATCH_PARAMS = [
    QuadrotorParams(),
    QuadrotorParams(configuration="x"),
    QuadrotorParams(desired_rate_feedforward=False),
]


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.array([quat_to_matrix(q) for q in rng.normal(size=(n, 4))])


def _random_controller_inputs(rng: np.random.Generator, n: int, params: QuadrotorParams) -> dict[str, np.ndarray]:
    """Random states and goals, position errors from 1 cm to 30 m, and the degenerate cases in the first rows."""
    position = rng.normal(scale=5.0, size=(n, 3))
    rotation = _random_rotations(rng, n)
    error_scale = rng.choice([0.01, 1.0, 30.0], size=(n, 1))
    inputs = {
        "position": position,
        "velocity": rng.normal(scale=3.0, size=(n, 3)),
        "rotation": rotation,
        "angular_velocity": rng.normal(scale=2.0, size=(n, 3)),
        "goal_position": position + rng.normal(size=(n, 3)) * error_scale,
        "goal_velocity": rng.normal(scale=3.0, size=(n, 3)),
        "goal_accel": rng.normal(scale=2.0, size=(n, 3)),
        "b1_desired": rng.normal(size=(n, 3)),
    }
    # row 0: zero heading -> fallback to the body x axis
    inputs["b1_desired"][0] = 0.0
    # rows 1-3: no error, a_d = -g e3: the commanded force is exactly zero (b3_d = e3, no rate)
    for row in (1, 2, 3):
        inputs["goal_position"][row] = inputs["position"][row]
        inputs["goal_velocity"][row] = inputs["velocity"][row]
        inputs["goal_accel"][row] = [0.0, 0.0, -params.gravity]
    # row 2: ... and the heading along b3_d = e3 -> body x; row 3: body x up too -> world x
    inputs["b1_desired"][2] = [0.0, 0.0, 2.0]
    inputs["b1_desired"][3] = [0.0, 0.0, 1.0]
    inputs["rotation"][3] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    # row 4: force along world x, heading and body x along it -> world y, the last fallback
    inputs["goal_position"][4] = inputs["position"][4]
    inputs["goal_velocity"][4] = inputs["velocity"][4]
    inputs["goal_accel"][4] = [3.0, 0.0, -params.gravity]
    inputs["b1_desired"][4] = [1.0, 0.0, 0.0]
    inputs["rotation"][4] = np.eye(3)
    return inputs


@pytest.mark.parametrize("params", BATCH_PARAMS, ids=["plus", "x", "no-feedforward"])
def test_batch_controller_equals_per_drone_bit_for_bit(params: QuadrotorParams) -> None:
    """se3_control_batch row i == se3_control of drone i, exactly, measured and predicted accelerations mixed."""
    rng = np.random.default_rng(20240512)
    n = 600
    inputs = _random_controller_inputs(rng, n, params)
    acceleration = rng.normal(scale=4.0, size=(n, 3))
    known = rng.random(n) < 0.6
    thrust, moment = se3_control_batch(**inputs, params=params, acceleration=acceleration, acceleration_known=known)
    expected_thrust = np.empty(n)
    expected_moment = np.empty((n, 3))
    for i in range(n):
        state = RigidBodyState(
            inputs["position"][i], inputs["velocity"][i], inputs["rotation"][i], inputs["angular_velocity"][i]
        )
        expected_thrust[i], expected_moment[i] = se3_control(
            state,
            inputs["goal_position"][i],
            inputs["goal_velocity"][i],
            inputs["goal_accel"][i],
            inputs["b1_desired"][i],
            params,
            acceleration=acceleration[i] if known[i] else None,
        )
    np.testing.assert_array_equal(thrust, expected_thrust)
    np.testing.assert_array_equal(moment, expected_moment)
    # all rows measured, and none (the model's prediction everywhere)
    for accel, mask in ((acceleration, None), (None, None)):
        thrust_b, moment_b = se3_control_batch(**inputs, params=params, acceleration=accel, acceleration_known=mask)
        for i in (0, 1, 4, 17, n - 1):
            state = RigidBodyState(
                inputs["position"][i], inputs["velocity"][i], inputs["rotation"][i], inputs["angular_velocity"][i]
            )
            f_i, m_i = se3_control(
                state,
                inputs["goal_position"][i],
                inputs["goal_velocity"][i],
                inputs["goal_accel"][i],
                inputs["b1_desired"][i],
                params,
                acceleration=None if accel is None else accel[i],
            )
            assert thrust_b[i] == f_i
            np.testing.assert_array_equal(moment_b[i], m_i)


def test_batch_desired_rotation_equals_per_drone_with_every_fallback() -> None:
    rng = np.random.default_rng(8)
    n = 200
    b3 = rng.normal(size=(n, 3))
    b3 /= np.linalg.norm(b3, axis=1)[:, None]
    b3_rate = rng.normal(size=(n, 3))
    heading = rng.normal(size=(n, 3))
    fallback = rng.normal(size=(n, 3))
    heading[0] = 0.0  # -> fallback
    heading[1], fallback[1] = b3[1] * 3.0, b3[1]  # -> world x
    b3[2] = [1.0, 0.0, 0.0]
    heading[2], fallback[2] = [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]  # -> world y
    r_d, r_rate = desired_rotation_and_rate_batch(b3, b3_rate, heading, fallback)
    for i in range(n):
        expected, expected_rate = desired_rotation_and_rate(b3[i], b3_rate[i], heading[i], fallback[i])
        np.testing.assert_array_equal(r_d[i], expected)
        np.testing.assert_array_equal(r_rate[i], expected_rate)
    np.testing.assert_array_equal(r_d[2][:, 0], [0.0, 1.0, 0.0])  # b1c along world y: the last fallback was used
    with pytest.raises(ValueError, match=r"rows \[0\] is not a unit direction"):
        desired_rotation_and_rate_batch(np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), np.ones((1, 3)))


@pytest.mark.parametrize("configuration", ["+", "x"])
def test_batch_rotor_limits_equal_per_drone_saturation_included(configuration: str) -> None:
    """limit_wrench_batch == limit_wrench row by row on demands that clip thrust, scale roll/pitch and clip yaw."""
    params = QuadrotorParams(configuration=configuration)
    rng = np.random.default_rng(77)
    n = 2000
    f_max = params.rotor_max_thrust
    thrust = rng.uniform(-50.0, 5.0 * f_max, size=n)
    moment = rng.normal(size=(n, 3)) * rng.choice([0.01, 0.3, 5.0], size=(n, 3))
    thrust[:3] = [0.0, 4.0 * f_max, -0.0]  # the limits themselves
    thrust[3:6] = params.weight  # hover with yaw demands only
    moment[3:6] = [[0.0, 0.0, 5.0], [0.0, 0.0, -5.0], [0.0, 0.0, 0.01]]
    f_b, m_b, rotors_b = limit_wrench_batch(thrust, moment, params)
    expected = [limit_wrench(float(thrust[i]), moment[i], params) for i in range(n)]
    np.testing.assert_array_equal(f_b, [e[0] for e in expected])
    np.testing.assert_array_equal(m_b, np.array([e[1] for e in expected]))
    np.testing.assert_array_equal(rotors_b, np.array([e[2] for e in expected]))
    # every branch of the desaturation was exercised
    thrust_clipped = (thrust < 0.0) | (thrust > 4.0 * f_max)
    tilt_scaled = ~thrust_clipped & np.any(np.abs(m_b[:, :2] - moment[:, :2]) > 1e-9, axis=1)
    yaw_clipped = ~thrust_clipped & ~tilt_scaled & (np.abs(m_b[:, 2]) < np.abs(moment[:, 2]) - 1e-9)
    untouched = np.all(np.abs(m_b - moment) < 1e-9, axis=1) & (np.abs(f_b - thrust) < 1e-9)
    at_limits = np.any((rotors_b == 0.0) | (rotors_b == f_max), axis=1)
    for name, rows in (("thrust", thrust_clipped), ("tilt", tilt_scaled), ("yaw", yaw_clipped),
                       ("none", untouched), ("rotor at a limit", at_limits)):
        assert rows.sum() >= 20, f"only {rows.sum()} rows with {name} desaturation"


def test_batch_functions_reject_bad_input() -> None:
    params = QuadrotorParams()
    good = _random_controller_inputs(np.random.default_rng(1), 6, params)
    with pytest.raises(ValueError, match=r"rotation must have shape \(6, 3, 3\)"):
        se3_control_batch(**{**good, "rotation": good["rotation"][:, :2]}, params=params)
    with pytest.raises(ValueError, match=r"position must have shape \(N, 3\)"):
        se3_control_batch(**{**good, "position": good["position"][0]}, params=params)
    bad = good["velocity"].copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"velocity must be finite; rows \[4\]"):
        se3_control_batch(**{**good, "velocity": bad}, params=params)
    with pytest.raises(ValueError, match="acceleration is None"):
        se3_control_batch(**good, params=params, acceleration_known=np.ones(6, dtype=bool))
    with pytest.raises(ValueError, match="acceleration_known must be a bool array"):
        se3_control_batch(**good, params=params, acceleration=np.zeros((6, 3)), acceleration_known=np.ones(6))
    with pytest.raises(ValueError, match=r"thrust must have shape \(N,\)"):
        limit_wrench_batch(np.ones((2, 2)), np.zeros((2, 3)), params)
    with pytest.raises(ValueError, match="thrust must be finite"):
        limit_wrench_batch(np.array([1.0, np.inf]), np.zeros((2, 3)), params)
    with pytest.raises(ValueError, match=r"moment must have shape \(2, 3\)"):
        limit_wrench_batch(np.ones(2), np.zeros((3, 3)), params)
    empty_f, empty_m, empty_r = limit_wrench_batch(np.zeros(0), np.zeros((0, 3)), params)
    assert empty_f.shape == (0,) and empty_m.shape == (0, 3) and empty_r.shape == (0, 4)


def test_rotations_of_quaternions_equal_quat_to_matrix() -> None:
    quaternions = np.random.default_rng(4).normal(scale=3.0, size=(500, 4))  # not normalised
    rotations = rotations_of_quaternions(quaternions)
    for q, rotation in zip(quaternions, rotations, strict=True):
        np.testing.assert_array_equal(rotation, quat_to_matrix(q))
    with pytest.raises(ValueError, match=r"rows \[1\] are not finite non-zero rotations"):
        rotations_of_quaternions(np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"shape \(N, 4\)"):
        rotations_of_quaternions(np.zeros(4))


def _fly_pair(vectorised: bool, configuration: str, wind: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Five drones: two fly alone first, then all five through steps, jumps and turns that saturate the rotors."""
    cid = p.connect(p.DIRECT)
    try:
        configure_physics(cid, physics_period(DK, SUBSTEPS))
        params = QuadrotorParams(configuration=configuration)
        starts = [np.array([3.0 * i, -2.0 * i, 10.0 + i]) for i in range(5)]
        drones = [
            Quadrotor(cid, params, position=s, yaw=0.4 * i, velocity=np.array([1.0, 0.5 * i, 0.0]))
            for i, s in enumerate(starts)
        ]
        rng = np.random.default_rng(31)
        states, rotors = [], []
        for k in range(40):
            jump = rng.normal(scale=4.0, size=(5, 3)) if k % 10 == 0 else np.zeros((5, 3))
            setpoints = [
                TrackingSetpoint(
                    position=starts[i] + jump[i] + np.array([0.5 * k * DK, 0.0, 0.0]),
                    velocity=np.array([0.5, 0.0, 0.0]),
                    heading=rot_z(0.4 * i + (2.5 if k >= 20 else 0.0))[:, 0],
                    acceleration=np.array([0.0, 0.3 * (i - 2), 0.0]) if k < 30 else None,
                )
                for i in range(5)
            ]
            # the first steps only drones 0 and 1 fly (the others keep still at their start), so the
            # later steps mix drones with and without a measured acceleration
            active = 2 if k < 2 else 5
            run_control_step(cid, drones[:active], setpoints[:active], control_period=DK, physics_substeps=SUBSTEPS,
                             wind_force=wind, vectorised=vectorised)
            if active == 5 or k == 0:
                for d in drones[:active]:
                    s = d.state()
                    states.append(np.concatenate([s.position, s.velocity, s.rotation.ravel(), s.angular_velocity]))
                    rotors.append(d.last_rotor_thrusts.copy())
        return states, rotors
    finally:
        p.disconnect(physicsClientId=cid)


@pytest.mark.parametrize(("configuration", "wind"), [("+", (0.0, 0.0, 0.0)), ("x", (1.5, -2.0, 0.4))])
def test_vectorised_control_step_equals_per_drone(configuration: str, wind: tuple[float, float, float]) -> None:
    """run_control_step: the same states and rotor thrusts bit for bit, vectorised or drone by drone."""
    per_drone = _fly_pair(False, configuration, np.array(wind))
    vectorised = _fly_pair(True, configuration, np.array(wind))
    for a, b in zip(per_drone[0], vectorised[0], strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(per_drone[1], vectorised[1], strict=True):
        np.testing.assert_array_equal(a, b)
    f_max = QuadrotorParams().rotor_max_thrust
    saturated = [r for r in per_drone[1] if np.any((r == 0.0) | (r == f_max))]
    assert len(saturated) >= 5, "the jumps should have saturated rotors"


def test_vectorised_control_step_with_mixed_params_flies_one_by_one() -> None:
    """Drones with different parameters cannot share a batch; they still get the per-drone result."""
    finals = []
    for vectorised in (False, True):
        cid = p.connect(p.DIRECT)
        try:
            configure_physics(cid, physics_period(DK, SUBSTEPS))
            drones = [
                Quadrotor(cid, QuadrotorParams(), position=np.array([0.0, 0.0, 10.0])),
                Quadrotor(cid, QuadrotorParams(mass=2.0), position=np.array([5.0, 0.0, 10.0])),
            ]
            sp = [TrackingSetpoint(position=np.array([1.0, 1.0, 11.0]), velocity=np.zeros(3), heading=np.ones(3))] * 2
            for _ in range(5):
                run_control_step(cid, drones, sp, control_period=DK, physics_substeps=SUBSTEPS, vectorised=vectorised)
            finals.append(np.array([d.state().position for d in drones]))
        finally:
            p.disconnect(physicsClientId=cid)
    np.testing.assert_array_equal(finals[0], finals[1])
