"""The agent's share of a scenario: the :class:`AgentConfig` and the fault-injection model of one agent.

Kept out of :mod:`flycam_agent.common.scenario` so that the scenario (read by every process, a
world or a bridge included) does not pull in the control law.
"""

from __future__ import annotations

import dataclasses

from flycam_agent.common.scenario import Scenario
from flycam_agent.core.agent import AgentConfig
from flycam_agent.core.faults import MessageLoss

__all__ = ["agent_config", "message_loss"]


def message_loss(scenario: Scenario, agent_id: int) -> MessageLoss:
    """The fault-injection loss model of the messages agent ``agent_id`` receives."""
    return MessageLoss(share_loss=scenario.share_loss, image_loss=scenario.image_loss, seed=scenario.seed,
                       agent_id=agent_id)


def agent_config(scenario: Scenario) -> AgentConfig:
    """The agent's share of a scenario: every AgentConfig field of the same name, plus the start velocity."""
    shared = {f.name: getattr(scenario, f.name) for f in dataclasses.fields(AgentConfig) if hasattr(scenario, f.name)}
    return AgentConfig(**shared, start_velocity=(scenario.start_speed, 0.0, 0.0))
