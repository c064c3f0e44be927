"""AgentConfig and the FlyingCamera step machine (flycam_agent.core.agent)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flycam_agent.core.agent import AgentConfig, FlyingCamera, GoalResult, StepPhase
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.formation import GoalBranch, ring_neighbours
from flycam_agent.core.noise import DetectionStatus
from flycam_agent.geometry import focal_length_px, look_at_optical, matrix_to_quat, project_points, rot_z

N = 6
L = 15.0
A = 10.0
W = 100
DT = 0.04
LEVEL = (0.0, 0.0, 0.0, 1.0)
FOCAL = focal_length_px(W, math.pi / 5)


def start_positions(n: int = N) -> np.ndarray:
    """x_i(0) [m, world ENU] of SPEC 2, row i-1 for drone i."""
    angles = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([L * np.cos(angles), L * np.sin(angles), np.full(n, A)])


def make_agent(agent_id: int = 1, config: AgentConfig | None = None, seed: int = 0, n: int = N) -> FlyingCamera:
    pos = start_positions(n)[agent_id - 1]
    mounting = look_at_optical(pos, np.zeros(3))  # level body with yaw 0: body = world axes
    return FlyingCamera(config or AgentConfig(), agent_id, ring_neighbours(n, agent_id), mounting, seed)


def relative(agent: FlyingCamera, positions: np.ndarray) -> dict[int, np.ndarray]:
    i = agent.agent_id
    return {j: positions[j - 1] - positions[i - 1] for j in agent.neighbour_ids}


def run_step(agent: FlyingCamera, k: int, positions: np.ndarray, velocity: np.ndarray) -> GoalResult:
    """One step where every neighbour shares ``velocity`` [m/s] and the target is centred."""
    agent.predict(k, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(0.0, 0.0))
    shares = {j: velocity for j in agent.neighbour_ids}
    agent.consensus(k, shares)
    i = agent.agent_id
    return agent.decide(
        k,
        position_odom=positions[i - 1] - start_positions()[i - 1],
        relative_positions=relative(agent, positions),
        consensus=shares,
    )


# ----------------------------------------------------------------------------- AgentConfig
def test_config_defaults_follow_spec() -> None:
    cfg = AgentConfig()
    assert (cfg.alpha, cfg.tau_a, cfg.epsilon, cfg.sigma_m) == (0.05, 4, 0.1, 50.0)
    assert (cfg.noise_pn, cfg.miss_pm, cfg.image_size, cfg.heading_mode) == (0.0, 0.0, 100, "goal")
    assert (cfg.control_period, cfg.start_velocity) == (0.04, (2.0, 0.0, 0.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.alpha = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": -0.01}, r"alpha.*-0\.01"),
        ({"tau_a": 0}, r"tau_a.*0"),
        ({"tau_a": 2.0}, r"tau_a.*2\.0"),
        ({"miss_pm": 1.5}, r"miss_pm.*1\.5"),
        ({"noise_pn": -0.1}, r"noise_pn"),
        ({"heading_mode": "yaw"}, r"heading_mode.*'yaw'"),
        ({"image_size": 0}, r"image_size.*0"),
        ({"epsilon": -1.0}, r"epsilon"),
        ({"sigma_m": 0.0}, r"sigma_m"),
        ({"control_period": 0.0}, r"control_period"),
        ({"alpha": math.nan}, r"alpha.*nan"),
        ({"start_velocity": (1.0, 0.0)}, r"start_velocity"),
        ({"start_velocity": (1.0, 0.0, 0.5)}, r"start_velocity.*vertical"),
        ({"start_velocity": (math.inf, 0.0, 0.0)}, r"start_velocity"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AgentConfig(**kwargs)  # type: ignore[arg-type]


def test_config_normalises_start_velocity() -> None:
    cfg = AgentConfig(start_velocity=[1, 2, 0])  # type: ignore[arg-type]
    assert cfg.start_velocity == (1.0, 2.0, 0.0)
    assert isinstance(cfg.start_velocity, tuple)


# ----------------------------------------------------------------------------- construction
@pytest.mark.parametrize(
    ("agent_id", "neighbours", "mounting", "seed", "match"),
    [
        (1, (1, 2), np.eye(3), 0, "own neighbour"),
        (1, (2, 2), np.eye(3), 0, "unique"),
        (-1, (2, 3), np.eye(3), 0, "agent_id"),
        (1, (2, 3), 2 * np.eye(3), 0, "camera_mounting"),
        (1, (2, 3), np.diag([1.0, 1.0, -1.0]), 0, "camera_mounting"),
        (1, (2, 3), np.eye(3), -5, "seed"),
    ],
)
def test_constructor_rejects(
    agent_id: int, neighbours: tuple[int, ...], mounting: np.ndarray, seed: int, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        FlyingCamera(AgentConfig(), agent_id, neighbours, mounting, seed)


# ----------------------------------------------------------------------------- one step
def test_centred_formation_step_is_exact() -> None:
    """Target centred everywhere, everyone at 2 m/s: the goal is x(k-1) + v dk on the circle rule."""
    agent = make_agent(1)
    pred = agent.predict(0, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(0.0, 0.0))
    assert pred.status == DetectionStatus.DETECTED
    assert np.array_equal(pred.predicted_velocity, [2.0, 0.0, 0.0])
    v = agent.consensus(0, {6: pred.predicted_velocity, 2: pred.predicted_velocity})
    assert np.array_equal(v, [2.0, 0.0, 0.0])
    positions = start_positions()
    goal = agent.decide(
        0, position_odom=np.zeros(3), relative_positions=relative(agent, positions), consensus={6: v, 2: v}
    )
    assert goal.branch == GoalBranch.CIRCLE
    assert goal.neighbours_used == (6, 2)
    assert np.allclose(goal.position, [2.0 * DT, 0.0, 0.0], atol=1e-9)
    assert np.allclose(goal.candidate, [2.0 * DT, 0.0, 0.0])
    assert goal.e_ij == pytest.approx(0.0, abs=1e-12) and goal.e_iq == pytest.approx(0.0, abs=1e-12)
    assert np.array_equal(goal.feedforward_velocity, v)
    assert np.allclose(goal.heading, [1.0, 0.0, 0.0])
    assert agent.reference_distances == pytest.approx({6: L, 2: L})  # hexagon side = radius
    assert np.array_equal(agent.velocity, v)
    assert (agent.next_step, agent.phase) == (1, StepPhase.PREDICT)


def test_consensus_excludes_self_and_handles_missing() -> None:
    agent = make_agent(1)
    agent.predict(0, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(30.0, 0.0))
    with pytest.raises(ValueError, match=r"id 1, which is not a neighbour"):
        agent.consensus(0, {1: np.zeros(3), 2: np.zeros(3)})
    assert np.array_equal(agent.consensus(0, {2: np.array([1.0, 1.0, 0.0])}), [1.0, 1.0, 0.0])

    other = make_agent(1)
    pred = other.predict(0, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(30.0, 0.0))
    assert np.array_equal(other.consensus(0, {}), pred.predicted_velocity)  # no share: own v'


def test_predict_from_image_and_status() -> None:
    agent = make_agent(1)
    image = np.full((W, W, 3), 100, dtype=np.uint8)
    image[58:63, 68:73] = (255, 0, 0)  # centroid pixel (70, 60): u = 20.5, v = 10.5
    pred = agent.predict(0, attitude_xyzw=LEVEL, image=image)
    assert pred.status == DetectionStatus.DETECTED
    assert (pred.u, pred.v, pred.pixel_count) == (20.5, 10.5, 25)
    m = 1.0 - math.exp(-0.5 * (20.5**2 + 10.5**2) / 50.0)
    assert (pred.a_x, pred.a_y) == pytest.approx((m, m))
    # drone 1 at (15, 0, 10) looks towards -x: image right = +y, image down (ground) = +x
    assert np.allclose(pred.h_x, [0.0, 1.0, 0.0]) and np.allclose(pred.h_y, [1.0, 0.0, 0.0])
    assert np.allclose(pred.predicted_velocity, [2.0 + 0.05 * m, 0.05 * m, 0.0])

    blind = make_agent(2)
    out = blind.predict(0, attitude_xyzw=LEVEL, image=np.full((W, W, 3), 100, dtype=np.uint8))
    assert out.status == DetectionStatus.NOT_VISIBLE and out.pixel_count == 0
    assert np.array_equal(out.predicted_velocity, [2.0, 0.0, 0.0])


def test_predict_input_errors_leave_state_unchanged() -> None:
    agent = make_agent(1)
    ok = TargetDetection.from_projection(0.0, 0.0)
    with pytest.raises(ValueError, match="exactly one"):
        agent.predict(0, attitude_xyzw=LEVEL)
    with pytest.raises(ValueError, match="exactly one"):
        agent.predict(0, attitude_xyzw=LEVEL, detection=ok, image=np.zeros((W, W, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="attitude_xyzw"):
        agent.predict(0, attitude_xyzw=(0.0, 0.0, math.nan, 1.0), detection=ok)
    with pytest.raises(ValueError, match="shape"):
        agent.predict(0, attitude_xyzw=(0.0, 0.0, 1.0), detection=ok)
    with pytest.raises(ValueError, match="100x100"):
        agent.predict(0, attitude_xyzw=LEVEL, image=np.zeros((64, 64, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        agent.predict(0, attitude_xyzw=LEVEL, image=np.zeros((W, W, 3)))
    assert (agent.next_step, agent.phase, agent.takeoff_heading) == (0, StepPhase.PREDICT, None)
    agent.predict(0, attitude_xyzw=LEVEL, detection=ok)
    assert agent.phase == StepPhase.CONSENSUS


def test_decide_input_errors() -> None:
    agent = make_agent(1)
    agent.predict(0, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(0.0, 0.0))
    agent.consensus(0, {})
    rel = relative(agent, start_positions())
    with pytest.raises(ValueError, match="position_odom"):
        agent.decide(0, position_odom=(0.0, math.inf, 0.0), relative_positions=rel, consensus={})
    with pytest.raises(ValueError, match=r"relative_positions\[2\].*shape"):
        agent.decide(0, position_odom=np.zeros(3), relative_positions={2: np.zeros(2)}, consensus={})
    with pytest.raises(ValueError, match="id 4, which is not a neighbour"):
        agent.decide(0, position_odom=np.zeros(3), relative_positions=rel, consensus={4: np.zeros(3)})
    with pytest.raises(ValueError, match=r"consensus\[2\].*finite"):
        agent.decide(0, position_odom=np.zeros(3), relative_positions=rel, consensus={2: [math.nan, 0.0, 0.0]})
    assert agent.phase == StepPhase.DECIDE and agent.reference_distances == {}
    goal = agent.decide(0, position_odom=np.zeros(3), relative_positions=rel, consensus={2: np.array([2.0, 0, 0])})
    assert goal.branch == GoalBranch.NO_NEIGHBOURS  # only one neighbour's v_j arrived
    assert goal.neighbours_used == ()
    assert np.allclose(goal.position, [0.08, 0.0, 0.0])


# ----------------------------------------------------------------------------- step order
def test_step_order_violations_raise() -> None:
    agent = make_agent(1)
    det = TargetDetection.from_projection(0.0, 0.0)
    rel = relative(agent, start_positions())
    with pytest.raises(ValueError, match=r"consensus\(step=0\) out of order: expected predict\(step=0\)"):
        agent.consensus(0, {})
    with pytest.raises(ValueError, match="out of order"):
        agent.decide(0, position_odom=np.zeros(3), relative_positions=rel, consensus={})
    with pytest.raises(ValueError, match=r"predict\(step=1\) out of order"):
        agent.predict(1, attitude_xyzw=LEVEL, detection=det)  # steps start at 0
    agent.predict(0, attitude_xyzw=LEVEL, detection=det)
    with pytest.raises(ValueError, match="expected consensus"):
        agent.predict(0, attitude_xyzw=LEVEL, detection=det)  # twice
    with pytest.raises(ValueError, match=r"expected consensus\(step=0\)"):
        agent.consensus(1, {})  # future step
    agent.consensus(0, {})
    with pytest.raises(ValueError, match="expected decide"):
        agent.consensus(0, {})
    agent.decide(0, position_odom=np.zeros(3), relative_positions=rel, consensus={})
    with pytest.raises(ValueError, match=r"expected predict\(step=1\)"):
        agent.predict(0, attitude_xyzw=LEVEL, detection=det)  # stale
    with pytest.raises(ValueError, match=r"expected predict\(step=1\)"):
        agent.predict(2, attitude_xyzw=LEVEL, detection=det)  # skipped
    with pytest.raises(ValueError, match="integer"):
        agent.predict(1.0, attitude_xyzw=LEVEL, detection=det)  # type: ignore[arg-type]
    agent.predict(1, attitude_xyzw=LEVEL, detection=det)
    assert (agent.next_step, agent.phase) == (1, StepPhase.CONSENSUS)


# ----------------------------------------------------------------------------- reference data
def test_reference_distances_and_altitude_come_from_step_0() -> None:
    agent = make_agent(1)
    positions = start_positions()
    run_step(agent, 0, positions, np.array([2.0, 0.0, 0.0]))
    moved = positions.copy()
    moved[1] += np.array([3.0, 0.0, 0.0])  # neighbour 2 moved away
    moved[0, 2] += 0.5  # and drone 1 climbed 0.5 m
    goal = run_step(agent, 1, moved, np.array([2.0, 0.0, 0.0]))
    assert agent.reference_distances == pytest.approx({6: L, 2: L})
    assert goal.position[2] == pytest.approx(0.0)  # hold_altitude: the take-off odometry z
    assert goal.candidate[2] == pytest.approx(0.5)  # Eq. 6 as written

    free = make_agent(1, AgentConfig(hold_altitude=False))
    run_step(free, 0, positions, np.array([2.0, 0.0, 0.0]))
    assert run_step(free, 1, moved, np.array([2.0, 0.0, 0.0])).position[2] == pytest.approx(0.5)


# ----------------------------------------------------------------------------- heading modes
def test_heading_hold_never_changes() -> None:
    agent = make_agent(1, AgentConfig(heading_mode="hold"))
    first_yaw = math.radians(30.0)
    positions = start_positions()
    for k, yaw in enumerate([first_yaw, 1.0, -2.0, 0.3]):
        agent.predict(k, attitude_xyzw=matrix_to_quat(rot_z(yaw)), detection=TargetDetection.from_projection(0.0, 0.0))
        shares = {2: np.array([0.0, -3.0, 0.0]), 6: np.array([1.0, 2.0, 0.0])}
        agent.consensus(k, shares)
        goal = agent.decide(
            k, position_odom=np.zeros(3), relative_positions=relative(agent, positions), consensus=shares
        )
        assert np.allclose(goal.heading, [math.cos(first_yaw), math.sin(first_yaw), 0.0])


def test_heading_goal_keeps_previous_for_tiny_moves() -> None:
    agent = make_agent(1, AgentConfig(heading_mode="goal", start_velocity=(0.0, 0.0, 0.0)))
    yaw = math.radians(-45.0)
    agent.predict(0, attitude_xyzw=matrix_to_quat(rot_z(yaw)), detection=TargetDetection.from_projection(0.0, 0.0))
    agent.consensus(0, {2: np.zeros(3), 6: np.zeros(3)})
    goal = agent.decide(
        0, position_odom=np.zeros(3), relative_positions=relative(agent, start_positions()), consensus={}
    )
    assert np.linalg.norm(goal.position[:2]) < 1e-3  # no move: Eq. 10 undefined
    assert np.allclose(goal.heading, [math.cos(yaw), math.sin(yaw), 0.0])  # the take-off heading
    goal = run_step(agent, 1, start_positions(), np.array([0.0, 1.0, 0.0]))
    assert np.allclose(goal.heading, [0.0, 1.0, 0.0])
    goal = run_step(agent, 2, start_positions(), np.zeros(3))
    assert np.allclose(goal.heading, [0.0, 1.0, 0.0])  # tiny move again: previous heading


def test_heading_velocity_follows_v() -> None:
    agent = make_agent(1, AgentConfig(heading_mode="velocity"))
    goal = run_step(agent, 0, start_positions(), np.array([1.0, -1.0, 0.0]))
    assert np.allclose(goal.heading, [math.sqrt(0.5), -math.sqrt(0.5), 0.0])
    goal = run_step(agent, 1, start_positions(), np.array([0.0, 0.0002, 0.0]))
    assert np.allclose(goal.heading, [math.sqrt(0.5), -math.sqrt(0.5), 0.0])  # too slow: keep


# ----------------------------------------------------------------------------- determinism
def _noisy_run(seed: int, agent_id: int = 1) -> list[tuple[float, ...]]:
    cfg = AgentConfig(noise_pn=0.05, miss_pm=0.3)
    agent = make_agent(agent_id, cfg, seed=seed)
    positions = start_positions()
    rng = np.random.default_rng(99)  # the same scripted inputs for every run
    out: list[tuple[float, ...]] = []
    for k in range(30):
        u, v = rng.uniform(-30.0, 30.0, size=2)
        pred = agent.predict(k, attitude_xyzw=LEVEL, detection=TargetDetection.from_projection(u, v))
        shares = {j: np.array([2.0, 0.0, 0.0]) + rng.normal(0.0, 0.1, size=3) for j in agent.neighbour_ids}
        v_i = agent.consensus(k, shares)
        goal = agent.decide(
            k,
            position_odom=rng.normal(0.0, 0.05, size=3),
            relative_positions=relative(agent, positions + rng.normal(0.0, 0.05, size=positions.shape)),
            consensus=shares,
        )
        out.append((pred.u, pred.v, float(pred.status), *pred.predicted_velocity, *v_i, *goal.position, *goal.heading))
    return out


def test_two_agents_same_inputs_identical_outputs() -> None:
    a = np.array(_noisy_run(seed=5))
    b = np.array(_noisy_run(seed=5))
    assert np.isnan(a).any() and (a[:, 2] == float(DetectionStatus.DETECTED)).any()
    assert np.array_equal(a, b, equal_nan=True)  # bit-identical
    assert not np.array_equal(a, np.array(_noisy_run(seed=6)), equal_nan=True)
    assert not np.array_equal(a, np.array(_noisy_run(seed=5, agent_id=2)), equal_nan=True)


# ----------------------------------------------------------------------------- closed loop
def test_kinematic_formation_follows_a_faster_target() -> None:
    """N = 6 drones placed on their goals each step (no dynamics), heading "hold", LT target at 3 m/s.

    Signs of Eq. 2-4 and frames of Eq. 6: the formation must speed up from 2 m/s towards 3 m/s,
    keep the target in every image and keep its shape.
    """
    cfg = AgentConfig(heading_mode="hold")
    origins = start_positions()
    agents = [make_agent(i, cfg) for i in range(1, N + 1)]
    positions = origins.copy()
    target = np.zeros(3)
    target_velocity = np.array([3.0, 0.0, 0.0])
    seen_min = N
    speeds = []
    side_errors = []
    for k in range(200):
        preds = {}
        seen = 0
        for agent in agents:
            i = agent.agent_id
            uv, _ = project_points(target, positions[i - 1], agent.camera_mounting, FOCAL)
            det = TargetDetection.from_projection(uv[0, 0], uv[0, 1], image_size=W)
            seen += det.detected
            preds[i] = agent.predict(k, attitude_xyzw=LEVEL, detection=det).predicted_velocity
        seen_min = min(seen_min, seen)
        shared = {a.agent_id: a.consensus(k, {j: preds[j] for j in a.neighbour_ids}) for a in agents}
        new_positions = positions.copy()
        for agent in agents:
            i = agent.agent_id
            goal = agent.decide(
                k,
                position_odom=positions[i - 1] - origins[i - 1],
                relative_positions=relative(agent, positions),
                consensus={j: shared[j] for j in agent.neighbour_ids},
            )
            new_positions[i - 1] = goal.position + origins[i - 1]
        speeds.append(float(np.mean(np.linalg.norm(new_positions - positions, axis=1))) / DT)
        positions = new_positions
        sides = np.linalg.norm(positions - np.roll(positions, -1, axis=0), axis=1)
        side_errors.append(float(np.mean(np.abs(sides - L))))
        target = target + target_velocity * DT
    assert seen_min == N
    assert speeds[0] == pytest.approx(2.0)
    assert 2.7 < float(np.mean(speeds[-20:])) < 3.4
    assert max(side_errors) < 0.5
    centre_offset = positions.mean(axis=0)[:2] - target[:2]
    assert float(np.linalg.norm(centre_offset)) < 2.0
    assert np.allclose(positions[:, 2], A)


def test_predict_uses_the_mount_report_of_the_step() -> None:
    """A stabilised mount reports R_bc(k) with each step: the image axes of Eq. 4 come from the odometry
    attitude times that report (not from the take-off mounting), so a tilted body behind a locked
    gimbal pushes along the same ground directions as a level one."""
    pos = start_positions()[0]
    r_wc = look_at_optical(pos, np.zeros(3))
    level = make_agent()
    held = make_agent()
    stale = make_agent()
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.2), -math.sin(0.2)], [0.0, math.sin(0.2), math.cos(0.2)]])
    body = rot_z(0.4) @ tilt
    seen = TargetDetection.from_projection(6.0, 8.0)
    expected = level.predict(0, attitude_xyzw=LEVEL, detection=seen)
    got = held.predict(0, attitude_xyzw=matrix_to_quat(body), detection=seen, camera_mounting=body.T @ r_wc)
    wrong = stale.predict(0, attitude_xyzw=matrix_to_quat(body), detection=seen)  # the take-off mounting
    np.testing.assert_allclose(got.h_x, expected.h_x, atol=1e-12)
    np.testing.assert_allclose(got.h_y, expected.h_y, atol=1e-12)
    np.testing.assert_allclose(got.predicted_velocity, expected.predicted_velocity, atol=1e-12)
    assert np.linalg.norm(wrong.h_x - expected.h_x) > 0.3
    with pytest.raises(ValueError, match="camera_mounting"):
        make_agent().predict(0, attitude_xyzw=LEVEL, detection=seen, camera_mounting=2.0 * np.eye(3))
