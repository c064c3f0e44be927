"""Stopping a run at any moment (SIGINT or SIGTERM to the launch script) leaves a readable bag
holding every step up to the stop, and no process of the run.

The run is T1 (2000 steps), stopped once the bag file has grown past a few hundred kB, i.e. well
inside the run. The bag is read back with rosbags (flycam_tools.bag) and with the `mcap`
package's own reader. The kinematic runs are under a CPU hog (one busy loop per core, test/integration/load.py);
the time limits scale with the measured slowdown.
"""

from __future__ import annotations

import collections
import os
import pathlib
import signal
import subprocess
import time

import pytest
from mcap.reader import make_reader

from flycam_tools.bag import iter_messages, read_run

from .load import scaled
from .runs import RUN_FORMATION

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N = 6
GROWN_BYTES = 400_000
TIMEOUT_S = 120.0  # [s] on an idle machine: the run to get going
STOP_S = 60.0  # [s] on an idle machine: the launch script to stop everything after the signal


def _processes_mentioning(text: str) -> list[str]:
    found = []
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(f"{proc.name}: {cmdline}")
    return found


@pytest.mark.parametrize(("world", "machine"), [("pybullet", "idle"), ("kinematic", "hog")], indirect=["machine"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stop_mid_run_keeps_every_step(tmp_path: pathlib.Path, ros_env: dict[str, str], sig: int, world: str,
                                       machine: float) -> None:
    out = tmp_path / "run"
    script = subprocess.Popen(
        ["bash", str(RUN_FORMATION), "--out", str(out), "--world", world, "--scenario", "t1", "--n", str(N),
         "--camera", "projection"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + scaled(TIMEOUT_S, machine)
        bag_file: pathlib.Path | None = None
        while time.monotonic() < deadline and script.poll() is None:
            files = list((out / "bag").glob("*.mcap")) if (out / "bag").is_dir() else []
            if files and files[0].stat().st_size > GROWN_BYTES:
                bag_file = files[0]
                break
            time.sleep(0.1)
        assert bag_file is not None, "the run did not get going"
        script.send_signal(sig)
        _, err = script.communicate(timeout=scaled(STOP_S, machine))
    finally:
        if script.poll() is None:
            script.kill()
            script.wait()
    assert script.returncode != 0, "a stopped run must not report success"
    assert "interrupted" in err
    assert _processes_mentioning(str(out)) == []
    record = read_run(out / "bag")  # rosbags: metadata and every message readable
    assert record.ground_truth is not None
    assert (record.run_status or "").startswith("stopped at step"), record.run_status  # not "complete"
    steps = record.ground_truth.steps
    assert len(steps) > 10 and list(steps) == list(range(len(steps)))
    assert len(steps) < 2000, "the stop came after the end"
    # every step before the stop is complete: 7 N + 2 messages (the last step may be cut)
    per_step: collections.Counter[int] = collections.Counter()
    infos = 0
    for topic, _type, stamp, _msg in iter_messages(out / "bag", raw=True):
        # the run's own messages: not the recorder's acks and 3D scene, nor the latched camera mountings and infos
        if topic.endswith("/camera/camera_info"):
            infos += 1
        elif topic not in ("/flycam/step_ack", "/tf", "/tf_static", "/flycam/markers") and \
                not topic.endswith("/camera/mounting"):
            per_step[round(stamp / 40_000_000)] += 1
    last = max(per_step)
    assert all(per_step[k] == 7 * N + 2 for k in range(last)), {k: c for k, c in per_step.items() if c != 7 * N + 2}
    assert infos == N  # once per drone
    # the mcap package reads the file to its end as well
    with bag_file.open("rb") as handle:
        count = sum(1 for _ in make_reader(handle).iter_messages())
    assert count == sum(record.message_counts.values())
