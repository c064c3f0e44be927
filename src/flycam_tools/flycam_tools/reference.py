"""The single-process reference loop: a world and N agent schedulers in lockstep, no DDS.

Each step runs exactly the rounds of the distributed system (docs/INTERFACES.md), through the same
:class:`~flycam_agent.core.scheduler.AgentScheduler` the agent node drives, with the same inputs:

1. the world senses (images or the ideal detector, odometry, neighbour readings, mount reports,
   ground truth); every agent gets its own sensors, and runs round 1 (Eq. 1-4) when they are in;
2. each velocity share an agent puts out goes to the neighbours that listen to it (its ring
   neighbours), which run round 2 (Eq. 5) and round 3 (Eq. 6-10) as their shares complete, exactly
   as their nodes would; the shares are carried until no agent has anything left to say;
3. the world flies the goals for one control period.

The world is any :class:`~flycam_world.core.world.WorldModel` (``backend``: pybullet or kinematic).
The batch runner (sweeps) and ``flycam-sim`` both call :func:`run_reference`.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from flycam_agent.common.contract import STABILISED_MOUNTS
from flycam_agent.common.geometry import FloatArray, quat_to_matrix
from flycam_agent.common.scenario import Scenario
from flycam_agent.core.config import agent_config, message_loss
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.scheduler import AgentScheduler, Decided, ShareOut
from flycam_tools.metrics import DetectionSeries, GroundTruthSeries
from flycam_world.backends import make_world
from flycam_world.core.config import world_config
from flycam_world.core.silhouette import TargetSilhouette
from flycam_world.core.world import AgentObservation, DroneGoal, GroundTruth, WorldModel

__all__ = ["RunArrays", "detection_of_projection", "run_reference"]


def detection_of_projection(projection: TargetSilhouette, image_size: int) -> TargetDetection:
    """The agent's detection of the projection camera mode's ideal detector (the agent node applies the same rule)."""
    if not projection.detected:
        return TargetDetection.not_detected()
    return TargetDetection.from_projection(projection.u, projection.v, pixel_count=projection.pixel_count,
                                           image_size=image_size)


@dataclasses.dataclass
class RunArrays:
    """Per-step arrays of a run, K steps x N drones (drone axis in id order 1..N). Units in brackets.

    Ground truth is in the world frame; agent outputs are in each drone's own frames.
    """

    steps: np.ndarray  # (K,)
    time: np.ndarray  # (K,) [s]
    target_position: np.ndarray  # (K, 3) [m]
    target_velocity: np.ndarray  # (K, 3) [m/s]
    drone_position: np.ndarray  # (K, N, 3) [m]
    drone_velocity: np.ndarray  # (K, N, 3) [m/s]
    drone_orientation: np.ndarray  # (K, N, 4) quaternion x, y, z, w body to world
    camera_orientation: np.ndarray  # (K, N, 4) quaternion x, y, z, w optical to world
    odom_origin: np.ndarray  # (N, 3) [m]
    detection_status: np.ndarray  # (K, N) DetectionStatus values
    detection_uv: np.ndarray  # (K, N, 2) [px] centred, NaN unless detected
    predicted_velocity: np.ndarray  # (K, N, 3) v'_i(k) [m/s ENU]
    consensus_velocity: np.ndarray  # (K, N, 3) v_i(k) [m/s ENU]
    goal_position: np.ndarray  # (K, N, 3) x_g,i [m, odometry frame of i]
    goal_heading: np.ndarray  # (K, N, 3) b1_g,i unit ENU
    goal_branch: np.ndarray  # (K, N) GoalBranch values
    agent_ids: np.ndarray  # (N,)
    focal_px: float
    image_size: int

    def ground_truth_series(self) -> GroundTruthSeries:
        """The judge's input. Camera rotations come from the quaternions, as the judge gets them from a bag."""
        rotations = np.array([[quat_to_matrix(q) for q in row] for row in self.camera_orientation])
        return GroundTruthSeries(
            steps=self.steps, time=self.time, target_position=self.target_position,
            target_velocity=self.target_velocity, agent_ids=self.agent_ids, drone_position=self.drone_position,
            drone_velocity=self.drone_velocity, camera_rotation=rotations, focal_px=self.focal_px,
            width=self.image_size, height=self.image_size,
        )

    def detection_series(self) -> DetectionSeries:
        return DetectionSeries(steps=self.steps, agent_ids=self.agent_ids, status=self.detection_status,
                               uv=self.detection_uv, time=self.time)

    def as_npz_dict(self) -> dict[str, Any]:
        return {field.name: np.asarray(getattr(self, field.name)) for field in dataclasses.fields(self)}


