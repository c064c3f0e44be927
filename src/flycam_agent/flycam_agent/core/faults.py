"""Fault injection: simulated loss of neighbour messages and of camera images.

A message is lost or not by a draw that depends only on (seed, receiving agent, step, sender,
kind), not on arrival order, so the distributed system and the reference loop lose exactly the
same messages. A lost velocity share counts as "not received" for that step (Eq. 5 and the circle
rule go on with the neighbours that were heard); a lost image counts as "target not detected".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["IMAGE", "MessageLoss"]

IMAGE = 255
"""Pseudo message kind of the camera image (velocity shares use VelocityShare.PREDICTED/CONSENSUS)."""

_STREAM = 0x10_55  # keeps these draws apart from every other random stream of a run


@dataclass(frozen=True)
class MessageLoss:
    """Loss model of the messages agent ``agent_id`` receives.

    Attributes:
        share_loss: probability that a neighbour's velocity share is lost, in [0, 1].
        image_loss: probability that a camera image is lost, in [0, 1].
        seed: run seed; agent_id: the receiving agent.
    """

    share_loss: float
    image_loss: float
    seed: int
    agent_id: int

    def __post_init__(self) -> None:
        for name in ("share_loss", "image_loss"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"MessageLoss.{name} must be in [0, 1], got {value!r}")

    def _lost(self, probability: float, step: int, sender: int, kind: int) -> bool:
        if probability <= 0.0:
            return False
        draw = np.random.default_rng([self.seed, _STREAM, self.agent_id, step, sender, kind]).random()
        return bool(draw < probability)

    def drops_share(self, step: int, sender: int, kind: int) -> bool:
        """Is the velocity share of ``kind`` that ``sender`` sent for ``step`` lost on its way here?"""
        return self._lost(self.share_loss, step, sender, kind)

    def drops_image(self, step: int) -> bool:
        """Is this agent's camera image of ``step`` lost?"""
        return self._lost(self.image_loss, step, self.agent_id, IMAGE)
