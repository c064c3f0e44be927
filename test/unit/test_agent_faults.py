"""Fault injection: loss draws depend only on (seed, receiver, step, sender, kind)."""

from __future__ import annotations

import pytest

from flycam_agent.core.faults import MessageLoss


def test_no_loss_at_zero_and_all_at_one() -> None:
    none = MessageLoss(share_loss=0.0, image_loss=0.0, seed=1, agent_id=2)
    every = MessageLoss(share_loss=1.0, image_loss=1.0, seed=1, agent_id=2)
    assert not any(none.drops_share(k, 3, 0) or none.drops_image(k) for k in range(500))
    assert all(every.drops_share(k, 3, 1) and every.drops_image(k) for k in range(500))


def test_rate_and_independence_of_order() -> None:
    loss = MessageLoss(share_loss=0.2, image_loss=0.05, seed=4, agent_id=1)
    forward = [loss.drops_share(k, 2, 0) for k in range(4000)]
    backward = [loss.drops_share(k, 2, 0) for k in reversed(range(4000))][::-1]
    assert forward == backward
    assert 0.18 < sum(forward) / 4000 < 0.22
    images = sum(loss.drops_image(k) for k in range(4000)) / 4000
    assert 0.04 < images < 0.06


def test_draws_differ_between_receivers_senders_kinds_and_seeds() -> None:
    base = MessageLoss(share_loss=0.5, image_loss=0.5, seed=0, agent_id=1)
    pattern = [base.drops_share(k, 2, 0) for k in range(200)]
    assert pattern != [base.drops_share(k, 6, 0) for k in range(200)]
    assert pattern != [base.drops_share(k, 2, 1) for k in range(200)]
    other_receiver = MessageLoss(share_loss=0.5, image_loss=0.5, seed=0, agent_id=3)
    assert pattern != [other_receiver.drops_share(k, 2, 0) for k in range(200)]
    other_seed = MessageLoss(share_loss=0.5, image_loss=0.5, seed=1, agent_id=1)
    assert pattern != [other_seed.drops_share(k, 2, 0) for k in range(200)]


def test_bad_probability() -> None:
    with pytest.raises(ValueError, match="share_loss must be in"):
        MessageLoss(share_loss=1.5, image_loss=0.0, seed=0, agent_id=1)
