"""What every process of a PX4 run derives alike from the scenario, per drone (pure).

The bridge of drone i, the scene node and the launch script must agree on drone i's take-off point
(Eq. 11), take-off heading, SIH home and camera mount; :func:`drone_plans` computes them once from the
scenario, the same way the simulated worlds do (:class:`~flycam_world.core.world.WorldBase`): the
start position ``x_i(0)`` of Eq. 11, the body yaw of ``takeoff_yaw``, the camera aimed at the target's
start point (:class:`~flycam_world.core.mount.CameraMount`, built from the level take-off attitude).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray, rot_z
from flycam_agent.common.scenario import Scenario
from flycam_px4.core.frames import wrap_angle
from flycam_px4.core.homes import SihHome, sih_home
from flycam_world.core.config import world_config
from flycam_world.core.mount import CameraMount
from flycam_world.core.trajectories import load_trajectory
from flycam_world.core.world import formation_positions, takeoff_yaw

__all__ = ["RUN_IN_ACCELERATION", "START_MARGIN_S", "DronePlan", "RunIn", "drone_plans", "run_in"]

RUN_IN_ACCELERATION = 1.0
"""[m/s^2] the rolling start's acceleration (a gentle 0.1 g): 2 s and 2 m to reach the paper's 2 m/s."""
START_MARGIN_S = 1.5
"""[s] from the start announcement to the beginning of the run-in: time for every bridge to hear it."""


@dataclass(frozen=True)
class DronePlan:
    """Drone i's start in a PX4 run.

    Attributes:
        agent_id: i.
        start_world: x_i(0) [m, world ENU]: the take-off point (the origin of ``fc<i>/odom``).
        takeoff_yaw_enu: body yaw at the take-off point [rad, from east towards north].
        home: where SIH puts the vehicle on the ground (below ``start_world``, up to float32 rounding).
        mount: the camera mount, aimed at the target's start from ``start_world`` at ``takeoff_yaw_enu``.
    """

    agent_id: int
    start_world: FloatArray
    takeoff_yaw_enu: float
    home: SihHome
    mount: CameraMount

    @property
    def takeoff_yaw_ned(self) -> float:
        """The take-off yaw as PX4 takes it [rad, from north towards east]."""
        return wrap_angle(math.pi / 2.0 - self.takeoff_yaw_enu)


@dataclass(frozen=True)
class RunIn:
    """The rolling start: every vehicle passes its take-off point at step 0 moving at the start velocity.

    A simulated world starts its drones at ``x_i(0)`` already moving at ``v(0) = (start_speed, 0, 0)``
    (SPEC 1, the agents' own ``v_i(0)``); a vehicle hovering there at step 0 would contradict the
    agents' start velocity (a stopped start, Fig. 9's 0 m/s, which costs views on T1). So each
    vehicle hovers ``distance`` metres behind its take-off point and accelerates at ``acceleration``
    along the start velocity for ``duration`` seconds, timed to pass the take-off point at step 0.

    Attributes:
        velocity_enu: v(0) [m/s, ENU].
        acceleration: [m/s^2] (0 when the start speed is 0: no run-in).
        duration: [s] of the acceleration.
        distance: [m] from the hover point to the take-off point.
        lead: [s] from the start announcement to step 0 (``duration`` + :data:`START_MARGIN_S`).
    """

    velocity_enu: FloatArray
    acceleration: float
    duration: float
    distance: float
    lead: float


def run_in(scenario: Scenario) -> RunIn:
    """The rolling start of ``scenario`` (:class:`RunIn`)."""
    speed = float(scenario.start_speed)
    if speed <= 0.0:
        return RunIn(velocity_enu=np.zeros(3), acceleration=0.0, duration=0.0, distance=0.0, lead=START_MARGIN_S)
    duration = speed / RUN_IN_ACCELERATION
    return RunIn(velocity_enu=np.array([speed, 0.0, 0.0]), acceleration=RUN_IN_ACCELERATION, duration=duration,
                 distance=0.5 * speed * duration, lead=duration + START_MARGIN_S)


def drone_plans(scenario: Scenario) -> dict[int, DronePlan]:
    """Every drone's :class:`DronePlan` for ``scenario`` (ids 1..N). Raises ``ValueError`` for a bad scenario."""
    config = world_config(scenario)
    trajectory = load_trajectory(config.trajectory, height=config.target_size / 2.0)
    target0 = trajectory.position[0]
    starts = formation_positions(config.n_cameras, config.formation_radius, config.altitude)
    start_velocity = np.array([config.start_speed, 0.0, 0.0])
    plans: dict[int, DronePlan] = {}
    for index, start in enumerate(starts):
        agent_id = index + 1
        yaw = takeoff_yaw(config.takeoff_yaw, start, start_velocity)
        plans[agent_id] = DronePlan(
            agent_id=agent_id, start_world=start.copy(), takeoff_yaw_enu=yaw, home=sih_home(start[:2]),
            mount=CameraMount(config.camera_mount, rot_z(yaw), start, target0),
        )
    return plans
