"""What docs/ANALYSIS.md says about recorded and replayed topics is what the code does."""

from __future__ import annotations

import re
from pathlib import Path

from flycam_agent.common.contract import CAMERA_MOUNTS
from flycam_agent.common.scenario import Scenario
from flycam_agent.ros import ros_io
from flycam_tools.recorder import run_topics
from flycam_tools.replay import LATCHED_SUFFIXES, is_latched

ANALYSIS = Path(__file__).resolve().parents[2] / "docs" / "ANALYSIS.md"


def test_the_ready_handshake_is_never_recorded_so_never_replayed() -> None:
    for mount in CAMERA_MOUNTS:
        for camera in ("rendered", "projection"):
            names = {t.name for t in run_topics(Scenario(camera_mode=camera, camera_mount=mount))}
            assert ros_io.READY_TOPIC not in names
    text = " ".join(ANALYSIS.read_text(encoding="utf-8").split())
    assert "`/flycam/ready` belongs to the start-up handshake and is not recorded" in text


def test_the_latched_topics_named_in_the_doc_are_the_ones_replayed_latched() -> None:
    text = " ".join(ANALYSIS.read_text(encoding="utf-8").split())
    match = re.search(r"- Latched topics \(([^)]*)\) are replayed transient-local", text)
    assert match, "ANALYSIS.md no longer says which topics are replayed latched"
    named = re.findall(r"`([^`]+)`", match.group(1))
    assert all(is_latched(n if n.startswith("/") else f"/fc1/{n}") for n in named)
    assert len(named) == len(LATCHED_SUFFIXES) - 1  # all but /flycam/ready, which no bag has
    assert not is_latched("/fc1/camera/image_raw") and not is_latched("/tf")
