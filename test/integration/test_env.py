"""launch_scripts/env.sh: processes started through it talk to each other, on loopback only (user data over
UDP on 127.0.0.1, no Fast DDS shared-memory port), and two concurrent runs get different ROS domain ids."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV_SH = REPO_ROOT / "launch_scripts" / "env.sh"
ECHO = pathlib.Path(__file__).with_name("ros_echo.py")

pytestmark = pytest.mark.ros


def _through_env(command: str, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ["bash", "-c", f'source "{ENV_SH}" && {command}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def test_message_goes_from_one_process_to_another(ros_env: dict[str, str]) -> None:
    talker = _through_env(f'exec python "{ECHO}" talk hello-flycam', ros_env)
    listener = _through_env(f'exec python "{ECHO}" listen', ros_env)
    try:
        out, err = listener.communicate(timeout=60)
        assert listener.returncode == 0, err
        text, step, domain, shm_ports = out.split()
        assert (text, step) == ("hello-flycam", "7")
        assert domain == ros_env["ROS_DOMAIN_ID"]
        assert shm_ports == "0", "the message came through Fast DDS shared memory (fastdds_profile.xml not applied)"
        assert talker.wait(timeout=60) == 0
    finally:
        for proc in (talker, listener):
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_env_keeps_dds_on_loopback(ros_env: dict[str, str]) -> None:
    env = {k: v for k, v in ros_env.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    out = subprocess.run(
        ["bash", "-c", f'source "{ENV_SH}" && echo "$ROS_AUTOMATIC_DISCOVERY_RANGE"'],
        env=env, capture_output=True, text=True, check=True, timeout=30,
    ).stdout.strip()
    assert out == "LOCALHOST"


def test_two_concurrent_runs_get_different_domain_ids() -> None:
    """Each shell sources env.sh without a domain id, reports it, and holds it until told to go."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    hold = 'echo "$ROS_DOMAIN_ID"; read -r _'
    runs = [
        subprocess.Popen(["bash", "-c", f'source "{ENV_SH}" && {hold}'], env=env, text=True,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(2)
    ]
    try:
        ids = []
        for run in runs:
            assert run.stdout is not None
            ids.append(int(run.stdout.readline()))
        assert ids[0] != ids[1]
        assert all(0 <= domain <= 101 for domain in ids)
    finally:
        for run in runs:
            run.communicate(input="\n", timeout=30)
