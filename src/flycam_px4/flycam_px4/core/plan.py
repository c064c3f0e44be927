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

__all__ = ["DronePlan", "drone_plans"]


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
