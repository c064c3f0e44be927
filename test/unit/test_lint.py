"""Lint is part of the test run: ruff and mypy on the Python packages."""

from __future__ import annotations

import pathlib
import subprocess
import sys

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = pathlib.Path(sys.executable).parent


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, check=False)


def test_ruff_clean() -> None:
    result = _run([str(BIN / "ruff"), "check", "src", "test", "launch_scripts", "benchmarks"])
    assert result.returncode == 0, result.stdout + result.stderr


def test_mypy_clean() -> None:
    result = _run([str(BIN / "mypy")])
    assert result.returncode == 0, result.stdout + result.stderr
