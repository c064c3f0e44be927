"""When the rounds of a flying camera run: the agent's side of the topic contract, as a pure state machine.

:class:`AgentScheduler` wraps one :class:`~flycam_agent.core.agent.FlyingCamera` and decides, from
the inputs as they arrive, when each of its three rounds runs (docs/INTERFACES.md):

1. ``predict`` of step k once the drone's own sensors of step k are in: the image (or the ideal
   detector's result), odometry, neighbour readings and, with a stabilised camera mount, the
   mount's report of step k (a rigid mount's one report is needed once, before anything);
2. ``consensus`` once every neighbour that is not silent has sent its v'_j(k);
3. ``decide`` once every such neighbour has sent its v_j(k); then the detection and the goal of
   step k are out and step k + 1 begins.

Its outputs (velocity shares to publish, decided steps) are queued in :attr:`AgentScheduler.outbox`.
The ROS agent node (:mod:`flycam_agent.ros.node`) only converts messages into the input calls and
publishes what comes out; the single-process reference loop (:mod:`flycam_tools.reference`) drives
N schedulers and carries their shares between them. So both run the same decisions:

- **Stale and future input.** A message of a step already done is dropped (and, in lockstep,
  logged as stale); a share more than :data:`MAX_STEPS_AHEAD` steps ahead is rejected.
- **Join and rejoin.** The camera core is built at the first step with every sensor: step 0, or a
  later one for an agent (re)started in a run in progress, which starts from its odometry
  velocity. Sensors far ahead of the step in progress mean the agent fell behind the world (it
  was restarted and missed shares while matched): it joins again at the world's step.
- **Silent neighbours.** A neighbour whose share is ``share_timeout`` seconds late (from the start of
  the round, on the injected clock: the node gives a :class:`~flycam_agent.common.wait_clock.WaitClock`,
  so a stall of this process or of the machine is not taken for a silent neighbour) is silent: the
  rounds go on without it until it is heard again.
- **Free-running** (``lockstep: false``): once every sensor of a newer step is in, the step in progress
  is finished with what it has; a step whose own sensors never all came is skipped (the camera core
  counts it as no detection, :meth:`~flycam_agent.core.agent.FlyingCamera.skip`). One newer sensor is
  not enough: sensors come from different publishers (the world, or a drone's camera, flight
  controller and gimbal drivers) and are not ordered across them.
- **Fault injection** (:class:`~flycam_agent.core.faults.MessageLoss`): a lost image counts as "not
  detected", a lost share as received-but-empty (it is not waited for and not averaged).

Pure Python + numpy (the camera core's OpenCV detector aside): no rclpy, no message types; time from
an injectable monotonic clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flycam_agent.common.contract import ShareKind
from flycam_agent.common.geometry import FloatArray
from flycam_agent.core.agent import AgentConfig, FlyingCamera, GoalResult, PredictResult
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.faults import MessageLoss

__all__ = ["MAX_STEPS_AHEAD", "AgentScheduler", "Decided", "ShareOut"]

MAX_STEPS_AHEAD = 2
"""A message more than this many steps ahead of the step in progress is 'from the future'."""

_IMAGE, _ODOM, _NEIGHBOURS, _MOUNT = "image", "odom", "neighbours", "mount"


@dataclass(frozen=True)
class ShareOut:
    """A velocity share to publish: v'_i(k) (PREDICTED) or v_i(k) (CONSENSUS) [m/s, ENU]."""

    kind: ShareKind
    step: int
    velocity: FloatArray


@dataclass(frozen=True)
class Decided:
    """Step ``step`` is done: its detection (round 1) and goal (round 3) are to be published."""

    step: int
    predicted: PredictResult
    goal: GoalResult


Output = ShareOut | Decided
LogFunction = Callable[[str, str], None]


def _no_log(_level: str, _message: str) -> None:
    return None


