"""A bounded CPU hog for tests that must give the same outcome on a busy machine, and a measure of the load.

:class:`CpuHog` starts one busy-loop process per core (``nice`` 0, the tests' own priority), each with a
hard limit: it stops itself after ``limit_s`` of wall time, and the kernel stops it (RLIMIT_CPU) after as
much CPU time, so a test that dies cannot leave a hog behind for long. The hog stops them by PID on exit.

:func:`slowdown` measures what the load does to this process right now: the wall time a fixed amount of
CPU work takes over the CPU time it took (1.0 on an idle core, about 2 with two busy loops per core).
Tests scale their wall-clock limits with it (:func:`scaled`) instead of guessing a fixed one.
"""

from __future__ import annotations

import os
import pathlib
import resource
import signal
import subprocess
import sys
import time
from types import TracebackType

__all__ = ["HOG_ENV", "CpuHog", "cpu_seconds", "scaled", "slowdown"]

HOG_ENV = "FLYCAM_CPU_HOG_PIDS"
"""Set (to the PIDs) while a :class:`CpuHog` runs; a test that wants load and sees it set starts no second hog."""
DEFAULT_LIMIT_S = 900.0
"""[s] hard limit of every hog process (wall time, and CPU time through RLIMIT_CPU)."""
CALIBRATION_CPU_S = 0.2
"""[s] of CPU work timed by :func:`slowdown`."""
STARTUP_TIMEOUT_S = 10.0
"""[s] at most this long :class:`CpuHog` waits for its processes to be busy."""
BUSY_CPU_S = 0.1
"""[s] of CPU each hog process has used when it counts as busy."""
MAX_SLOWDOWN = 6.0
"""Cap of :func:`slowdown` (a measurement disturbed by a pause of the whole machine stays bounded)."""

_BUSY_LOOP = """
import sys, time
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline:
    sum(range(1000))
"""


def cpu_seconds(pid: int, ticks_per_s: int) -> float:
    """CPU time [s] (user + system) process ``pid`` has used so far; 0 when it is gone."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / ticks_per_s  # utime, stime (fields 14, 15 of proc(5))


def _limit_cpu(limit_s: float) -> None:
    seconds = int(limit_s) + 1
    resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds))


class CpuHog:
    """``processes`` busy loops (default: one per core) for at most ``limit_s`` [s] each; a context manager.

    Entering starts them (PIDs in :attr:`pids`, and in ``os.environ[HOG_ENV]`` so that child tests see the
    load is already there); leaving sends SIGTERM to each by PID and reaps it (SIGKILL after 5 s).
    """

    def __init__(self, processes: int | None = None, limit_s: float = DEFAULT_LIMIT_S) -> None:
        self.processes = processes if processes is not None else (os.cpu_count() or 1)
        self.limit_s = limit_s
        self.procs: list[subprocess.Popen[bytes]] = []

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def __enter__(self) -> CpuHog:
        for _ in range(self.processes):
            self.procs.append(subprocess.Popen(
                [sys.executable, "-c", _BUSY_LOOP, str(self.limit_s)], stdin=subprocess.DEVNULL,
                preexec_fn=lambda: _limit_cpu(self.limit_s)))
        os.environ[HOG_ENV] = " ".join(map(str, self.pids))
        self._wait_until_busy()
        return self

    def _wait_until_busy(self, timeout_s: float = STARTUP_TIMEOUT_S) -> None:
        """Return once every hog process has run its busy loop for a while (a :func:`slowdown` measured right
        after the start saw interpreters still starting: 1.24 once under a hog that later gave about 2)."""
        deadline = time.monotonic() + timeout_s
        ticks_per_s = os.sysconf("SC_CLK_TCK")
        while time.monotonic() < deadline:
            if all(cpu_seconds(pid, ticks_per_s) >= BUSY_CPU_S for pid in self.pids):
                return
            time.sleep(0.05)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        os.environ.pop(HOG_ENV, None)
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.procs = []


def slowdown() -> float:
    """Wall time over CPU time of :data:`CALIBRATION_CPU_S` of busy work in this process (>= 1, capped)."""
    wall0, cpu0 = time.monotonic(), time.process_time()
    while time.process_time() - cpu0 < CALIBRATION_CPU_S:
        sum(range(1000))
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    return min(MAX_SLOWDOWN, max(1.0, wall / max(cpu, 1e-9)))


def scaled(seconds: float, factor: float) -> float:
    """A wall-clock limit of ``seconds`` [s] on an idle machine, for a machine ``factor`` (:func:`slowdown`) slower."""
    return seconds * max(1.0, factor)
