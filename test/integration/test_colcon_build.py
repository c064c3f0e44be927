"""The workspace also builds with colcon (as on a stock ROS 2 Jazzy install) and the result works."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def test_colcon_builds_all_five_packages(tmp_path: pathlib.Path) -> None:
    colcon = pathlib.Path(sys.executable).with_name("colcon")
    install = tmp_path / "install"
    cmd = [
        str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO_ROOT / "src"),
        "--build-base", str(tmp_path / "build"), "--install-base", str(install),
        "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}",
    ]
    result = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "5 packages finished" in result.stdout
    for name in ("flycam_msgs", "flycam_agent", "flycam_world", "flycam_tools", "flycam_px4"):
        marker = install / name / "share" / "ament_index" / "resource_index" / "packages" / name
        assert marker.is_file(), f"{name} not installed by colcon"
    # the colcon-built message package is importable and usable from a fresh interpreter
    # the environment without the setup.sh build (install/ of the repo) on any path
    ours = str(REPO_ROOT / "install")
    env = dict(os.environ)
    for var in ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH"):
        kept = [p for p in env.get(var, "").split(":") if p and not p.startswith(ours)]
        env[var] = ":".join(kept)
    probe = (
        f'source "{install}/setup.bash" && python -c "'
        "import flycam_msgs.msg as m, rclpy.serialization as s; "
        "g = m.Goal(); g.agent_id = 5; print(m.__file__); "
        'print(s.deserialize_message(s.serialize_message(g), m.Goal).agent_id)"'
    )
    run = subprocess.run(["bash", "-c", probe], env=env, capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    module_path, agent_id = run.stdout.split()
    assert module_path.startswith(str(install))
    assert agent_id == "5"
