"""docs/foxglove_layout.json: a valid layout whose panels show topics and frames a recorded bag has."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flycam_agent.common.scenario import Scenario
from flycam_tools.judge import MEASURE_EXPLANATIONS
from flycam_tools.recorder import run_topics
from flycam_tools.scene3d import MARKERS_TOPIC, TARGET_FRAME, TF_STATIC_TOPIC, TF_TOPIC, WORLD_FRAME

REPO_ROOT = Path(__file__).resolve().parents[2]
LAYOUT = REPO_ROOT / "docs" / "foxglove_layout.json"


def _panel_ids(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second", "direction"}, node
    assert node["direction"] in ("row", "column")
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def test_layout_panels_show_what_a_bag_holds() -> None:
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    config = layout["configById"]
    panels = _panel_ids(layout["layout"])
    assert sorted(panels) == sorted(config), "every panel of the tree is configured, and only those"
    recorded = {t.name for t in run_topics(Scenario(n_cameras=6, camera_mode="rendered"))}
    recorded |= {TF_TOPIC, TF_STATIC_TOPIC, MARKERS_TOPIC}
    used: set[str] = set()
    for panel_id, panel in config.items():
        kind = panel_id.split("!")[0]
        if kind == "Image":
            used.add(panel["imageMode"]["imageTopic"])
        elif kind == "Plot":
            used |= {path["value"].split(".")[0] for path in panel["paths"]}
        elif kind == "3D":
            used |= set(panel["topics"])
            assert panel["followTf"] in (TARGET_FRAME, WORLD_FRAME)  # frames the recorder writes
        else:
            raise AssertionError(f"unexpected panel {panel_id}")
    assert used <= recorded, f"the layout shows topics a bag does not have: {sorted(used - recorded)}"
    assert {MARKERS_TOPIC, "/fc1/camera/image_raw"} <= used


def test_readme_says_how_to_open_a_bag_and_what_the_numbers_mean() -> None:
    readme = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    assert "docs/foxglove_layout.json" in readme and "bag.mcap" in readme
    section = readme.split("## What the numbers mean", 1)[1].split("\n## ", 1)[0]
    for name, _text in MEASURE_EXPLANATIONS:
        bullets = [line for line in section.splitlines() if line.startswith(f"- **{name}**")]
        assert len(bullets) == 1, name