def _record_truth(truth: GroundTruth, out: dict[str, list[Any]]) -> None:
    out["steps"].append(truth.step)
    out["time"].append(truth.time)
    out["target_position"].append(truth.target_position)
    out["target_velocity"].append(truth.target_velocity)
    out["drone_position"].append(truth.drone_positions)
    out["drone_velocity"].append(truth.drone_velocities)
    out["drone_orientation"].append(truth.drone_orientations)
    out["camera_orientation"].append(truth.camera_orientations)


def _feed(scheduler: AgentScheduler, seen: AgentObservation, image_size: int) -> None:
    """Hand drone ``seen.agent_id``'s sensors of one step to its scheduler, as its node would."""
    k = seen.step
    if scheduler.stabilised or k == 0:
        scheduler.on_mounting(k, seen.camera_mounting)  # a rigid mount's one report: at step 0
    if seen.image is not None:
        scheduler.on_image(k, seen.image)
    else:
        assert seen.projection is not None
        scheduler.on_image(k, detection_of_projection(seen.projection, image_size))
    odometry = seen.odometry
    scheduler.on_odometry(k, odometry.position, odometry.orientation, odometry.linear_velocity)
    scheduler.on_neighbours(k, {j: seen.neighbours[j] for j in scheduler.neighbour_ids if j in seen.neighbours})


def run_reference(
    scenario: Scenario, *, backend: str = "pybullet", lag_time_constant: float = 0.0,
    on_step: Callable[[int, int], None] | None = None,
) -> RunArrays:
    """Run one scenario to its end in a single process; ``on_step(k, total)`` after each step (progress).

    ``backend`` picks the world implementation (:mod:`flycam_world.backends`); ``lag_time_constant`` [s]
    is the kinematic world's lag.
    """
    config = agent_config(scenario)
    rows: dict[str, list[Any]] = {name: [] for name in (
        "steps", "time", "target_position", "target_velocity", "drone_position", "drone_velocity",
        "drone_orientation", "camera_orientation", "detection_status", "detection_uv", "predicted_velocity",
        "consensus_velocity", "goal_position", "goal_heading", "goal_branch")}
    world: WorldModel = make_world(backend, world_config(scenario), lag_time_constant=lag_time_constant)
    try:
        ids = world.agent_ids
        listeners = {i: [j for j in ids if i in world.neighbour_map[j]] for i in ids}  # who subscribes to i
        schedulers = {
            i: AgentScheduler(config, i, world.neighbour_map[i], scenario.seed,
                              stabilised=scenario.camera_mount in STABILISED_MOUNTS, lockstep=True,
                              share_timeout=scenario.share_timeout, loss=message_loss(scenario, i))
            for i in ids
        }
        total = world.total_steps
        while not world.done:
            k = world.step
            observation = world.sense()
            _record_truth(observation.ground_truth, rows)
            decided: dict[int, Decided] = {}
            shares: dict[tuple[int, int], FloatArray] = {}
            pending: deque[int] = deque()
            for i in ids:
                _feed(schedulers[i], observation.agents[i], scenario.image_size)
                pending.append(i)
            while pending:  # carry every share to the agents that listen, until nobody has anything to say
                i = pending.popleft()
                for output in schedulers[i].take_outputs():
                    if isinstance(output, Decided):
                        decided[i] = output
                        continue
                    assert isinstance(output, ShareOut)
                    shares[(i, int(output.kind))] = output.velocity
                    for j in listeners[i]:
                        schedulers[j].on_share(output.kind, i, output.step, output.velocity)
                        pending.append(j)
            missing = [i for i in ids if i not in decided or decided[i].step != k]
            if missing:
                raise RuntimeError(f"reference loop: agents {missing} did not decide step {k}")
            goals = {i: DroneGoal(position=d.goal.position, velocity=d.goal.feedforward_velocity,
                                  heading=d.goal.heading) for i, d in decided.items()}
            rows["detection_status"].append([int(decided[i].predicted.status) for i in ids])
            rows["detection_uv"].append([(decided[i].predicted.u, decided[i].predicted.v) for i in ids])
            rows["predicted_velocity"].append([shares[(i, 0)] for i in ids])
            rows["consensus_velocity"].append([shares[(i, 1)] for i in ids])
            rows["goal_position"].append([decided[i].goal.position for i in ids])
            rows["goal_heading"].append([decided[i].goal.heading for i in ids])
            rows["goal_branch"].append([int(decided[i].goal.branch) for i in ids])
            world.apply(goals)
            if on_step is not None:
                on_step(k, total)
        origins = np.array([world.takeoff_points[i] for i in ids])
        focal = world.focal_px
    finally:
        world.close()
    arrays = {name: np.asarray(values) for name, values in rows.items()}
    return RunArrays(**arrays, odom_origin=origins, agent_ids=np.array(ids), focal_px=float(focal),
                     image_size=scenario.image_size)
