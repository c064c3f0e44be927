"""Synthetic runs with exactly known measures, and helpers to write them as bags.

The border case (``border_case_run``): N = 4 cameras at 2 m above a static target at the
origin, every number exactly representable so the projections are exact:

- focal length 100 px, image 100 x 100 px, so the image border is at |u| = 50 px, which a
  camera looking straight down sees at a horizontal offset of 1 m (2 m depth).
- ``DOWN`` looks straight down (image x = east, image y = south); ``UP`` looks straight up
  (the target is then behind the camera: depth -2 m, though x/z would put it in the image).

Per step (u of the target in each camera, + = visible):

====  =============  =============  ==================  ==================  =====
k     camera 1       camera 2       camera 3            camera 4            ratio
====  =============  =============  ==================  ==================  =====
0     u = 0 +        u = 50 + (b)   u = -25 +           u = 25 +            1
1     u = 0 +        u = 50 + (b)   behind (UP) -       u = 50.5 -          1/2
2     u = 0 +        u = 50 + (b)   u = -25 +           u = 50.5 -          3/4
3     u = 0 +        u = 50.5 -     behind (UP) -       u = -50.5 -         1/4
====  =============  =============  ==================  ==================  =====

(b) = exactly on the border, which counts as inside. View ratio mean 10/16 = 0.625,
min 0.25, first step below one = 1. The detection statuses give ratios 1, 1/4, 1/2, 0:
mean 0.4375, min 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_tools.bag import RunWriter, open_run_writer, write_detections, write_ground_truth
from flycam_tools.metrics import DETECTED, DROPPED, MISSING, NOT_VISIBLE, DetectionSeries, GroundTruthSeries

FOCAL_PX = 100.0
IMAGE_PX = 100
ALTITUDE_M = 2.0
DK_S = 0.04
AGENT_IDS = (1, 2, 3, 4)
# optical -> world: image x = east, image y = south, optical axis = down
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
# optical -> world: optical axis = up
UP = np.eye(3)

BORDER = -1.0  # east offset [m] of a DOWN camera that sees the target at u = +50 px exactly
OUTSIDE = -1.01  # ... at u = +50.5 px

# (east offset of the camera from the target [m], camera rotation) per step, per camera
BORDER_CASE_LAYOUT: tuple[tuple[tuple[float, FloatArray], ...], ...] = (
    ((0.0, DOWN), (BORDER, DOWN), (0.5, DOWN), (-0.5, DOWN)),
    ((0.0, DOWN), (BORDER, DOWN), (0.5, UP), (OUTSIDE, DOWN)),
    ((0.0, DOWN), (BORDER, DOWN), (0.5, DOWN), (OUTSIDE, DOWN)),
    ((0.0, DOWN), (OUTSIDE, DOWN), (0.5, UP), (-OUTSIDE, DOWN)),
)
BORDER_CASE_RATIOS = (1.0, 0.5, 0.75, 0.25)
BORDER_CASE_STATUS = (
    (DETECTED, DETECTED, DETECTED, DETECTED),
    (DETECTED, NOT_VISIBLE, DROPPED, MISSING),
    (DETECTED, DETECTED, NOT_VISIBLE, NOT_VISIBLE),
    (NOT_VISIBLE, NOT_VISIBLE, NOT_VISIBLE, NOT_VISIBLE),
)
BORDER_CASE_DETECTION_RATIOS = (1.0, 0.25, 0.5, 0.0)
SCENARIO_YAML = "name: border_case\nn_drones: 4\ntrajectory: static\n"
VERSION = "0.1.0-test"


def border_case_ground_truth() -> GroundTruthSeries:
    """The 4-step, 4-camera ground truth of the table in the module docstring."""
    k, n = len(BORDER_CASE_LAYOUT), len(AGENT_IDS)
    position = np.zeros((k, n, 3))
    rotation = np.zeros((k, n, 3, 3))
    for row, cameras in enumerate(BORDER_CASE_LAYOUT):
        for col, (east, rot) in enumerate(cameras):
            position[row, col] = (east, 0.0, ALTITUDE_M)
            rotation[row, col] = rot
    return GroundTruthSeries(
        steps=np.arange(k),
        time=np.arange(k) * DK_S,
        target_position=np.zeros((k, 3)),
        target_velocity=np.zeros((k, 3)),
        agent_ids=np.array(AGENT_IDS),
        drone_position=position,
        drone_velocity=np.tile(np.array([3.0, 4.0, 0.0]), (k, n, 1)),
        camera_rotation=rotation,
        focal_px=FOCAL_PX,
        width=IMAGE_PX,
        height=IMAGE_PX,
    )


def border_case_detections() -> DetectionSeries:
    """Detection statuses of the module docstring; detected targets at u = v = 1 px."""
    status = np.array(BORDER_CASE_STATUS)
    uv = np.where((status == DETECTED)[..., None], 1.0, np.nan) * np.ones((*status.shape, 2))
    return DetectionSeries(
        steps=np.arange(status.shape[0]),
        agent_ids=np.array(AGENT_IDS),
        status=status,
        uv=uv,
        time=np.arange(status.shape[0]) * DK_S,
    )


def random_run(seed: int, *, n_steps: int = 6, n_agents: int = 3) -> tuple[GroundTruthSeries, DetectionSeries]:
    """A seeded run with arbitrary (not physical) values in every field, for round trips."""
    rng = np.random.default_rng(seed)
    k, n = n_steps, n_agents
    quats = rng.normal(size=(k, n, 4))
    quats /= np.linalg.norm(quats, axis=2, keepdims=True)
    rotations = np.linalg.qr(rng.normal(size=(k, n, 3, 3)))[0]
    rotations *= np.sign(np.linalg.det(rotations))[..., None, None]  # proper rotations
    gt = GroundTruthSeries(
        steps=np.arange(k) + 3,
        time=(np.arange(k) + 3) * DK_S,
        target_position=rng.normal(size=(k, 3)),
        target_velocity=rng.normal(size=(k, 3)),
        agent_ids=np.arange(n) + 1,
        drone_position=rng.normal(size=(k, n, 3)) * 10.0,
        drone_velocity=rng.normal(size=(k, n, 3)),
        camera_rotation=rotations,
        focal_px=153.884,
        width=IMAGE_PX,
        height=IMAGE_PX,
        drone_orientation=quats,
        odom_origin=rng.normal(size=(n, 3)),
    )
    status = rng.choice([DETECTED, NOT_VISIBLE, DROPPED, MISSING], size=(k, n))
    uv = np.where((status == DETECTED)[..., None], rng.uniform(-50, 50, size=(k, n, 2)), np.nan)
    det = DetectionSeries(steps=gt.steps, agent_ids=gt.agent_ids, status=status, uv=uv, time=gt.time)
    return gt, det


def write_run(
    path: Path,
    gt: GroundTruthSeries | None,
    det: DetectionSeries | None,
    *,
    scenario_yaml: str = SCENARIO_YAML,
    version: str = VERSION,
    custom_data: dict[str, str] | None = None,
) -> Path:
    """Write a bag at ``path`` with the given ground truth and detections (and extra rosbag2 custom data)."""
    with open_run_writer(path, scenario_yaml=scenario_yaml, version=version, custom_data=custom_data) as writer:
        if gt is not None:
            write_ground_truth(writer, gt)
        if det is not None:
            write_detections(writer, det)
    return path


def write_placeholder(writer: RunWriter, topic: str, msgtype: str, *, steps: int = 1) -> None:
    """Messages the judge never decodes (images, odometry, ...): an empty CDR payload per step."""
    for k in range(steps):
        writer.write_raw(topic, msgtype, b"\x00\x01\x00\x00", timestamp_ns=k * 40_000_000)
