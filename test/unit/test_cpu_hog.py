"""The tests' CPU hog (test/integration/load.py): busy when entered, named in the environment, gone by PID on exit."""

from __future__ import annotations

import os
import pathlib

from integration.load import BUSY_CPU_S, HOG_ENV, CpuHog, cpu_seconds


def test_the_hog_is_busy_when_entered_and_stopped_by_pid_on_exit() -> None:
    ticks = os.sysconf("SC_CLK_TCK")
    with CpuHog(processes=2, limit_s=30) as hog:
        pids = hog.pids
        assert len(pids) == 2 and os.environ[HOG_ENV] == " ".join(map(str, pids))
        assert all(cpu_seconds(pid, ticks) >= BUSY_CPU_S for pid in pids)  # a slowdown measured now sees the load
    assert HOG_ENV not in os.environ
    assert not any(pathlib.Path(f"/proc/{pid}").exists() for pid in pids)  # stopped and reaped
