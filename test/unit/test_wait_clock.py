"""WaitClock: timeouts measured on it fire for a peer that stopped answering, not for a stall of the waiting
process or of the machine (issue 20: load must never change an outcome). The clock, and the two waits built on
it: an agent's share_timeout (AgentScheduler) and the world's step_timeout (WorldHost)."""

from __future__ import annotations

import numpy as np
import pytest

from flycam_agent.common.contract import ShareKind
from flycam_agent.common.scenario import Scenario
from flycam_agent.common.wait_clock import STALL_LOG_PERIOD_S, STALL_LOG_S, WaitClock, logged_wait_clock
from flycam_agent.core.config import agent_config
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.scheduler import AgentScheduler, Decided, ShareOut
from flycam_world.core.host import DISCOVERY_SETTLE_S, WorldHost
from flycam_world.core.world import WorldConfig
from flycam_world.kinematic.world import KinematicWorld

POLL_S = 0.05  # the nodes' poll period


class FakeTime:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _poll(clock: WaitClock, source: FakeTime, seconds: float, check: object = None) -> None:
    """Advance ``source`` by ``seconds`` in POLL_S polls, reading ``clock`` (or calling ``check``) at each."""
    for _ in range(round(seconds / POLL_S)):
        source.now += POLL_S
        check() if callable(check) else clock()


def test_the_clock_follows_its_source_while_read_often_and_counts_a_gap_as_at_most_max_gap() -> None:
    source = FakeTime()
    clock = WaitClock(max_gap=0.5, source=source)
    start = clock()
    _poll(clock, source, 2.0)
    assert clock() - start == pytest.approx(2.0)
    source.now += 7.0  # the process (or the machine) was not running for 7 s
    assert clock() - start == pytest.approx(2.5)
    assert clock.stalls == 1 and clock.longest_stall == pytest.approx(7.0)
    source.now -= 1.0  # a source that goes back (it must not) does not take the clock back
    assert clock() - start == pytest.approx(2.5)


def test_a_bad_max_gap_is_refused() -> None:
    with pytest.raises(ValueError, match="max_gap must be > 0"):
        WaitClock(max_gap=0.0)


def test_long_stalls_are_logged_at_most_once_per_period_and_short_ones_not() -> None:
    logs: list[tuple[str, str]] = []
    source = FakeTime()
    clock = logged_wait_clock(lambda level, message: logs.append((level, message)), source=source)
    source.now += 0.8  # over max_gap, under STALL_LOG_S: counted short, not logged
    clock()
    source.now += STALL_LOG_S + 2.0
    clock()
    assert clock.stalls == 2
    assert len(logs) == 1 and logs[0][0] == "warning" and "3.0 s" in logs[0][1], logs
    source.now += 2.0  # a second long stall soon after: counted, not logged yet
    clock()
    source.now += STALL_LOG_PERIOD_S
    clock()
    assert len(logs) == 2 and "1 more such stalls" in logs[1][1], logs


# ---------------------------------------------------------------------------------------------- AgentScheduler
_LEVEL = np.array([0.0, 0.0, 0.0, 1.0])
_MOUNT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _scheduler(clock: WaitClock) -> AgentScheduler:
    config = agent_config(Scenario(n_cameras=3))
    return AgentScheduler(config, 1, (3, 2), 0, stabilised=True, lockstep=True, share_timeout=1.0, clock=clock)


def _step0_waiting_for_drone_2(s: AgentScheduler) -> None:
    s.on_image(0, TargetDetection(detected=True, u=3.0, v=-2.0, pixel_count=40))
    s.on_odometry(0, np.zeros(3), _LEVEL, np.array([2.0, 0.0, 0.0]))
    s.on_neighbours(0, {2: np.array([-7.5, 13.0, 0.0]), 3: np.array([-7.5, -13.0, 0.0])})
    s.on_mounting(0, _MOUNT)
    s.on_share(ShareKind.PREDICTED, 3, 0, np.array([2.0, 0.3, 0.0]))  # drone 3 answered, drone 2 not yet
    assert [type(o) for o in s.take_outputs()] == [ShareOut]


@pytest.mark.parametrize("stall_s", [1.5, 30.0])
def test_a_stall_while_an_agent_waits_for_a_share_does_not_make_the_neighbour_silent(stall_s: float) -> None:
    source = FakeTime()
    clock = WaitClock(source=source)
    s = _scheduler(clock)
    _step0_waiting_for_drone_2(s)
    _poll(clock, source, 0.3, s.check_silence)
    source.now += stall_s  # everything stopped (a paused VM): the share of drone 2 is on its way
    s.check_silence()
    assert s.silent == set()
    s.on_share(ShareKind.PREDICTED, 2, 0, np.array([2.0, 0.2, 0.0]))
    s.on_share(ShareKind.CONSENSUS, 3, 0, np.array([2.0, 0.3, 0.0]))
    s.on_share(ShareKind.CONSENSUS, 2, 0, np.array([2.0, 0.2, 0.0]))
    assert [type(o) for o in s.take_outputs()] == [ShareOut, Decided]


def test_a_neighbour_that_stopped_answering_is_silent_after_share_timeout_of_polling() -> None:
    source = FakeTime()
    clock = WaitClock(source=source)
    s = _scheduler(clock)
    _step0_waiting_for_drone_2(s)
    _poll(clock, source, 0.9, s.check_silence)
    assert s.silent == set()
    _poll(clock, source, 0.2, s.check_silence)  # 1.1 s awake and waiting
    assert s.silent == {2}


def test_on_the_plain_monotonic_clock_the_same_stall_would_have_made_it_silent() -> None:
    """The failure mode this guards against (seen once under a CPU hog: a T1 run with loss diverged from the
    reference at step 22 with 0 step timeouts)."""
    source = FakeTime()
    s = _scheduler(source)  # type: ignore[arg-type]  (any monotonic callable)
    _step0_waiting_for_drone_2(s)
    source.now += 1.5
    s.check_silence()
    assert s.silent == {2}


# ---------------------------------------------------------------------------------------------- WorldHost
class _Port:
    def __init__(self) -> None:
        self.published: list[int] = []
        self.logs: list[tuple[str, str]] = []

    def publish_observation(self, observation: object) -> None:
        self.published.append(observation.step)  # type: ignore[attr-defined]

    def publish_image(self, *_: object) -> None:
        raise AssertionError("projection mode publishes no image")

    def goal_publishers(self, agent_id: int) -> int:
        return 1

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))


def test_a_stall_while_the_world_waits_for_goals_is_not_a_step_timeout() -> None:
    source = FakeTime()
    wait_clock = WaitClock(source=source)
    world = KinematicWorld(WorldConfig(n_cameras=3, steps=4, camera_mode="projection"))
    port = _Port()
    host = WorldHost(world, port, lockstep=True, need_recorder=False, step_timeout=1.0, start_timeout=5.0,
                     clock=source, wait_clock=wait_clock)
    for i in (1, 2, 3):
        host.on_ready(f"fc{i}")
    source.now += DISCOVERY_SETTLE_S
    assert host.check_start() and port.published == [0]
    _poll(wait_clock, source, 0.3, host.check_timeout)
    source.now += 20.0  # a stall of the machine, far over step_timeout
    host.check_timeout()
    assert host.timeouts == 0 and port.published == [0]
    _poll(wait_clock, source, 1.0, host.check_timeout)  # then nobody answers for step_timeout
    assert host.timeouts == 1 and port.published == [0, 1]
