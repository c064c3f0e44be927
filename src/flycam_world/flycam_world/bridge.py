"""The world's share of a scenario: :class:`Scenario` (flat, shared by all processes) to :class:`WorldConfig`."""

from __future__ import annotations

from flycam_agent.scenario import Scenario
from flycam_world.core.scene import WorldConfig

__all__ = ["world_config"]


def world_config(scenario: Scenario) -> WorldConfig:
    """The world configuration of a scenario (raises ValueError on values the world rejects)."""
    return WorldConfig(
        n_cameras=scenario.n_cameras,
        trajectory=scenario.trajectory,
        formation_radius=scenario.formation_radius,
        altitude=scenario.altitude,
        start_speed=scenario.start_speed,
        image_size=scenario.image_size,
        angle_of_view=scenario.angle_of_view,
        control_period=scenario.control_period,
        physics_substeps=scenario.physics_substeps,
        camera_mode=scenario.camera_mode,
        target_size=scenario.target_size,
        proximity_noise=scenario.proximity_noise,
        odometry_drift=scenario.odometry_drift,
        neighbours=scenario.neighbours,
        seed=scenario.seed,
        steps=scenario.steps,
        takeoff_yaw=scenario.takeoff_yaw,
    )
