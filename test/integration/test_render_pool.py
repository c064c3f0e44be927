"""Render worker pool: bit-identical images, streaming, validation, and no worker outlives its owner.

The pool (flycam_world.render_pool) renders in other processes what World renders in its own
pybullet client; every image must equal the serial one bit for bit, drones included (the
TinyRenderer draws their collision boxes). Workers must be gone after close, after SIGINT or
SIGTERM of the owner and even after SIGKILL of the owner; the world node must stop them on
SIGINT/SIGTERM.
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator

import numpy as np
import pytest

from flycam_agent.geometry import look_at_optical
from flycam_agent.scenario import Scenario, scenario_to_yaml
from flycam_world.core.cameras import render_rgb
from flycam_world.core.scene import DroneGoal, ScenePose, World, WorldConfig
from flycam_world.render_pool import RenderPool, RenderPoolError, default_render_workers

SEED = 11
STEPS = 12
#: a pixel this bright on all channels is the white drone box (the ground is darker, the target red)
DRONE_WHITE = 200
GONE_TIMEOUT_S = 10.0
START_TIMEOUT_S = 60.0


def _random_goals(world: World, rng: np.random.Generator) -> dict[int, DroneGoal]:
    """Goals that make the drones accelerate and tilt differently (so the cameras swing)."""
    goals = {}
    for i, seen in world.sense(images=False).agents.items():
        velocity = np.array([2.0, 0.0, 0.0]) + rng.uniform(-1.5, 1.5, size=3) * np.array([1.0, 1.0, 0.2])
        heading = np.array([1.0, rng.uniform(-0.5, 0.5), 0.0])
        goals[i] = DroneGoal(position=seen.odometry.position + velocity * 0.04, velocity=velocity, heading=heading)
    return goals


def _gone(pid: int) -> bool:
    """True when ``pid`` has exited (a zombie waiting for its reaper counts as exited)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return fields[0] in ("Z", "X")


