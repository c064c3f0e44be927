"""One flying camera's decision logic (SPEC 2-4): the per-drone state machine of a control step.

A control step k has three rounds, with messages exchanged between them in the distributed system:

1. ``predict``: image (or exact projection) -> detection -> noise model -> Eq. 1-4 -> v'_i(k).
2. ``consensus``: the neighbours' v'_j(k) -> Eq. 5 -> v_i(k).
3. ``decide``: odometry position, proximity readings r_ij and the neighbours' v_j(k) -> Eq. 6-10
   -> goal x_g,i (odometry frame), heading b1_g and the feed-forward velocity v_i(k).

The rounds must come in this order with the same step index, and steps are consecutive from 0;
anything else raises ``ValueError`` without changing the state (the ROS node relies on this to
reject stale or future input). All state lives in the object; two objects fed the same inputs
give bit-identical outputs.

Choices (see the method docstrings): missing neighbour shares are left out of the means and of the
circle rule; d_ij(0) is the horizontal |r_ij| of the first proximity reading of neighbour j
(step 0 in a healthy run); with ``hold_altitude`` the goal's z is the odometry z of step 0.

Pure numpy (+ OpenCV for the detection): no rclpy, no message types.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from flycam_agent.common.geometry import FloatArray, quat_to_matrix
from flycam_agent.common.params import BOUNDS, check, gain_alpha_max_problem
from flycam_agent.core.checks import as_quaternion, as_rotation, as_vector3
from flycam_agent.core.detection import TargetDetection, detect_target
from flycam_agent.core.extensions import (
    GainSchedule,
    LostTargetMemory,
    blackout_active,
    gated_push,
    ungated_push,
)
from flycam_agent.core.formation import (
    GoalBranch,
    candidate_goal,
    consensus_velocity,
    goal_heading,
    neighbour_candidate,
    select_goal,
    velocity_heading,
)
from flycam_agent.core.noise import DetectionNoise, DetectionStatus, NoisyDetection
from flycam_agent.core.robust import RobustTracking, self_weighted_consensus
from flycam_agent.core.thrust import ThrustResult, VisionThrust, horizontal_unit

__all__ = ["AgentConfig", "FlyingCamera", "GoalResult", "PredictResult", "StepPhase"]

_DEFAULT_HEADING = (1.0, 0.0, 0.0)
"""Take-off heading used when the body x axis of the first attitude is vertical (ENU x)."""


@dataclass(frozen=True)
class AgentConfig:
    """Parameters of one agent (SPEC defaults).

    Attributes:
        alpha: thrust amplification of Eq. 4 [m/s per step], >= 0.
        tau_a: history of Eq. 3 [steps], integer >= 1.
        epsilon: separation tolerance of Eq. 8 [m], >= 0.
        sigma_m: Sigma_m = diag(sigma_m, sigma_m) of Eq. 1 [px^2], > 0.
        noise_pn: detection noise p_n in [0, 1]; sigma_n = p_n * image_size [px].
        miss_pm: missed-detection probability p_m per frame, in [0, 1].
        image_size: image side W = H [px], integer > 0.
        heading_mode: "goal" (Eq. 10), "velocity" or "hold" (SPEC 4).
        control_period: dk [s], > 0.
        start_velocity: v_i(-1) [m/s], ENU, vertical component 0 (SPEC 3.5).
        hold_altitude: if True the goal's z is the odometry z of step 0 (all drones fly at one
            altitude, SPEC 3.5 / paper Sec. III); if False it is the z of Eq. 6, x_i(k-1).z.
        gain_schedule: beyond the paper (core/extensions.py): "off" (Eq. 4 as published) or
            "drift" (multi-phase mapping: ungated, growing gain while the target stays off-centre).
        gain_alpha_max: largest scheduled gain [m/s per step], >= alpha (used by "drift").
        gain_drift_steps: far-off-centre detections in a row that start the drift phase, >= 1.
        lost_strategy: beyond the paper: "off" (no detection: v'_i(k) = v_i(k-1)) or
            "last_direction" (keep pushing along the ground direction of the last detection).
        lost_push_steps: steps after a loss during which "last_direction" pushes, >= 1.
        blackout_start: first step of a forced loss of detections [step], >= 0.
        blackout_steps: length of the forced loss [steps], >= 0 (0 = none, the default).
        blackout_agents: agents 1..M whose detections are forced lost; 0 = every agent.
        tracking: "paper" (Eq. 1-5 as published) or "robust" (beyond the paper: the paper's law plus
            the fixed extensions of core/robust.py).
    """

    alpha: float = 0.05
    tau_a: int = 4
    epsilon: float = 0.1
    sigma_m: float = 50.0
    noise_pn: float = 0.0
    miss_pm: float = 0.0
    image_size: int = 100
    heading_mode: str = "goal"
    control_period: float = 0.04
    start_velocity: tuple[float, float, float] = (2.0, 0.0, 0.0)
    hold_altitude: bool = True
    gain_schedule: str = "off"
    gain_alpha_max: float = 0.2
    gain_drift_steps: int = 5
    lost_strategy: str = "off"
    lost_push_steps: int = 50
    blackout_start: int = 0
    blackout_steps: int = 0
    blackout_agents: int = 0
    tracking: str = "paper"

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):  # the shared table of allowed values (common/params.py)
            if field.name in BOUNDS:
                check("AgentConfig", field.name, getattr(self, field.name))
        try:
            start = tuple(float(c) for c in self.start_velocity)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"AgentConfig.start_velocity must be three numbers [m/s], got {self.start_velocity!r}"
            ) from err
        if len(start) != len(_DEFAULT_HEADING) or not all(math.isfinite(c) for c in start):
            raise ValueError(
                f"AgentConfig.start_velocity must be three finite numbers [m/s], got {self.start_velocity!r}"
            )
        if start[2] != 0.0:
            raise ValueError(
                "AgentConfig.start_velocity must have a zero vertical component (SPEC 3.5), "
                f"got {self.start_velocity!r}"
            )
        if not isinstance(self.hold_altitude, bool):
            raise ValueError(f"AgentConfig.hold_altitude must be a bool, got {self.hold_altitude!r}")
        object.__setattr__(self, "start_velocity", (start[0], start[1], start[2]))
        text = gain_alpha_max_problem(self.gain_alpha_max, self.alpha)
        if text is not None:
            raise ValueError(f"AgentConfig.gain_alpha_max {text}, got {self.gain_alpha_max!r}")


class StepPhase(Enum):
    """Which round of a step the agent expects next."""

    PREDICT = "predict"
    CONSENSUS = "consensus"
    DECIDE = "decide"


@dataclass(frozen=True)
class PredictResult:
    """Round 1 of step k (detection, noise, Eq. 1-4).

    Attributes:
        step: k.
        status: DETECTED, NOT_VISIBLE or DROPPED (after the noise model).
        u: target position [px], centred, to the right, after noise; NaN unless DETECTED.
        v: target position [px], centred, downwards, after noise; NaN unless DETECTED.
        pixel_count: target pixels found before the noise model (0 when NOT_VISIBLE).
        a_x, a_y: Eq. 2 thrusts (0 without detection).
        da_x, da_y: Eq. 3 differences.
        h_x, h_y: ground directions of the image axes, unit (3,) ENU, z = 0 (zero if degenerate).
        predicted_velocity: v'_i(k) [m/s], ENU, shape (3,), z = 0.
    """

    step: int
    status: DetectionStatus
    u: float
    v: float
    pixel_count: int
    a_x: float
    a_y: float
    da_x: float
    da_y: float
    h_x: FloatArray
    h_y: FloatArray
    predicted_velocity: FloatArray


@dataclass(frozen=True)
class GoalResult:
    """Round 3 of step k (Eq. 6-10): what the agent sends to its flight controller.

    Attributes:
        step: k.
        position: x_g,i [m], the agent's odometry frame, shape (3,).
        heading: b1_g,i, unit horizontal vector, ENU axes, shape (3,).
        feedforward_velocity: v_i(k) [m/s], ENU, shape (3,).
        branch: rule of Eq. 8 that gave the goal.
        candidate: x_cg,i [m], odometry frame (Eq. 6, z = x_i(k-1).z).
        p_c: circle point of Eq. 7 [m], odometry frame (x_cg,i when not available).
        e_ij, e_iq: signed errors of Eq. 9 [m] for the two neighbours used; NaN without them.
        neighbours_used: ids (j, q) used by the circle rule; () for NO_NEIGHBOURS.
    """

    step: int
    position: FloatArray
    heading: FloatArray
    feedforward_velocity: FloatArray
    branch: GoalBranch
    candidate: FloatArray
    p_c: FloatArray
    e_ij: float
    e_iq: float
    neighbours_used: tuple[int, ...]


class FlyingCamera:
    """The decision logic of flying camera ``agent_id``.

    Args:
        config: agent parameters.
        agent_id: this agent's id (integer >= 0; 1..N in flycam).
        neighbour_ids: ids of its neighbours D_i in priority order (``ring_neighbours``); the
            first two usable ones feed the circle rule. Unique, not containing ``agent_id``.
        camera_mounting: R_c (3x3 rotation), optical to body: the camera mount at take-off, used by
            every step that does not bring its own (a rigid mount); a stabilised mount passes its
            report of each step to :meth:`predict`.
        seed: run seed (integer >= 0); the noise generator is ``default_rng([seed, agent_id])``.
        start_step: first step this agent sees (0, or the step at which it (re)joins a run).
        start_velocity: v_i(k-1) at that step [m/s, ENU] (default ``config.start_velocity``); a
            rejoining agent passes its odometry velocity. The vertical component is dropped.
    """

    def __init__(
        self,
        config: AgentConfig,
        agent_id: int,
        neighbour_ids: Sequence[int],
        camera_mounting: FloatArray | Sequence[Sequence[float]],
        seed: int,
        *,
        start_step: int = 0,
        start_velocity: FloatArray | Sequence[float] | None = None,
    ) -> None:
        if isinstance(start_step, bool) or not isinstance(start_step, int | np.integer) or start_step < 0:
            raise ValueError(f"start_step must be an integer >= 0, got {start_step!r}")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int | np.integer) or agent_id < 0:
            raise ValueError(f"agent_id must be an integer >= 0, got {agent_id!r}")
        ids: list[int] = []
        for j in neighbour_ids:
            if isinstance(j, bool) or not isinstance(j, int | np.integer) or j < 0:
                raise ValueError(f"neighbour ids must be integers >= 0, got {j!r} in {tuple(neighbour_ids)!r}")
            ids.append(int(j))
        if len(set(ids)) != len(ids):
            raise ValueError(f"neighbour ids must be unique, got {tuple(ids)}")
        if int(agent_id) in ids:
            raise ValueError(f"agent {agent_id} cannot be its own neighbour, got neighbour ids {tuple(ids)}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self._config = config
        self._agent_id = int(agent_id)
        self._neighbour_ids = tuple(ids)
        self._camera_mounting = as_rotation(camera_mounting, "camera_mounting")
        self._noise = DetectionNoise(
            noise_pn=config.noise_pn,
            miss_pm=config.miss_pm,
            image_size=config.image_size,
            seed=int(seed),
            agent_id=self._agent_id,
        )
        self._thrust = VisionThrust(alpha=config.alpha, tau_a=config.tau_a, sigma_m=config.sigma_m)
        self._schedule = (
            GainSchedule(alpha=config.alpha, alpha_max=config.gain_alpha_max, drift_steps=config.gain_drift_steps)
            if config.gain_schedule == "drift" else None
        )
        self._lost = (
            LostTargetMemory(max_steps=config.lost_push_steps) if config.lost_strategy == "last_direction" else None
        )
        self._robust = RobustTracking() if config.tracking == "robust" else None
        # an agent (re)joining a run in progress starts at the step it first sees, from its own velocity
        self._step = int(start_step)
        self._phase = StepPhase.PREDICT
        velocity = config.start_velocity if start_velocity is None else as_vector3(start_velocity, "start_velocity")
        self._velocity = np.array(velocity, dtype=float)  # v_i(k-1)
        self._velocity[2] = 0.0
        self._predicted: FloatArray | None = None  # v'_i(k) of the step in progress
        self._consensus: FloatArray | None = None  # v_i(k) of the step in progress
        self._takeoff_heading: FloatArray | None = None
        self._heading: FloatArray | None = None  # b1_g of the previous step
        self._reference_distances: dict[int, float] = {}  # d_ij(0) [m]
        self._reference_altitude: float | None = None  # odometry z of step 0 [m]

    # ----------------------------------------------------------------- properties
    @property
    def config(self) -> AgentConfig:
        """The agent parameters."""
        return self._config

    @property
    def agent_id(self) -> int:
        """This agent's id."""
        return self._agent_id

    @property
    def neighbour_ids(self) -> tuple[int, ...]:
        """Neighbour ids D_i in priority order."""
        return self._neighbour_ids

    @property
    def camera_mounting(self) -> FloatArray:
        """R_c (3x3), optical to body, as given at construction (the take-off mount)."""
        return self._camera_mounting.copy()

    @property
    def next_step(self) -> int:
        """The step index the next call must carry."""
        return self._step

    @property
    def phase(self) -> StepPhase:
        """The round the agent expects next."""
        return self._phase

    @property
    def velocity(self) -> FloatArray:
        """v_i(k-1) [m/s], ENU: the consensus velocity of the last completed step (start_velocity before)."""
        return self._velocity.copy()

    @property
    def reference_distances(self) -> dict[int, float]:
        """d_ij(0) [m] (horizontal) per neighbour id, as measured so far."""
        return dict(self._reference_distances)

    @property
    def takeoff_heading(self) -> FloatArray | None:
        """Unit horizontal body x axis [ENU] of the first attitude seen (None before step 0)."""
        return None if self._takeoff_heading is None else self._takeoff_heading.copy()

    # ----------------------------------------------------------------- checks
    def _expect(self, method: str, step: int, phase: StepPhase) -> None:
        if isinstance(step, bool) or not isinstance(step, int | np.integer):
            raise ValueError(f"agent {self._agent_id}: {method}(step={step!r}): step must be an integer")
        if self._phase is not phase or int(step) != self._step:
            raise ValueError(
                f"agent {self._agent_id}: {method}(step={step}) out of order: "
                f"expected {self._phase.value}(step={self._step})"
            )

    def _vectors(self, values: Mapping[int, FloatArray | Sequence[float]], name: str) -> dict[int, FloatArray]:
        out: dict[int, FloatArray] = {}
        for key, value in values.items():
            if isinstance(key, bool) or not isinstance(key, int | np.integer) or int(key) not in self._neighbour_ids:
                raise ValueError(
                    f"agent {self._agent_id}: {name} has id {key!r}, which is not a neighbour "
                    f"(neighbours {self._neighbour_ids})"
                )
            out[int(key)] = as_vector3(value, f"{name}[{key}]")
        return out

    # ----------------------------------------------------------------- round 1
    def predict(
        self,
        step: int,
        *,
        attitude_xyzw: FloatArray | Sequence[float],
        image: np.ndarray | None = None,
        detection: TargetDetection | None = None,
        camera_mounting: FloatArray | Sequence[Sequence[float]] | None = None,
    ) -> PredictResult:
        """Round 1 of step k: detection, noise model and Eq. 1-4.

        Args:
            step: k (must be the expected step, round PREDICT).
            attitude_xyzw: body attitude at step k, quaternion (x, y, z, w), body to world.
            camera_mounting: R_bc(k) (3x3), optical to body: the camera mount's report of step k
                (a gimbal's base_link -> camera_optical); None uses the mounting given at
                construction. The image axes of Eq. 2-4 are those of R_body(k) R_bc(k).
            image: RGB uint8 (W, W, 3) camera image with W = config.image_size; or
            detection: an exact detection (the world's projection mode). Exactly one of the two.

        The first call (step 0) also fixes the take-off heading (body x axis, horizontal).
        """
        self._expect("predict", step, StepPhase.PREDICT)
        q = as_quaternion(attitude_xyzw, "attitude_xyzw")
        mounting = self._camera_mounting if camera_mounting is None else as_rotation(camera_mounting,
                                                                                     "camera_mounting")
        if (image is None) == (detection is None):
            raise ValueError(f"agent {self._agent_id}: predict needs exactly one of image= and detection=")
        if image is not None:
            size = self._config.image_size
            raw = detect_target(image)
            if image.shape[:2] != (size, size):
                raise ValueError(
                    f"agent {self._agent_id}: image must be {size}x{size} (config.image_size), got {image.shape}"
                )
        else:
            if not isinstance(detection, TargetDetection):
                raise ValueError(f"detection must be a TargetDetection, got {type(detection).__name__}")
            raw = detection
        if self._takeoff_heading is None:
            heading = horizontal_unit(quat_to_matrix(q)[:, 0])
            if not np.any(heading):
                heading = np.array(_DEFAULT_HEADING)
            self._takeoff_heading = heading
        noisy = self._noise.apply(raw)
        cfg = self._config
        if noisy.detected and blackout_active(
            int(step), self._agent_id, start=cfg.blackout_start, steps=cfg.blackout_steps, agents=cfg.blackout_agents
        ):
            noisy = NoisyDetection(DetectionStatus.DROPPED, math.nan, math.nan, noisy.pixel_count)
        thrust = self._thrust.step(noisy, q, mounting, self._velocity)
        if self._schedule is not None or self._lost is not None:
            thrust = self._extended_velocity(noisy, thrust)
        if self._robust is not None:
            thrust = self._robust_velocity(noisy, thrust)
        self._predicted = thrust.velocity.copy()
        self._phase = StepPhase.CONSENSUS
        return PredictResult(
            step=int(step),
            status=noisy.status,
            u=noisy.u,
            v=noisy.v,
            pixel_count=noisy.pixel_count,
            a_x=thrust.a_x,
            a_y=thrust.a_y,
            da_x=thrust.da_x,
            da_y=thrust.da_y,
            h_x=thrust.h_x,
            h_y=thrust.h_y,
            predicted_velocity=thrust.velocity,
        )

    def _extended_velocity(self, noisy: NoisyDetection, thrust: ThrustResult) -> ThrustResult:
        """v'_i(k) with the options of core/extensions.py (gain schedule, lost-target memory)."""
        alpha = self._config.alpha
        push = gated_push(thrust.a_x, thrust.a_y, thrust.da_x, thrust.da_y, thrust.h_x, thrust.h_y)
        if self._schedule is not None:
            alpha = self._schedule.update(noisy.detected, thrust.a_x, thrust.a_y)
        if self._lost is not None:
            if noisy.detected:
                self._lost.seen(ungated_push(thrust.a_x, thrust.a_y, thrust.h_x, thrust.h_y))
            else:
                push = self._lost.push()
        velocity = self._velocity + alpha * push
        velocity[2] = 0.0
        return dataclasses.replace(thrust, velocity=velocity)

    def _robust_velocity(self, noisy: NoisyDetection, thrust: ThrustResult) -> ThrustResult:
        """v'_i(k) plus the increments of ``tracking: robust`` (core/robust.py)."""
        assert self._robust is not None
        velocity = thrust.velocity + self._robust.increment(noisy.detected, noisy.u, noisy.v, thrust.h_x, thrust.h_y)
        velocity[2] = 0.0
        return dataclasses.replace(thrust, velocity=velocity)

    def skip(self, step: int) -> None:
        """Step k passes without this agent's sensors (free-running: they never all came before a newer step's).

        Nothing is computed or published for it: the |a| history records no detection (as Eq. 3 does
        for a step without the target), v_i(k) = v_i(k-1) and the heading is kept; the next call is
        ``predict(k + 1)``. Must be called in round PREDICT of step k.
        """
        self._expect("skip", step, StepPhase.PREDICT)
        self._thrust.skip()
        self._step += 1

    # ----------------------------------------------------------------- round 2
    def consensus(self, step: int, predicted: Mapping[int, FloatArray | Sequence[float]]) -> FloatArray:
        """Round 2 of step k: v_i(k) [m/s, ENU] = mean of the neighbours' v'_j(k) (Eq. 5).

        Args:
            step: k (must be the expected step, round CONSENSUS).
            predicted: neighbour id -> v'_j(k) [m/s, ENU]; the agent itself is not a key.

        Missing neighbours are left out (mean over those present); with none present
        v_i(k) = the agent's own v'_i(k). The vertical component is 0.
        """
        self._expect("consensus", step, StepPhase.CONSENSUS)
        values = self._vectors(predicted, "predicted")
        assert self._predicted is not None
        ordered = [values[j] for j in self._neighbour_ids if j in values]
        if self._robust is not None and ordered:
            result = self_weighted_consensus(ordered, self._predicted, self._robust.self_weight)
        else:
            result = consensus_velocity(ordered, self._predicted)
        self._consensus = result.copy()
        self._phase = StepPhase.DECIDE
        return result

    # ----------------------------------------------------------------- round 3
    def decide(
        self,
        step: int,
        *,
        position_odom: FloatArray | Sequence[float],
        relative_positions: Mapping[int, FloatArray | Sequence[float]],
        consensus: Mapping[int, FloatArray | Sequence[float]],
    ) -> GoalResult:
        """Round 3 of step k: goal, heading and feed-forward velocity (Eq. 6-10).

        Args:
            step: k (must be the expected step, round DECIDE).
            position_odom: x_i(k-1) [m], the agent's odometry frame (origin at take-off, ENU axes).
            relative_positions: neighbour id -> r_ij(k-1) [m], ENU, from i to j (proximity sensor).
            consensus: neighbour id -> v_j(k) [m/s, ENU] (round 2 of the neighbours).

        d_ij(0) is the horizontal |r_ij| of the first reading of neighbour j (step 0 normally). The
        circle rule uses the first two neighbours (in ``neighbour_ids`` order) that have a reading,
        a v_j(k) and a d_ij(0); with fewer than two the goal is the candidate (NO_NEIGHBOURS).
        After this call v_i(k) is the v_i(k-1) of the next step.
        """
        self._expect("decide", step, StepPhase.DECIDE)
        position = as_vector3(position_odom, "position_odom")
        relatives = self._vectors(relative_positions, "relative_positions")
        shared = self._vectors(consensus, "consensus")
        assert self._consensus is not None and self._takeoff_heading is not None
        cfg = self._config
        dt = cfg.control_period

        for j, r in relatives.items():
            if j not in self._reference_distances:
                self._reference_distances[j] = math.hypot(float(r[0]), float(r[1]))
        if self._reference_altitude is None:
            self._reference_altitude = float(position[2])

        v_i = self._consensus
        x_cg = candidate_goal(position, v_i, dt)
        used: list[int] = []
        pairs: list[tuple[FloatArray, float]] = []
        for j in self._neighbour_ids:
            if j in relatives and j in shared and j in self._reference_distances:
                used.append(j)
                pairs.append((neighbour_candidate(position, relatives[j], shared[j], dt), self._reference_distances[j]))
        selection = select_goal(x_cg, pairs, cfg.epsilon)
        goal = selection.goal.copy()
        if cfg.hold_altitude:
            goal[2] = self._reference_altitude

        previous = self._takeoff_heading if self._heading is None else self._heading
        if cfg.heading_mode == "goal":
            heading = goal_heading(goal, position, previous)
        elif cfg.heading_mode == "velocity":
            heading = velocity_heading(v_i, previous)
        else:
            heading = self._takeoff_heading.copy()

        self._velocity = v_i.copy()
        self._heading = heading.copy()
        self._predicted = None
        self._consensus = None
        self._step += 1
        self._phase = StepPhase.PREDICT
        return GoalResult(
            step=int(step),
            position=goal,
            heading=heading,
            feedforward_velocity=v_i.copy(),
            branch=selection.branch,
            candidate=selection.candidate,
            p_c=selection.p_c,
            e_ij=selection.e_ij,
            e_iq=selection.e_iq,
            neighbours_used=tuple(used[:2]) if selection.branch != GoalBranch.NO_NEIGHBOURS else (),
        )
