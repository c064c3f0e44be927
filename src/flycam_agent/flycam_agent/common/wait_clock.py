"""A clock for timeouts that a stall of the process or of the whole machine does not trip.

The project's wall-clock timeouts (an agent's ``share_timeout``, the world's ``step_timeout``, the
recorder's silence) exist to notice a process that died. Measured with the plain monotonic clock they
also fire when the *waiting* process was not running: a virtual machine paused by its host, a machine
too busy to schedule it, a long garbage-collection pause. Then every process was stopped alike, the
message waited for is already on its way, and the timeout would change the outcome of a lockstep run
(a neighbour counted as silent, a step flown without a goal) because of load alone.

:class:`WaitClock` advances like the monotonic clock between two of its reads, except that a gap longer
than ``max_gap`` advances it by only ``max_gap``: time this process did not get to look at the clock is
not counted as waiting. The waiting code polls it often (every 50 ms in the nodes, far below
``max_gap``), so while a process is up and waiting its timeouts fire as before; a dead peer is noticed
after the same time; a stall of X seconds delays that by at most X. Pure Python, thread-safe.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

__all__ = ["DEFAULT_MAX_GAP_S", "STALL_LOG_PERIOD_S", "STALL_LOG_S", "WaitClock", "logged_wait_clock"]

DEFAULT_MAX_GAP_S = 0.5
"""[s] the most one gap between two reads counts (10 x the nodes' 50 ms polls)."""


class WaitClock:
    """A monotonic clock [s] (arbitrary origin) that counts a gap between reads longer than ``max_gap`` as ``max_gap``.

    Args:
        max_gap: [s] the longest gap counted in full, > 0; read the clock more often than this.
        source: the underlying monotonic clock [s] (``time.monotonic``; a fake one in tests).
        on_stall: called with the gap [s] whenever a gap longer than ``max_gap`` was shortened.

    Attributes:
        stalls: gaps longer than ``max_gap`` so far; longest_stall: the longest gap seen [s].
    """

    def __init__(self, max_gap: float = DEFAULT_MAX_GAP_S, source: Callable[[], float] = time.monotonic,
                 on_stall: Callable[[float], None] | None = None) -> None:
        if not max_gap > 0.0:
            raise ValueError(f"WaitClock max_gap must be > 0 s, got {max_gap!r}")
        self.max_gap = max_gap
        self.source = source
        self.on_stall = on_stall
        self.stalls = 0
        self.longest_stall = 0.0
        self._lock = threading.Lock()
        self._last = source()
        self._now = 0.0

    def __call__(self) -> float:
        """The clock's time [s]: the previous reading plus the gap since it, at most ``max_gap``."""
        with self._lock:
            source_now = self.source()
            gap = max(0.0, source_now - self._last)
            self._last = source_now
            stalled = gap > self.max_gap
            if stalled:
                self.stalls += 1
                self.longest_stall = max(self.longest_stall, gap)
            self._now += min(gap, self.max_gap)
            now = self._now
        if stalled and self.on_stall is not None:
            self.on_stall(gap)
        return now


STALL_LOG_S = 1.0
"""[s] a gap between reads longer than this is logged by :func:`logged_wait_clock`'s clock."""
STALL_LOG_PERIOD_S = 30.0
"""[s] at most one such line per this much time (the others are counted in the next line)."""


def logged_wait_clock(log: Callable[[str, str], None], source: Callable[[], float] = time.monotonic) -> WaitClock:
    """A :class:`WaitClock` on ``source`` that logs gaps over :data:`STALL_LOG_S` with ``log(level, message)``
    (one line per :data:`STALL_LOG_PERIOD_S` at most)."""
    unlogged = [0]
    last_logged = [-math.inf]

    def report(gap: float) -> None:
        if gap <= STALL_LOG_S:
            return
        unlogged[0] += 1
        now = source()
        if now - last_logged[0] < STALL_LOG_PERIOD_S:
            return
        more = f" ({unlogged[0] - 1} more such stalls since the last line)" if unlogged[0] > 1 else ""
        log("warning", f"no time passed here for {gap:.1f} s (this process or the machine was stalled or busy): "
                       f"timeouts count {DEFAULT_MAX_GAP_S:.1f} s of it{more}")
        unlogged[0] = 0
        last_logged[0] = now
    return WaitClock(source=source, on_stall=report)