def _wait_gone(pids: list[int], timeout_s: float = GONE_TIMEOUT_S) -> list[int]:
    """The pids still running after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [pid for pid in pids if not _gone(pid)]
        if not alive:
            return []
        time.sleep(0.05)
    return [pid for pid in pids if not _gone(pid)]


def _parent(pid: int) -> int:
    return int(pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


@pytest.fixture(scope="module")
def worlds() -> Iterator[tuple[World, World]]:
    # rigid cameras swing with the random goals' tilts, so some of them see other drones (a locked one
    # keeps looking at the target's start and never does)
    config = WorldConfig(n_cameras=6, steps=STEPS, camera_mount="rigid")
    with World(config) as serial, World(config, render_workers=2) as pooled:
        yield serial, pooled


def test_pool_images_equal_serial_images_bit_for_bit(worlds: tuple[World, World]) -> None:
    serial, pooled = worlds
    assert pooled.render_workers == 2 and len(set(pooled.render_worker_pids)) == 2
    rng = np.random.default_rng(SEED)
    drone_pixels = 0
    for _ in range(STEPS):
        expected = serial.sense()
        got = pooled.sense()
        assert got.step == expected.step
        for i, seen in expected.agents.items():
            assert seen.image is not None and got.agents[i].image is not None
            assert got.agents[i].image.dtype == np.uint8 and got.agents[i].image.shape == (100, 100, 3)
            np.testing.assert_array_equal(got.agents[i].image, seen.image, err_msg=f"step {got.step} camera {i}")
            drone_pixels += int(np.all(seen.image >= DRONE_WHITE, axis=2).sum())
        np.testing.assert_array_equal(got.ground_truth.drone_positions, expected.ground_truth.drone_positions)
        goals = _random_goals(serial, rng)
        serial.apply(goals)
        pooled.apply(goals)
    assert drone_pixels > 0, "no camera saw a drone: the test would not notice a replica without drones"


def test_pool_draws_the_drones_like_the_world(worlds: tuple[World, World]) -> None:
    """A camera 3 m from drone 1 looking at it: the box fills part of the image, in both renderers."""
    serial, _ = worlds
    drone = serial.sense(images=False).ground_truth.drone_positions[0]
    eyes = [drone + np.array([-3.0, 0.5, 1.0]), drone + np.array([0.5, 2.5, -0.8])]
    poses = [(eye, look_at_optical(eye, drone)) for eye in eyes]
    with RenderPool(serial.visual_scene, serial.camera, 1) as pool:
        images = pool.render(serial.scene_pose(), poses)
    for (eye, rotation), image in zip(poses, images, strict=True):
        expected = render_rgb(serial.client_id, eye, rotation, serial.camera)
        np.testing.assert_array_equal(image, expected)
        assert int(np.all(expected >= DRONE_WHITE, axis=2).sum()) > 50  # the box is there


def test_images_as_ready_streams_every_camera_once(worlds: tuple[World, World]) -> None:
    _, pooled = worlds
    first = list(pooled.images_as_ready())
    assert sorted(i for i, _ in first) == list(pooled.agent_ids)
    again = dict(pooled.images_as_ready())  # already rendered: the same arrays, nothing re-rendered
    observation = pooled.sense()
    for i, image in first:
        assert again[i] is image
        assert observation.agents[i].image is image
    assert all(seen.image is None for seen in pooled.sense(images=False).agents.values())


def test_uneven_split_three_workers_four_cameras() -> None:
    config = WorldConfig(n_cameras=4, steps=3, trajectory="ST")
    rng = np.random.default_rng(SEED + 1)
    with World(config) as serial, World(config, render_workers=3) as pooled:
        for _ in range(3):
            expected = serial.sense()
            got = pooled.sense()
            for i, seen in expected.agents.items():
                np.testing.assert_array_equal(got.agents[i].image, seen.image)
            goals = _random_goals(serial, rng)
            serial.apply(goals)
            pooled.apply(goals)


def test_projection_mode_starts_no_workers() -> None:
    with World(WorldConfig(n_cameras=3, steps=2, camera_mode="projection"), render_workers=2) as world:
        assert world.render_workers == 0 and world.render_worker_pids == ()
        assert world.render_pool_ready()
        assert list(world.images_as_ready()) == []


def test_validation_and_default_size(worlds: tuple[World, World]) -> None:
    serial, _ = worlds
    with pytest.raises(ValueError, match="render_workers must be an integer >= 0, got -1"):
        World(WorldConfig(n_cameras=3, steps=1), render_workers=-1)
    with pytest.raises(ValueError, match="workers must be an integer >= 1, got 0"):
        RenderPool(serial.visual_scene, serial.camera, 0)
    with pytest.raises(ValueError, match="start_method must be one of"):
        RenderPool(serial.visual_scene, serial.camera, 1, start_method="fork")
    with pytest.raises(ValueError, match="n_cameras must be a positive integer"):
        default_render_workers(0)
    assert default_render_workers(12, cpu_count=1) == 0
    assert default_render_workers(12, cpu_count=2) == 2
    assert default_render_workers(12, cpu_count=16) == 2
    assert default_render_workers(1, cpu_count=16) == 1
    with RenderPool(serial.visual_scene, serial.camera, 1) as pool:
        pose = serial.scene_pose()
        wrong = ScenePose(target_position=pose.target_position, drone_positions=pose.drone_positions[:2],
                          drone_orientations=pose.drone_orientations[:2])
        with pytest.raises(ValueError, match="a pose of 2 drones for a scene of 6"):
            pool.submit(wrong, [])
        with pytest.raises(ValueError, match="pose 0 must be a finite 3-vector"):
            pool.submit(pose, [(np.array([0.0, 0.0, np.nan]), np.eye(3))])
    assert pool.closed
    with pytest.raises(RenderPoolError, match="closed"):
        pool.ready()


def test_close_stops_workers_and_a_dead_worker_is_reported(worlds: tuple[World, World]) -> None:
    serial, _ = worlds
    pool = RenderPool(serial.visual_scene, serial.camera, 2)
    pool.wait_ready()
    pids = list(pool.pids)
    os.kill(pids[0], signal.SIGKILL)
    eye = np.array([0.0, -20.0, 10.0])
    poses = [(eye, look_at_optical(eye, np.zeros(3)))] * 2
    with pytest.raises(RenderPoolError, match=rf"render worker {pids[0]} (died|exited)"):
        pool.render(serial.scene_pose(), poses)
    pool.close()
    pool.close()  # idempotent
    assert _wait_gone(pids) == []


OWNER_SCRIPT = textwrap.dedent(
    """
    import signal
    import time

    from flycam_world.core.scene import World, WorldConfig


    def main():
        with World(WorldConfig(n_cameras=4, steps=3), render_workers=2) as world:
            world.sense()  # the workers are up and have rendered a step
            print(" ".join(str(pid) for pid in world.render_worker_pids), flush=True)
            time.sleep(120)


    if __name__ == "__main__":
        main()
    """
)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_workers_do_not_outlive_their_owner(tmp_path: pathlib.Path, sig: signal.Signals) -> None:
    script = tmp_path / "owner.py"
    script.write_text(OWNER_SCRIPT)
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert owner.stdout is not None
        line = owner.stdout.readline()
        pids = [int(pid) for pid in line.split()]
        assert len(pids) == 2, f"owner printed {line!r}; stderr: {owner.stderr.read() if owner.stderr else ''}"
        forkserver = _parent(pids[0])
        assert forkserver != owner.pid and _parent(forkserver) == owner.pid  # workers fork from the forkserver
        owner.send_signal(sig)
        owner.wait(timeout=GONE_TIMEOUT_S)
        assert _wait_gone([*pids, forkserver]) == []
    finally:
        if owner.poll() is None:
            owner.kill()
            owner.wait()


# ---------------------------------------------------------------------------- the world node


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_world_node_stops_its_workers_on_signal(tmp_path: pathlib.Path, ros_env: dict[str, str],
                                               sig: signal.Signals) -> None:
    params = tmp_path / "scenario.yaml"
    params.write_text(scenario_to_yaml(Scenario(n_cameras=4, steps=5)))
    log = tmp_path / "world.log"
    with log.open("w") as out:
        node = subprocess.Popen(
            [sys.executable, "-m", "flycam_world.node", "--ros-args", "--params-file", str(params),
             "-p", "use_sim_time:=true", "-p", "render_workers:=2", "-p", f"start_timeout:={START_TIMEOUT_S}"],
            stdout=out, stderr=subprocess.STDOUT, env=ros_env,
        )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        match = None
        while match is None and time.monotonic() < deadline and node.poll() is None:
            match = re.search(r"render workers: 2 \(pids (\d+) (\d+)\)", log.read_text())
            time.sleep(0.05)
        assert match is not None, f"no worker pids in the world log:\n{log.read_text()}"
        pids = [int(match.group(1)), int(match.group(2))]
        assert not any(_gone(pid) for pid in pids)
        node.send_signal(sig)
        code = node.wait(timeout=GONE_TIMEOUT_S + 5.0)
        assert _wait_gone(pids) == [], log.read_text()
        assert code in (0, 130), f"exit code {code}:\n{log.read_text()}"
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()


@pytest.mark.ros
def test_render_workers_setting() -> None:
    from flycam_world.node import RENDER_WORKERS_ENV, render_workers_setting

    assert render_workers_setting(3, 6, environ={}) == 3
    assert render_workers_setting(0, 6, environ={RENDER_WORKERS_ENV: "2"}) == 0  # an explicit value wins
    assert render_workers_setting(-1, 6, environ={RENDER_WORKERS_ENV: "1"}) == 1
    assert render_workers_setting(-1, 6, environ={}) == default_render_workers(6)
    with pytest.raises(ValueError, match="FLYCAM_RENDER_WORKERS='two' is not an integer"):
        render_workers_setting(-1, 6, environ={RENDER_WORKERS_ENV: "two"})
    with pytest.raises(ValueError, match="render_workers=-2 must be >= 0"):
        render_workers_setting(-2, 6, environ={})


@pytest.mark.ros
def test_step_profile_sums_phases() -> None:
    from flycam_world.node import StepProfile

    profile = StepProfile()
    profile.add("fly", 0.004, 0.003)
    profile.add("images", 0.006, 0.001)
    profile.add("images", -1.0)  # a clock step backwards is not negative time
    profile.steps = 2
    line = profile.summary()
    assert "fly 2.00, sense 0.00, images 3.00," in line and "(sum 5.00)" in line
    assert "node thread CPU: fly 1.50, sense 0.00, images 0.50," in line and "(sum 2.00)" in line
    with pytest.raises(ValueError, match="unknown phase 'render'"):
        profile.add("render", 1.0)
