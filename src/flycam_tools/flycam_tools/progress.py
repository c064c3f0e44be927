"""Progress of a distributed run: the recorder writes it, ``run_formation.sh`` shows it.

The recorder knows when step k is stored; after a step (at most every
:data:`WRITE_PERIOD_S` of wall time, and after the last step) it writes one small JSON file with
:func:`write_progress` (written to a temporary name and renamed: a reader never sees half of it)::

    {"step": 57, "total": 200, "steps_per_s": 23.4, "view_ratio": 1.0}

``step`` counts the steps stored so far (steps 0..step-1), ``total`` is K, ``steps_per_s`` the
mean rate since the first step, ``view_ratio`` the view ratio of the last stored step.

``python -m flycam_tools.progress --file F --pid PID`` shows it until process PID (the world)
has exited: on a terminal one line updated in place (``\\r``); otherwise (a log file, a pipe)
a plain line at every tenth of the run, so a log gets at most about ten of them. SIGTERM ends it
cleanly (the terminal line is finished with a newline).

Pure Python: no rclpy.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TextIO

from flycam_tools.cli import OneLineParser

__all__ = ["LOG_PARTS", "Progress", "ProgressPrinter", "main", "part_of_run", "process_alive", "read_progress",
           "write_progress"]

WRITE_PERIOD_S = 0.25
"""The recorder writes the progress file at most this often [s, wall time] (and after the last step)."""
POLL_S = 0.25
LOG_PARTS = 10
"""Not on a terminal: a line each time another tenth of the run is done."""
CLEAR_LINE = "\033[K"


@dataclass(frozen=True)
class Progress:
    """Where a run is: ``step`` of ``total`` steps stored, at ``steps_per_s``, view ratio of the last step."""

    step: int
    total: int
    steps_per_s: float
    view_ratio: float | None

    def line(self) -> str:
        """``step 57/200 (28%)  23.4 steps/s  view ratio 1.00  ~6 s left``."""
        percent = 100.0 * self.step / self.total if self.total > 0 else 0.0
        parts = [f"step {self.step}/{self.total} ({percent:.0f}%)"]
        if self.steps_per_s > 0:  # known from the second stored step on
            parts.append(f"{self.steps_per_s:.1f} steps/s")
        parts.append("view ratio n/a" if self.view_ratio is None else f"view ratio {self.view_ratio:.2f}")
        if self.steps_per_s > 0 and self.step < self.total:
            parts.append(f"~{math.ceil((self.total - self.step) / self.steps_per_s)} s left")
        return "  ".join(parts)


def part_of_run(step: int, total: int) -> int:
    """Which tenth of the run ``step`` steps of ``total`` are in (0..10; exact integer arithmetic)."""
    return step * LOG_PARTS // total if total > 0 else 0


def write_progress(path: str | os.PathLike[str], progress: Progress) -> None:
    """Write ``progress`` as JSON into ``path`` (temporary file + rename)."""
    out = Path(path)
    tmp = out.with_name(f".{out.name}.tmp")
    ratio = progress.view_ratio if progress.view_ratio is not None and math.isfinite(progress.view_ratio) else None
    tmp.write_text(json.dumps({"step": progress.step, "total": progress.total,
                               "steps_per_s": round(progress.steps_per_s, 3), "view_ratio": ratio}) + "\n",
                   encoding="utf-8")
    os.replace(tmp, out)


def read_progress(path: str | os.PathLike[str]) -> Progress | None:
    """The progress in ``path``; None while there is none (no file yet) or it is unreadable."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        ratio = data.get("view_ratio")
        return Progress(step=int(data["step"]), total=int(data["total"]), steps_per_s=float(data["steps_per_s"]),
                        view_ratio=None if ratio is None else float(ratio))
    except (OSError, ValueError, KeyError, TypeError):
        return None


class ProgressPrinter:
    """Shows successive :class:`Progress` values on ``stream``: in place on a terminal, plain lines otherwise."""

    def __init__(self, stream: TextIO, *, tty: bool, prefix: str = "") -> None:
        self.stream = stream
        self.tty = tty
        self.prefix = prefix
        self._last: Progress | None = None
        self._logged_tenth = -1
        self._open_line = False

    def show(self, progress: Progress) -> None:
        """Show ``progress`` (a terminal line is rewritten; a log gets a line per tenth of the run)."""
        if progress == self._last:
            return
        self._last = progress
        if self.tty:
            width = shutil.get_terminal_size().columns - 1  # \r must reach the start of a line that did not wrap
            self.stream.write(f"\r{(self.prefix + progress.line())[:width]}{CLEAR_LINE}")
            self._open_line = True
        else:
            tenth = part_of_run(progress.step, progress.total)
            if tenth <= self._logged_tenth:
                return
            self._logged_tenth = tenth
            self.stream.write(f"{self.prefix}{progress.line()}\n")
        self.stream.flush()

    def finish(self) -> None:
        """End the terminal line (the last progress stays on screen)."""
        if self._open_line:
            self.stream.write("\n")
            self.stream.flush()
            self._open_line = False


def process_alive(pid: int) -> bool:
    """True while process ``pid`` exists (also when it belongs to another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """Show the progress file of a run until the given process has exited."""
    parser = OneLineParser(prog="flycam-progress", description="Show the progress of a flycam run.")
    parser.add_argument("--file", required=True, help="the progress file the recorder writes")
    parser.add_argument("--pid", type=int, required=True, help="show it until this process (the world) has exited")
    parser.add_argument("--prefix", default="run_formation: ", help="start of every line")
    args = parser.parse_args(argv)
    printer = ProgressPrinter(sys.stdout, tty=sys.stdout.isatty(), prefix=args.prefix)
    stop = False

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    while not stop:
        alive = process_alive(args.pid)
        progress = read_progress(args.file)
        if progress is not None:
            printer.show(progress)
        if not alive:
            break
        time.sleep(POLL_S)
    printer.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
