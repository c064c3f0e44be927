"""Every flycam-* command the README names is on PATH after `source launch_scripts/env.sh`, and in the venv's bin."""

from __future__ import annotations

import re
import subprocess

from conftest import REPO_ROOT


def _readme_commands() -> list[str]:
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    return sorted(set(re.findall(r"`(flycam-[a-z0-9-]+)", text)))


def test_every_readme_command_is_found_after_sourcing_env() -> None:
    commands = _readme_commands()
    assert {"flycam-px4-bridge", "flycam-px4-scene", "flycam-live-view", "flycam-sweep"} <= set(commands)
    script = "source launch_scripts/env.sh >/dev/null; for c in " + " ".join(commands) + \
             "; do command -v \"$c\" >/dev/null || echo \"missing $c\"; done"
    clean_env = {"HOME": "/root", "PATH": "/usr/local/bin:/usr/bin:/bin"}
    result = subprocess.run(["bash", "-c", script], cwd=REPO_ROOT, env=clean_env, capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.stdout.strip() == "", result.stdout + result.stderr
    missing_in_bin = [c for c in commands if not (REPO_ROOT / ".venv" / "bin" / c).exists()]
    assert missing_in_bin == []
