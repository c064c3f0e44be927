"""flycam-replay --open-loop: fresh agents on recorded inputs, outputs compared exactly.

Two sources of recorded runs:

- a made-up input bag (replaybags.write_input_bag, no world needed): the first open-loop run
  has no recorded outputs to compare with (every step differs) and records the agents'
  outputs with ``--record``; replaying that bag must then be identical, and with a changed
  ``alpha`` it must differ, first at a known field;
- a real distributed run made by launch_scripts/run_formation.sh (N = 6, 30 steps, projection
  mode), skipped when the world node is not there.

The replay stops its agent processes by PID itself (also on errors); a replay still running at
the end of a test is killed by its PID. Run through launch_scripts/run_tests.sh.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

sys.path.insert(0, str(Path(__file__).parent))
from replaybags import write_input_bag  # noqa: E402

from flycam_tools.bag import read_run  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
RUN_FORMATION = REPO / "launch_scripts" / "run_formation.sh"
N_SYNTH, STEPS_SYNTH = 4, 20
REPLAY_TIMEOUT_S = 55.0
IDENTICAL_RE = re.compile(r"^identical: (\d+) steps, (\d+) agents$")
DIFFERENT_RE = re.compile(
    r"^first difference at step (\d+), agent (\d+), field (\S+): recorded (.+), replayed (.+)$"
)


def open_loop(bag: Path, out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "flycam_tools.replay", str(bag), "--open-loop", "--out", str(out), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=REPLAY_TIMEOUT_S)
    finally:
        if proc.poll() is None:  # still running after the timeout: stop it (it stops its agents)
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _agents_stopped(out: Path) -> None:
    """Every agent log ends with a clean shutdown: no traceback (the replay stopped them with SIGINT)."""
    logs = sorted((out / "logs").glob("fc*.log"))
    assert logs
    for log in logs:
        assert "Traceback" not in log.read_text(), log


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """The made-up inputs, open loop once, recorded: (the recorded bag, that first run)."""
    base = tmp_path_factory.mktemp("openloop")
    inputs = write_input_bag(base / "inputs", n=N_SYNTH, steps=STEPS_SYNTH)
    first = open_loop(inputs, base / "first", "--record", str(base / "recorded"))
    return base / "recorded", first


def test_inputs_without_outputs_differ_everywhere_and_are_recorded(
    recorded: tuple[Path, subprocess.CompletedProcess[str]], ros_env: dict[str, str]
) -> None:
    bag, first = recorded
    assert first.returncode == 1, first.stderr
    line, count = first.stdout.splitlines()
    match = DIFFERENT_RE.match(line)
    assert match, line
    assert match.groups() == ("0", "1", "velocity/predicted", "<no message>", "<message>")
    assert count == f"{STEPS_SYNTH} of {STEPS_SYNTH} steps differ"
    # the recorded bag holds every output of every step, and the inputs unchanged
    record = read_run(bag)
    for i in range(1, N_SYNTH + 1):
        for suffix in ("velocity/predicted", "velocity/consensus", "detection", "goal", "camera/projection", "odom"):
            assert record.message_counts[f"/fc{i}/{suffix}"] == STEPS_SYNTH, suffix
        assert record.message_counts[f"/fc{i}/camera/mounting"] == 1
    assert record.detections is not None and record.detections.n_steps == STEPS_SYNTH
    _agents_stopped(bag.parent / "first")


def test_replaying_the_recorded_outputs_is_identical(
    recorded: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path, ros_env: dict[str, str]
) -> None:
    bag, _ = recorded
    result = open_loop(bag, tmp_path / "again")
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip() == f"identical: {STEPS_SYNTH} steps, {N_SYNTH} agents"
    _agents_stopped(tmp_path / "again")


def test_a_changed_alpha_is_found(
    recorded: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path, ros_env: dict[str, str]
) -> None:
    bag, _ = recorded
    result = open_loop(bag, tmp_path / "alpha", "--set", "alpha=0.07", "--steps", "8")
    assert result.returncode == 1, result.stderr
    match = DIFFERENT_RE.match(result.stdout.splitlines()[0])
    assert match, result.stdout
    step, agent, field, recorded_value, replayed_value = match.groups()
    # step 0: every target is on its optical axis (a_x = a_y = 0), so alpha matters from step 1 on,
    # first in agent 1's predicted velocity (Eq. 4), the first output compared
    assert (step, agent, field) == ("1", "1", "velocity/predicted.velocity.x")
    assert float(recorded_value) != float(replayed_value)
    assert result.stdout.splitlines()[1].endswith("of 8 steps differ")
    # the overridden scenario is what the agents were given
    assert "alpha: 0.07" in (tmp_path / "alpha" / "scenario.yaml").read_text()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--set", "alpha=oops"], "scenario value alpha='oops' has type str"),
        (["--set", "camera_mode=rendered"], r"no recorded inputs on \['/fc1/camera/image_raw'"),
        (["--set", "n_cameras=5"], r"no recorded inputs on \['/fc5/camera/projection'"),
    ],
)
def test_bad_overrides_are_one_line_errors(
    recorded: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path, ros_env: dict[str, str],
    args: list[str], match: str,
) -> None:
    bag, _ = recorded
    result = open_loop(bag, tmp_path / "bad", *args)
    assert result.returncode == 2
    assert result.stderr.startswith("flycam-replay: error: ") and result.stderr.count("\n") == 1
    assert re.search(match, result.stderr), result.stderr


def test_a_bag_without_scenario_is_refused(tmp_path: Path, ros_env: dict[str, str]) -> None:
    from flycam_tools.bag import open_run_writer

    with open_run_writer(tmp_path / "bare", scenario_yaml="", version="test") as writer:
        writer.write_raw("/fc1/odom", "nav_msgs/msg/Odometry", b"\x00\x01\x00\x00", timestamp_ns=0)
    result = open_loop(tmp_path / "bare", tmp_path / "out")
    assert result.returncode == 2
    assert "no flycam.scenario in the bag metadata" in result.stderr


# --------------------------------------------------------------------------- a real run


@pytest.fixture(scope="module")
def formation_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not RUN_FORMATION.is_file() or importlib.util.find_spec("flycam_world.ros.node") is None:
        pytest.skip("launch_scripts/run_formation.sh or the world node (flycam_world.ros.node) does not exist yet")
    out = tmp_path_factory.mktemp("formation") / "run"
    result = subprocess.run(
        ["bash", str(RUN_FORMATION), "--n", "6", "--set", "steps=30", "--camera", "projection", "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    if result.returncode != 0:
        logs = "\n".join(f"--- {p.name}\n{p.read_text()[-800:]}" for p in sorted((out / "logs").glob("*.log")))
        pytest.fail(f"run_formation.sh failed ({result.returncode}): {result.stderr[-800:]}\n{logs}")
    return out / "bag"


def test_real_run_is_identical(formation_bag: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    result = open_loop(formation_bag, tmp_path / "same")
    assert result.returncode == 0, result.stdout + result.stderr
    assert IDENTICAL_RE.match(result.stdout.strip()).groups() == ("30", "6")  # type: ignore[union-attr]


def test_real_run_with_another_alpha_differs(formation_bag: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    result = open_loop(formation_bag, tmp_path / "alpha", "--set", "alpha=0.07")
    assert result.returncode == 1, result.stderr
    match = DIFFERENT_RE.match(result.stdout.splitlines()[0])
    assert match, result.stdout
    step, agent, field, _, _ = match.groups()
    assert int(step) >= 0 and 1 <= int(agent) <= 6
    assert field.startswith(("velocity/predicted.", "velocity/consensus.", "detection.", "goal."))
