"""Shared pytest configuration for flycam.

Tests that need DDS run inside launch_scripts/run_tests.sh (or `make test`), which sources
launch_scripts/env.sh: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of this run.
"""

from __future__ import annotations

import os
import pathlib

import pytest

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
