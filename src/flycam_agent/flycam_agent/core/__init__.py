"""The pure decision core of a flying camera: detection, noise, Eq. 1-10 and the agent step machine.

Plain Python + numpy (+ OpenCV for the detector); no rclpy, no message types. See
:mod:`flycam_agent.core.agent` for the three-round step of :class:`FlyingCamera`.
"""

from __future__ import annotations

from flycam_agent.core.agent import AgentConfig, FlyingCamera, GoalResult, PredictResult, StepPhase
from flycam_agent.core.detection import TargetDetection, detect_target
from flycam_agent.core.formation import GoalBranch, circle_intersection, ring_neighbours
from flycam_agent.core.noise import DetectionNoise, DetectionStatus, NoisyDetection

__all__ = [
    "AgentConfig",
    "DetectionNoise",
    "DetectionStatus",
    "FlyingCamera",
    "GoalBranch",
    "GoalResult",
    "NoisyDetection",
    "PredictResult",
    "StepPhase",
    "TargetDetection",
    "circle_intersection",
    "detect_target",
    "ring_neighbours",
]
