"""flycam_tools.progress: the run's progress file and how it is shown (terminal line, log lines)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

from flycam_tools.progress import Progress, ProgressPrinter, read_progress, write_progress


def test_line_says_step_rate_ratio_and_time_left() -> None:
    line = Progress(step=57, total=200, steps_per_s=23.4, view_ratio=5 / 6).line()
    assert line == "step 57/200 (28%)  23.4 steps/s  view ratio 0.83  ~7 s left"
    assert Progress(step=1, total=200, steps_per_s=0.0, view_ratio=None).line() == "step 1/200 (0%)  view ratio n/a"
    assert Progress(step=200, total=200, steps_per_s=20.0, view_ratio=1.0).line().endswith("view ratio 1.00")


def test_file_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "progress.json"
    assert read_progress(path) is None
    progress = Progress(step=3, total=10, steps_per_s=12.5, view_ratio=0.5)
    write_progress(path, progress)
    assert read_progress(path) == progress
    assert [p.name for p in tmp_path.iterdir()] == ["progress.json"]  # no temporary file left
    path.write_text("{half a fi")
    assert read_progress(path) is None


def test_terminal_gets_one_line_updated_in_place() -> None:
    stream = io.StringIO()
    printer = ProgressPrinter(stream, tty=True, prefix="run: ")
    for step in range(1, 11):
        printer.show(Progress(step=step, total=10, steps_per_s=5.0, view_ratio=1.0))
    printer.finish()
    text = stream.getvalue()
    assert text.count("\r") == 10 and text.count("\n") == 1 and text.endswith("\n")
    assert text.rstrip("\n").split("\r")[-1].startswith("run: step 10/10 (100%)")


def test_log_gets_a_plain_line_per_tenth() -> None:
    stream = io.StringIO()
    printer = ProgressPrinter(stream, tty=False)
    for step in range(1, 201):
        printer.show(Progress(step=step, total=200, steps_per_s=20.0, view_ratio=1.0))
    printer.finish()
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert [line.split()[1] for line in lines] == [f"{k}/200" for k in (1, 20, 40, 60, 80, 100, 120, 140, 160, 180,
                                                                          200)]


def test_watcher_shows_the_file_until_the_process_is_gone(tmp_path: Path) -> None:
    path = tmp_path / "progress.json"
    write_progress(path, Progress(step=200, total=200, steps_per_s=25.0, view_ratio=1.0))
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a process that has exited: the watcher reads the file once more and ends
    result = subprocess.run([sys.executable, "-m", "flycam_tools.progress", "--file", str(path), "--pid",
                             str(gone.pid), "--prefix", "x: "], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0
    assert result.stdout == "x: step 200/200 (100%)  25.0 steps/s  view ratio 1.00\n"