class AgentScheduler:
    """The rounds of flying camera ``agent_id`` (module docstring).

    Args:
        config: the agent parameters.
        agent_id: this agent's id (1..N).
        neighbour_ids: its neighbours D_i in priority order.
        seed: the run seed (noise generators).
        stabilised: the camera mount reports every step (locked or follow) instead of once (rigid).
        lockstep: lockstep (True) or free-running (False) rounds.
        share_timeout: [s] a neighbour's share this late makes the neighbour silent.
        loss: fault injection on the inputs (default: none).
        clock: monotonic seconds.
        log: ``log(level, message)`` for one-line reports ("info", "warning", "error").
    """

    def __init__(
        self,
        config: AgentConfig,
        agent_id: int,
        neighbour_ids: tuple[int, ...],
        seed: int,
        *,
        stabilised: bool,
        lockstep: bool = True,
        share_timeout: float = 1.0,
        loss: MessageLoss | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: LogFunction = _no_log,
    ) -> None:
        self.config = config
        self.agent_id = agent_id
        self.neighbour_ids = tuple(neighbour_ids)
        self.seed = seed
        self.stabilised = stabilised
        self.lockstep = lockstep
        self.share_timeout = share_timeout
        self.loss = loss if loss is not None else MessageLoss(share_loss=0.0, image_loss=0.0, seed=0,
                                                              agent_id=agent_id)
        self.clock = clock
        self.log = log
        self.kinds: tuple[str, ...] = (_IMAGE, _ODOM, _NEIGHBOURS) + ((_MOUNT,) if stabilised else ())
        self.mounting: np.ndarray | None = None  # R_c of a rigid mount (its one report)
        self.camera: FlyingCamera | None = None  # built at the first step with all sensors (join)
        self.step = 0  # the step in progress
        self.predicted_result: PredictResult | None = None
        self.consensus_velocity: FloatArray | None = None
        self.sensors: dict[str, dict[int, Any]] = {kind: {} for kind in self.kinds}
        # shares[kind][step][j]: v_j, or None when fault injection lost it (counts as received)
        self.shares: dict[ShareKind, dict[int, dict[int, FloatArray | None]]] = {
            ShareKind.PREDICTED: {}, ShareKind.CONSENSUS: {},
        }
        self.silent: set[int] = set()  # neighbours that missed share_timeout; not waited for until heard again
        self.rejected = 0
        self.waiting_since = clock()
        self.outbox: list[Output] = []

    # ------------------------------------------------------------------ inputs
    def reject(self, what: str, reason: str) -> None:
        """Count and log one unusable input (the node's conversion errors come here too)."""
        self.rejected += 1
        self.log("error", f"rejected {what}: {reason}")

    def take_outputs(self) -> list[Output]:
        """The outputs produced since the last call, in order."""
        out, self.outbox = self.outbox, []
        return out

    def on_mounting(self, step: int, mounting: FloatArray) -> None:
        """The camera mount's report R_bc (3x3, optical to body): of step ``step`` (stabilised), or the one
        report of a rigid mount (its step is ignored; later copies too)."""
        if self.stabilised:
            if self._accept(step, f"camera mounting of step {step}"):
                self._buffer(_MOUNT, step, mounting)
            return
        if self.mounting is None:
            self.mounting = mounting
            self._advance()

    def on_image(self, step: int, observed: np.ndarray | TargetDetection) -> None:
        """The camera image (RGB uint8) of step ``step``, or the ideal detector's result."""
        if not self._accept(step, f"image of step {step}"):
            return
        self._buffer(_IMAGE, step, TargetDetection.not_detected() if self.loss.drops_image(step) else observed)

    def on_odometry(self, step: int, position: FloatArray, attitude_xyzw: FloatArray, velocity: FloatArray) -> None:
        """Odometry of step ``step``: position [m, odometry frame], attitude (x, y, z, w), velocity [m/s, ENU]."""
        if self._accept(step, f"odometry of step {step}"):
            self._buffer(_ODOM, step, (position, attitude_xyzw, velocity))

    def on_neighbours(self, step: int, readings: Mapping[int, FloatArray]) -> None:
        """Proximity readings of step ``step``: ``{j: r_ij}`` [m, ENU] (the node checked the ids)."""
        if self._accept(step, f"neighbour readings of step {step}"):
            self._buffer(_NEIGHBOURS, step, dict(readings))

    def on_share(self, kind: ShareKind, sender: int, step: int, velocity: FloatArray) -> None:
        """Neighbour ``sender``'s share of ``kind`` for ``step`` [m/s, ENU] (the node checked the sender)."""
        if not self._accept(step, f"velocity share of drone {sender} step {step}", sensor=False):
            return
        if sender in self.silent:
            self.silent.discard(sender)
            self.log("info", f"drone {sender} is heard again (step {step})")
        lost = self.loss.drops_share(step, sender, int(kind))
        self.shares[kind].setdefault(step, {})[sender] = None if lost else velocity
        self._advance()

    def check_silence(self) -> None:
        """A neighbour whose share is late by share_timeout is silent: go on without it (it may come back).

        Called every poll period; it reads the clock each time (a WaitClock sees a stall only between reads)."""
        now = self.clock()
        if self.camera is None or self.predicted_result is None:
            return
        if now - self.waiting_since < self.share_timeout:
            return
        kind = ShareKind.PREDICTED if self.consensus_velocity is None else ShareKind.CONSENSUS
        got = self.shares[kind].get(self.step, {})
        late = [j for j in self.neighbour_ids if j not in got and j not in self.silent]
        if not late:
            return
        self.silent.update(late)
        what = "predicted" if kind == ShareKind.PREDICTED else "consensus"
        alone = self.silent >= set(self.neighbour_ids)
        self.log("warning",
                 f"step {self.step}: no {what} velocity from drones {late} for {self.share_timeout:.1f} s: "
                 f"going on without them{' (no neighbour left: own prediction, candidate goal)' if alone else ''}")
        self._advance()

    # ------------------------------------------------------------------ bookkeeping
    def _accept(self, step: int, what: str, *, sensor: bool = True) -> bool:
        """True when ``step`` may be buffered; logs and counts stale or future messages."""
        if self.camera is None:
            # not joined yet: the first complete sensor step will be the start; shares are judged
            # against the newest sensor step seen (the world publishes sensors before any share)
            if sensor:
                return True
            newest = max((s for buffer in self.sensors.values() for s in buffer), default=0)
            if step > newest + MAX_STEPS_AHEAD:
                self.reject(what, f"step {step} is from the future (newest sensor step {newest})")
                return False
            return True
        if step < self.step:
            if self.lockstep:
                self.reject(what, f"stale step {step}, working on step {self.step}")
            return False
        if step > self.step + MAX_STEPS_AHEAD:
            if sensor:
                # the world owns time: its sensors far ahead mean this agent fell behind (e.g. it was
                # restarted and missed shares while it was matched): join again at the world's step
                self.log("warning", f"behind the world (sensors of step {step}, working on step {self.step}): "
                                    f"joining again")
                self.camera = None
                self.predicted_result = None
                self.consensus_velocity = None
                for buffer in self.sensors.values():
                    buffer.clear()
                return True
            self.reject(what, f"step {step} is from the future (working on step {self.step})")
            return False
        return True

    def _buffer(self, kind: str, step: int, value: Any) -> None:
        self.sensors[kind][step] = value
        if (not self.lockstep and self.camera is not None and step > self.step
                and all(step in self.sensors[other] for other in self.kinds)):
            self._finish_late_step(step)
        self._advance()

    def _join(self) -> bool:
        """Build the camera core at the first step with every sensor: step 0, or later for an agent
        (re)started in a run in progress (it then starts from its odometry velocity)."""
        if self.mounting is None and not self.stabilised:
            return False
        complete = set.intersection(*(set(self.sensors[kind]) for kind in self.kinds))
        if not complete:
            return False
        first = min(complete)
        start_velocity = None if first == 0 else self.sensors[_ODOM][first][2]
        mounting = self.sensors[_MOUNT][first] if self.stabilised else self.mounting
        assert mounting is not None
        self.camera = FlyingCamera(self.config, self.agent_id, self.neighbour_ids, mounting, self.seed,
                                   start_step=first, start_velocity=start_velocity)
        for buffer in self.sensors.values():
            for old in [s for s in buffer if s < first]:
                del buffer[old]
        self.step = first
        if first > 0:
            self.log("info", f"joined the run at step {first}")
        return True

    def _ordered(self, kind: ShareKind) -> dict[int, FloatArray]:
        """Neighbour values of the step in progress, in neighbour order (fixes the float sum order)."""
        got = self.shares[kind].get(self.step, {})
        return {j: value for j in self.neighbour_ids if (value := got.get(j)) is not None}

    def _shares_complete(self, kind: ShareKind) -> bool:
        """Every neighbour that is not silent has sent its share of the step in progress (or it was lost)."""
        got = self.shares[kind].get(self.step, {})
        return all(j in got for j in self.neighbour_ids if j not in self.silent)

    def _advance(self) -> None:
        """Run every round whose inputs are complete (possibly several steps)."""
        if self.camera is None and not self._join():
            return
        while self.camera is not None:
            k = self.step
            if self.predicted_result is None:
                if not all(k in self.sensors[kind] for kind in self.kinds):
                    return
                self._round_predict()
                self.waiting_since = self.clock()
                continue
            if self.consensus_velocity is None:
                if not self._shares_complete(ShareKind.PREDICTED):
                    return
                self._round_consensus()
                self.waiting_since = self.clock()
                continue
            if not self._shares_complete(ShareKind.CONSENSUS):
                return
            self._round_decide()

    def _finish_late_step(self, newest: int) -> None:
        """Free-running: sensors of a newer step arrived; finish the current one with what we have."""
        while self.step < newest and self.camera is not None:
            if self.predicted_result is None:
                if not all(self.step in self.sensors[kind] for kind in self.kinds):
                    for buffer in self.sensors.values():  # never got this step's sensors: skip it
                        buffer.pop(self.step, None)
                    for shares in self.shares.values():
                        shares.pop(self.step, None)
                    self.camera.skip(self.step)
                    self.step += 1
                    continue
                self._round_predict()
            if self.consensus_velocity is None:
                self._round_consensus()
            self._round_decide()

    # ------------------------------------------------------------------ the three rounds
    def _round_predict(self) -> None:
        assert self.camera is not None
        k = self.step
        _, attitude, _ = self.sensors[_ODOM][k]
        observed = self.sensors[_IMAGE][k]
        mounting = self.sensors[_MOUNT][k] if self.stabilised else None
        if isinstance(observed, TargetDetection):
            result = self.camera.predict(k, attitude_xyzw=attitude, detection=observed, camera_mounting=mounting)
        else:
            result = self.camera.predict(k, attitude_xyzw=attitude, image=observed, camera_mounting=mounting)
        self.predicted_result = result
        self.outbox.append(ShareOut(ShareKind.PREDICTED, k, result.predicted_velocity))

    def _round_consensus(self) -> None:
        assert self.camera is not None
        self.consensus_velocity = self.camera.consensus(self.step, self._ordered(ShareKind.PREDICTED))
        self.outbox.append(ShareOut(ShareKind.CONSENSUS, self.step, self.consensus_velocity))

    def _round_decide(self) -> None:
        assert self.camera is not None and self.predicted_result is not None
        k = self.step
        position, _, _ = self.sensors[_ODOM][k]
        readings = self.sensors[_NEIGHBOURS][k]
        goal = self.camera.decide(
            k, position_odom=position,
            relative_positions={j: readings[j] for j in self.neighbour_ids if j in readings},
            consensus=self._ordered(ShareKind.CONSENSUS),
        )
        self.outbox.append(Decided(k, self.predicted_result, goal))
        for buffer in self.sensors.values():
            buffer.pop(k, None)
        for shares in self.shares.values():
            for old in [s for s in shares if s <= k]:
                del shares[old]
        self.predicted_result = None
        self.consensus_velocity = None
        self.step = k + 1
