"""The single-process reference loop: the world core and N agent cores in lockstep, no DDS.

Each step runs exactly the rounds of the distributed system (docs/INTERFACES.md), with the same
inputs in the same order, so both give the same numbers:

1. the world senses (images or projections, odometry, neighbour readings, ground truth);
2. every agent predicts v'_i(k) (Eq. 1-4);
3. every agent averages its neighbours' v'_j(k) (Eq. 5), in neighbour order;
4. every agent decides its goal (Eq. 6-10) from its neighbours' v_j(k);
5. the world flies the goals for one control period.

The batch runner (sweeps) and ``flycam-sim`` both call :func:`run_reference`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from flycam_agent.core.agent import FlyingCamera
from flycam_agent.core.detection import TargetDetection
from flycam_agent.geometry import FloatArray, quat_to_matrix
from flycam_agent.scenario import Scenario, agent_config, message_loss
from flycam_tools.metrics import DetectionSeries, GroundTruthSeries
from flycam_world.bridge import world_config
from flycam_world.core.scene import DroneGoal, GroundTruth, World
from flycam_world.core.silhouette import TargetSilhouette

__all__ = ["RunArrays", "detection_of_projection", "run_reference"]

# VelocityShare.PREDICTED / CONSENSUS (flycam_msgs), the kinds the fault injection draws for
SHARE_PREDICTED = 0
SHARE_CONSENSUS = 1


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


def run_reference(
    scenario: Scenario, *, on_step: Callable[[int, int], None] | None = None
) -> RunArrays:
    """Run one scenario to its end in a single process; ``on_step(k, total)`` after each step (progress)."""
    config = agent_config(scenario)
    rows: dict[str, list[Any]] = {name: [] for name in (
        "steps", "time", "target_position", "target_velocity", "drone_position", "drone_velocity",
        "drone_orientation", "camera_orientation", "detection_status", "detection_uv", "predicted_velocity",
        "consensus_velocity", "goal_position", "goal_heading", "goal_branch")}
    with World(world_config(scenario)) as world:
        ids = world.agent_ids
        neighbours = world.neighbour_map
        agents = {
            i: FlyingCamera(config, i, neighbours[i], world.camera_mountings[i], scenario.seed) for i in ids
        }
        losses = {i: message_loss(scenario, i) for i in ids}
        total = world.total_steps
        while not world.done:
            k = world.step
            observation = world.sense()
            _record_truth(observation.ground_truth, rows)
            predicted: dict[int, FloatArray] = {}
            status, uv = [], []
            for i in ids:
                seen = observation.agents[i]
                attitude = seen.odometry.orientation
                mounting = seen.camera_mounting  # the camera mount's report of step k (R_c when rigid)
                if losses[i].drops_image(k):
                    result = agents[i].predict(k, attitude_xyzw=attitude, detection=TargetDetection.not_detected(),
                                               camera_mounting=mounting)
                elif seen.image is not None:
                    result = agents[i].predict(k, attitude_xyzw=attitude, image=seen.image, camera_mounting=mounting)
                else:
                    assert seen.projection is not None
                    detection = detection_of_projection(seen.projection, scenario.image_size)
                    result = agents[i].predict(k, attitude_xyzw=attitude, detection=detection,
                                               camera_mounting=mounting)
                predicted[i] = result.predicted_velocity
                status.append(int(result.status))
                uv.append((result.u, result.v))
            consensus = {
                i: agents[i].consensus(k, {j: predicted[j] for j in neighbours[i]
                                           if not losses[i].drops_share(k, j, SHARE_PREDICTED)})
                for i in ids
            }
            goals: dict[int, DroneGoal] = {}
            heading, position, branch = [], [], []
            for i in ids:
                seen = observation.agents[i]
                goal = agents[i].decide(
                    k, position_odom=seen.odometry.position,
                    relative_positions={j: seen.neighbours[j] for j in neighbours[i] if j in seen.neighbours},
                    consensus={j: consensus[j] for j in neighbours[i]
                               if not losses[i].drops_share(k, j, SHARE_CONSENSUS)},
                )
                goals[i] = DroneGoal(position=goal.position, velocity=goal.feedforward_velocity, heading=goal.heading)
                position.append(goal.position)
                heading.append(goal.heading)
                branch.append(int(goal.branch))
            rows["detection_status"].append(status)
            rows["detection_uv"].append(uv)
            rows["predicted_velocity"].append([predicted[i] for i in ids])
            rows["consensus_velocity"].append([consensus[i] for i in ids])
            rows["goal_position"].append(position)
            rows["goal_heading"].append(heading)
            rows["goal_branch"].append(branch)
            world.apply(goals)
            if on_step is not None:
                on_step(k, total)
        origins = np.array([world.takeoff_points[i] for i in ids])
        focal = world.camera.focal_px
    arrays = {name: np.asarray(values) for name, values in rows.items()}
    return RunArrays(**arrays, odom_origin=origins, agent_ids=np.array(ids), focal_px=float(focal),
                     image_size=scenario.image_size)
