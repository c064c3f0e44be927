"""The projection camera mode (ideal detector) and the rendered one fly the same trajectories.

Same scenario, same seed, full dynamics in the reference loop: the drones' world positions of the
projection run and of the rendered run stay within 0.1 m of each other at every step, not only
the view ratios (docs/DESIGN.md, "Ideal detector"). With the exact projection of the target centre
as the ideal detector they drifted 0.23-0.81 m apart on these cases: sgn(u) of Eq. 2 saw
floating-point dust (u = -7e-15 px) as a full sideways push, and the Eq. 3 gate fired on sub-pixel
motions that the pixel detector cannot see.
"""

from __future__ import annotations

import numpy as np
import pytest

from flycam_agent.scenario import load_scenario
from flycam_tools.reference import run_reference

pytestmark = pytest.mark.slow

TRAJECTORY_GAP_MAX_M = 0.1


@pytest.mark.parametrize(("preset", "n"), [("lt", 7), ("st", 6)])
def test_projection_and_rendered_runs_fly_the_same_trajectories(preset: str, n: int) -> None:
    runs = {}
    for camera in ("projection", "rendered"):
        scenario = load_scenario(preset, overrides={"n_cameras": n, "camera_mode": camera, "seed": 1})
        assert (scenario.camera_mount, scenario.heading_mode) == ("locked", "goal")
        runs[camera] = run_reference(scenario)
    projection, rendered = runs["projection"], runs["rendered"]
    gap = np.linalg.norm(projection.drone_position - rendered.drone_position, axis=2)
    assert gap.shape == (200, n)
    assert gap.max() < TRAJECTORY_GAP_MAX_M, f"max gap {gap.max():.3f} m at step {np.argmax(gap.max(axis=1))}"
    # the formation really moved: 200 steps after a 3 m/s (LT) or 2 m/s (ST) target
    assert np.linalg.norm(rendered.drone_position[-1, 0] - rendered.drone_position[0, 0]) > 10.0
    np.testing.assert_array_equal(projection.detection_status, rendered.detection_status)
