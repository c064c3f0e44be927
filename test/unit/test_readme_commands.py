"""Every command of README.md's "What you can run" table works as the README shows it.

A new user sources launch_scripts/env.sh and nothing else, then types the commands of the table.
Each one's ``--help`` is run from such a shell (a clean environment: only HOME and a system PATH
before env.sh), so a command added to the table is tested without editing this file.
Every ``flycam-*`` command named anywhere in the README is also found on PATH that way and linked into the
venv's bin (ament_python puts console scripts in lib/<package>; setup.sh links them).
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
README = REPO_ROOT / "README.md"
TABLE_HEADING = "## What you can run"
HELP_TIMEOUT_S = 120


def readme_commands() -> list[str]:
    """The program of every backticked command in the first column of the README's table."""
    text = README.read_text(encoding="utf-8")
    section = text.split(TABLE_HEADING, 1)[1].split("\n## ", 1)[0]
    commands = []
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        first_cell = line.split("|")[1]
        commands += [snippet.split()[0] for snippet in re.findall(r"`([^`]+)`", first_cell)]
    return commands


def clean_shell(command: str) -> subprocess.CompletedProcess[str]:
    """Run ``command`` in bash after ``source launch_scripts/env.sh`` only, from the repository root."""
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/local/bin:/usr/bin:/bin"}
    script = f'source launch_scripts/env.sh && {command}'
    return subprocess.run(["bash", "--noprofile", "--norc", "-c", script], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=HELP_TIMEOUT_S, check=False)


def test_the_table_lists_the_commands() -> None:
    commands = readme_commands()
    assert "launch_scripts/run_formation.sh" in commands and "flycam-judge" in commands
    assert len(commands) >= 10


@pytest.mark.parametrize("program", sorted(set(readme_commands())))
def test_help_of_every_readme_command(program: str) -> None:
    if program == "make":  # `make figures`: a make target; -n shows what it runs without running it
        result = subprocess.run(["make", "-n", "figures"], cwd=REPO_ROOT, capture_output=True, text=True,
                                timeout=HELP_TIMEOUT_S, check=False)
        assert result.returncode == 0, result.stderr
        assert "flycam_tools.figures" in result.stdout
        return
    result = clean_shell(f"{program} --help")
    assert result.returncode == 0, f"{program} --help exited {result.returncode}: {result.stderr[-500:]}"
    out = result.stdout
    assert re.search(r"^usage:", out, re.IGNORECASE | re.MULTILINE), out[:300]
    assert "set -euo pipefail" not in out  # the launch scripts print their comment block only
    assert "``" not in out  # no docstring markup
    assert out.splitlines()[0][:1].isalnum(), out.splitlines()[0]
    assert "Traceback" not in result.stderr


def test_every_readme_flycam_command_is_found_after_sourcing_env() -> None:
    commands = sorted(set(re.findall(r"`(flycam-[a-z0-9-]+)", README.read_text(encoding="utf-8"))))
    assert {"flycam-px4-bridge", "flycam-px4-scene", "flycam-live-view", "flycam-sweep"} <= set(commands)
    loop = '; do command -v "$c" >/dev/null || echo "missing $c"; done'
    result = clean_shell("for c in " + " ".join(commands) + loop)
    assert result.stdout.strip() == "", result.stdout + result.stderr
    assert [c for c in commands if not (REPO_ROOT / ".venv" / "bin" / c).exists()] == []
