"""Shared pytest configuration for flycam.

Tests that need DDS run inside launch_scripts/run_tests.sh (or `make test`), which sources
launch_scripts/env.sh: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of this run.
"""

from __future__ import annotations

import fcntl
import os
import pathlib
from collections.abc import Iterator

import pytest
from integration.load import HOG_ENV, CpuHog, slowdown

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """The environment of this test run, checked to be loopback-only with a domain id."""
    env = dict(os.environ)
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST" or "ROS_DOMAIN_ID" not in env:
        pytest.fail("DDS tests must run through launch_scripts/run_tests.sh (source launch_scripts/env.sh)")
    return env


DOMAIN_LOCK_DIR = pathlib.Path("/tmp/flycam-domains")
MAX_DOMAIN_ID = 101


@pytest.fixture
def fresh_ros_env(ros_env: dict[str, str]) -> Iterator[dict[str, str]]:
    """``ros_env`` with a ROS_DOMAIN_ID of its own for this test (claimed like env.sh does, with flock).

    For tests that SIGKILL a DDS process: Fast DDS can leave the killed participant's shared-memory
    port behind, and a participant started later on the same domain may then get no data (seen
    once in ~10 runs when two killed-agent tests shared a domain). A domain of its own per test
    keeps them apart.
    """
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for domain in range(MAX_DOMAIN_ID + 1):
        handle = (DOMAIN_LOCK_DIR / f"{domain}.lock").open("a")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            yield {**ros_env, "ROS_DOMAIN_ID": str(domain)}
        finally:
            handle.close()  # releases the lock
        return
    pytest.fail(f"no free ROS_DOMAIN_ID in 0..{MAX_DOMAIN_ID}")


@pytest.fixture
def machine(request: pytest.FixtureRequest) -> Iterator[float]:
    """The machine a test runs on, chosen with ``@pytest.mark.parametrize("machine", [...], indirect=True)``:
    ``"idle"`` (as it is) or ``"hog"`` (a :class:`CpuHog`: one busy loop per core for the test's duration, none
    when one is already running). Yields the measured slowdown (:func:`slowdown`, >= 1) to scale wall-clock
    limits with."""
    if getattr(request, "param", "idle") == "hog" and HOG_ENV not in os.environ:
        with CpuHog():
            yield slowdown()
    else:
        yield slowdown()
