"""The three configuration dataclasses (Scenario, AgentConfig, WorldConfig) agree on every field they share.

They are written out as typed dataclasses (readable, checked by mypy) rather than generated from one table;
the conversions copy every field of the same name (flycam_agent.core.config, flycam_world.core.config), and
this test keeps the declarations from drifting apart: a shared field has the same type and the same default
everywhere, and the conversion of a non-default scenario carries every shared value over.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from flycam_agent.common.scenario import FIELD_TYPES, Scenario
from flycam_agent.core.agent import AgentConfig
from flycam_agent.core.config import agent_config
from flycam_world.core.config import world_config
from flycam_world.core.world import WorldConfig

CONFIGS = [AgentConfig, WorldConfig]


def _shared(config: type) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(config) if f.name in FIELD_TYPES]


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.__name__)
def test_shared_fields_have_the_scenarios_type_and_default(config: type) -> None:
    scenario_fields = {f.name: f for f in dataclasses.fields(Scenario)}
    shared = _shared(config)
    assert len(shared) >= 5, f"{config.__name__} shares almost nothing with Scenario: {[f.name for f in shared]}"
    for field in shared:
        assert str(field.type) == str(scenario_fields[field.name].type), f"{config.__name__}.{field.name} type"
        assert field.default == scenario_fields[field.name].default, f"{config.__name__}.{field.name} default"


def test_conversions_carry_every_shared_value() -> None:
    scenario = Scenario(n_cameras=7, alpha=0.07, tau_a=2, epsilon=0.2, image_size=64, heading_mode="velocity",
                        camera_mode="projection", control_period=0.05, hold_altitude=False, seed=9,
                        formation_radius=12.0, altitude=11.0, camera_mount="follow")
    for config, converted in ((AgentConfig, agent_config(scenario)), (WorldConfig, world_config(scenario))):
        for field in _shared(config):
            assert getattr(converted, field.name) == getattr(scenario, field.name), f"{config.__name__}.{field.name}"
