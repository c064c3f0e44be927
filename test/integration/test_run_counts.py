"""N = 12 on T1, rendered, lockstep: the bag holds exactly one message of every kind per drone and step.

Counted from the bag by step (the step of a message is its header stamp / dk, the stamp of step k
being exactly k dk): N images per step for every step, exactly one goal per drone per step (and
its ``step`` field agrees with its stamp), one of every other per-step topic, one step ack per step,
the camera info once per drone (latched, stamped 0), and the camera mounting: one per drone and step
for a stabilised mount (locked, the default), one latched per drone for a rigid camera; and the
recorder's 3D scene: one /tf and one /flycam/markers per step, one /tf_static. Run on both world
implementations: each must keep the lockstep contract. The pybullet run is under a CPU hog (one busy loop per
core, test/integration/load.py): load must not change the counts; its time limit scales with the measured slowdown.
"""

from __future__ import annotations

import collections
import pathlib
import re

import pytest

from flycam_agent.common.contract import STABILISED_MOUNTS
from flycam_agent.common.scenario import load_scenario
from flycam_tools.bag import CLOCK_TOPIC, expected_topics, iter_messages

from .load import scaled
from .runs import run_formation

pytestmark = [pytest.mark.ros]

N = 12
STEPS = 60
NS_PER_STEP = 40_000_000  # dk = 0.04 s
MOUNTING_SUFFIX = "camera/mounting"
CAMERA_INFO_SUFFIX = "camera/camera_info"
SCENE_TOPICS = ("/tf", "/flycam/markers")  # the recorder's 3D scene, one message per step
_DRONE_TOPIC = re.compile(r"^/fc(\d+)/(.+)$")


def _stamp_ns(topic: str, msg: object) -> int:
    stamp = msg.clock if topic == CLOCK_TOPIC else msg.header.stamp  # type: ignore[attr-defined]
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


RUN_TIMEOUT_S = 300.0  # [s] on an idle machine


@pytest.mark.parametrize(("world", "mount", "machine"), [("pybullet", "locked", "hog"), ("kinematic", "rigid", "idle")],
                         indirect=["machine"])
def test_one_message_per_topic_drone_and_step(tmp_path: pathlib.Path, ros_env: dict[str, str], world: str,
                                              mount: str, machine: float) -> None:
    out = tmp_path / "run"
    run_formation(out, ["--world", world, "--scenario", "t1", "--n", str(N), "--camera", "rendered", "--lockstep",
                        "--mount", mount, "--set", f"steps={STEPS}"], env=ros_env,
                  timeout_s=scaled(RUN_TIMEOUT_S, machine))
    scenario = load_scenario(out / "scenario.yaml")
    assert (scenario.n_cameras, scenario.trajectory, scenario.camera_mode, scenario.lockstep) == (N, "T1", "rendered",
                                                                                                  True)
    per_step: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    images: collections.Counter[int] = collections.Counter()
    goals: collections.Counter[tuple[int, int]] = collections.Counter()
    mountings: collections.Counter[tuple[int, int]] = collections.Counter()  # (stamp step, drone)
    infos: collections.Counter[tuple[int, int]] = collections.Counter()  # (stamp step, drone)
    scene: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    for topic, _msgtype, record_ns, msg in iter_messages(out / "bag"):
        if topic in (*SCENE_TOPICS, "/tf_static"):  # TFMessage and MarkerArray have no header of their own
            stamps = {_stamp_ns(topic, t) for t in (msg.transforms if topic != SCENE_TOPICS[1] else msg.markers)}
            assert stamps == {record_ns}, f"{topic}: stamps {stamps} in a message recorded at {record_ns} ns"
            scene[topic][record_ns // NS_PER_STEP] += 1
            continue
        stamp = _stamp_ns(topic, msg)
        match = _DRONE_TOPIC.match(topic)
        if match and match.group(2) in (MOUNTING_SUFFIX, CAMERA_INFO_SUFFIX):
            assert stamp % NS_PER_STEP == 0, f"{topic}: stamp {stamp} ns is not a step time"
            latched = mountings if match.group(2) == MOUNTING_SUFFIX else infos
            latched[(stamp // NS_PER_STEP, int(match.group(1)))] += 1
            continue
        assert stamp % NS_PER_STEP == 0, f"{topic}: stamp {stamp} ns is not a step time"
        assert record_ns == stamp, f"{topic}: recorded at {record_ns} ns, stamped {stamp} ns"
        step = stamp // NS_PER_STEP
        per_step[topic][step] += 1
        if match and match.group(2) == "camera/image_raw":
            images[step] += 1
        elif match and match.group(2) == "goal":
            drone = int(match.group(1))
            assert msg.agent_id == drone and msg.step == step, f"{topic}: goal of {msg.agent_id} step {msg.step}"
            goals[(step, drone)] += 1

    every_step = set(range(STEPS))
    assert set(images) == every_step, f"steps with images: {sorted(set(images) ^ every_step)} differ"
    assert all(images[k] == N for k in every_step), {k: c for k, c in images.items() if c != N}
    assert set(goals) == {(k, i) for k in every_step for i in range(1, N + 1)}
    assert set(goals.values()) == {1}, {key: c for key, c in goals.items() if c != 1}
    per_step_topics = [t for t in expected_topics(range(1, N + 1)) if not t.endswith(CAMERA_INFO_SUFFIX)]
    for topic in per_step_topics:  # 7 N + 2 per-step topics and the acks
        counts = per_step.get(topic, collections.Counter())
        assert set(counts) == every_step and set(counts.values()) == {1}, f"{topic}: {dict(counts)}"
    assert set(per_step) == set(per_step_topics), "the bag holds unexpected topics"
    assert infos == {(0, i): 1 for i in range(1, N + 1)}, f"camera infos (step, drone): {dict(infos)}"
    if scenario.camera_mount in STABILISED_MOUNTS:
        assert mountings == {(k, i): 1 for k in every_step for i in range(1, N + 1)}
    else:
        assert mountings == {(0, i): 1 for i in range(1, N + 1)}
    for topic in SCENE_TOPICS:
        assert scene[topic] == {k: 1 for k in every_step}, f"{topic}: {dict(scene[topic])}"
    assert scene["/tf_static"] == {0: 1 if scenario.camera_mount in STABILISED_MOUNTS else 1 + N}
    print(f"{world}, slowdown {machine:.2f}: {STEPS} steps x {N} drones, {sum(images.values())} images, "
          f"{sum(goals.values())} goals, "
          f"{sum(sum(c.values()) for c in per_step.values())} per-step messages")
