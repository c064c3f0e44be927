"""The world's share of a scenario: :class:`Scenario` (flat, shared by all processes) to :class:`WorldConfig`."""

from __future__ import annotations

import dataclasses

from flycam_agent.common.scenario import Scenario
from flycam_world.core.world import WorldConfig

__all__ = ["world_config"]


def world_config(scenario: Scenario) -> WorldConfig:
    """The world configuration of a scenario: every WorldConfig field of the same name (raises ValueError)."""
    return WorldConfig(**{f.name: getattr(scenario, f.name) for f in dataclasses.fields(WorldConfig)
                          if hasattr(scenario, f.name)})
