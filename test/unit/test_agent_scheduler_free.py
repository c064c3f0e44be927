"""Free-running rounds of the agent scheduler when sensors of one step come from several publishers.

On a PX4 drone the odometry and the camera mount come from the bridge, the image and the neighbour
readings from the camera driver and the proximity sensor (in SITL: the scene node); messages of
different publishers are not ordered, so a sensor of step k + 1 can arrive before one of step k.
Found on PX4 SITL: an agent whose step k was skipped crashed at step k + 1 ("predict(step=160) out of
order: expected predict(step=159)"), since the camera core was never told about the skip.
"""

from __future__ import annotations

import numpy as np

from flycam_agent.common.contract import ShareKind
from flycam_agent.common.scenario import Scenario
from flycam_agent.core.config import agent_config
from flycam_agent.core.detection import TargetDetection
from flycam_agent.core.scheduler import AgentScheduler, Decided, ShareOut

_LEVEL = np.array([0.0, 0.0, 0.0, 1.0])
_MOUNT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # optical to body, looking back down
_MOUNT = _MOUNT @ np.array([[1.0, 0.0, 0.0], [0.0, np.cos(1.0), -np.sin(1.0)], [0.0, np.sin(1.0), np.cos(1.0)]])


def _scheduler() -> AgentScheduler:
    config = agent_config(Scenario(n_cameras=3))
    return AgentScheduler(config, 1, (3, 2), 0, stabilised=True, lockstep=False, share_timeout=1.0)


def _sensors(s: AgentScheduler, step: int, *, skip: tuple[str, ...] = ()) -> None:
    if "image" not in skip:
        s.on_image(step, TargetDetection(detected=True, u=3.0, v=-2.0, pixel_count=40))
    if "odom" not in skip:
        s.on_odometry(step, np.array([0.08 * step, 0.0, 0.0]), _LEVEL, np.array([2.0, 0.0, 0.0]))
    if "neighbours" not in skip:
        s.on_neighbours(step, {2: np.array([-7.5, 13.0, 0.0]), 3: np.array([-7.5, -13.0, 0.0])})
    if "mount" not in skip:
        s.on_mounting(step, _MOUNT)


def _shares(s: AgentScheduler, step: int, kind: ShareKind) -> None:
    for j in (3, 2):
        s.on_share(kind, j, step, np.array([2.0, 0.1 * j, 0.0]))


def _decided(outputs: list[ShareOut | Decided]) -> list[int]:
    return [out.step for out in outputs if isinstance(out, Decided)]


def test_a_step_whose_sensors_never_all_came_is_skipped_and_the_next_one_is_flown() -> None:
    s = _scheduler()
    _sensors(s, 0)
    _shares(s, 0, ShareKind.PREDICTED)
    _shares(s, 0, ShareKind.CONSENSUS)
    assert _decided(s.take_outputs()) == [0]
    _sensors(s, 1, skip=("odom",))  # the odometry of step 1 never comes
    _sensors(s, 2)  # every sensor of step 2: step 1 is given up
    out = s.take_outputs()
    assert _decided(out) == []
    assert [o.step for o in out if isinstance(o, ShareOut)] == [2]  # round 1 of step 2 ran (nothing of step 1)
    assert s.step == 2
    _shares(s, 2, ShareKind.PREDICTED)
    _shares(s, 2, ShareKind.CONSENSUS)
    assert _decided(s.take_outputs()) == [2]
    assert s.camera is not None and s.camera.next_step == 3


def test_one_sensor_of_the_next_step_does_not_end_a_step_still_receiving_its_own() -> None:
    s = _scheduler()
    _sensors(s, 0)
    _shares(s, 0, ShareKind.PREDICTED)
    _shares(s, 0, ShareKind.CONSENSUS)
    s.take_outputs()
    _sensors(s, 1, skip=("image",))  # the image of step 1 is still on its way ...
    s.on_odometry(2, np.array([0.16, 0.0, 0.0]), _LEVEL, np.array([2.0, 0.0, 0.0]))  # ... when odometry of 2 comes
    assert s.step == 1 and s.take_outputs() == []
    s.on_image(1, TargetDetection(detected=True, u=3.0, v=-2.0, pixel_count=40))
    assert [o.step for o in s.take_outputs()] == [1]  # step 1 runs with its own image
    _shares(s, 1, ShareKind.PREDICTED)
    _shares(s, 1, ShareKind.CONSENSUS)
    assert _decided(s.take_outputs()) == [1]


def test_a_step_without_shares_is_finished_once_the_next_one_is_complete() -> None:
    s = _scheduler()
    _sensors(s, 0)
    s.take_outputs()
    _sensors(s, 1)  # no shares of step 0 came: finished with the agent's own prediction
    out = s.take_outputs()
    assert _decided(out) == [0]
    assert [(o.kind, o.step) for o in out if isinstance(o, ShareOut)] == [(ShareKind.CONSENSUS, 0),
                                                                          (ShareKind.PREDICTED, 1)]
