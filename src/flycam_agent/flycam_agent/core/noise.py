"""Detection noise and missed detections (SPEC 2, paper Fig. 7).

Each detected target position gets zero-mean Gaussian noise of standard deviation
``sigma_n = p_n * W`` [px] on each image axis, and a detection is dropped with probability
``p_m`` per frame. Every agent has its own generator ``np.random.default_rng([seed, agent_id])``
and draws the same three numbers at every step, in a fixed order, whatever happens: one uniform
(the drop test, dropped when ``uniform < p_m``) and then two standard normals (u, v). A run is
therefore reproducible and the random sequence of a run does not depend on p_n, p_m or on what
the camera saw, which keeps runs with different noise parameters comparable. The noisy position
is not clipped to the image: Eq. 1 is defined for any x~.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.contract import DetectionStatus
from flycam_agent.core.detection import TargetDetection

__all__ = ["DetectionNoise", "DetectionStatus", "NoisyDetection"]


@dataclass(frozen=True)
class NoisyDetection:
    """A detection as the thrust control uses it (after noise and drops).

    Attributes:
        status: DETECTED, NOT_VISIBLE or DROPPED.
        u: target position [px], centred image coordinates, to the right; NaN unless DETECTED.
        v: target position [px], centred image coordinates, downwards; NaN unless DETECTED.
        pixel_count: target pixels found before the noise model (0 when NOT_VISIBLE).
    """

    status: DetectionStatus
    u: float
    v: float
    pixel_count: int

    def __post_init__(self) -> None:
        if self.pixel_count < 0:
            raise ValueError(f"NoisyDetection.pixel_count must be >= 0, got {self.pixel_count}")
        if self.status == DetectionStatus.DETECTED:
            if not (math.isfinite(self.u) and math.isfinite(self.v)):
                raise ValueError(f"a DETECTED target needs finite (u, v) [px], got ({self.u}, {self.v})")
        elif not (math.isnan(self.u) and math.isnan(self.v)):
            raise ValueError(f"status {self.status.name} needs u = v = NaN, got ({self.u}, {self.v})")

    @property
    def detected(self) -> bool:
        """True when the status is DETECTED."""
        return self.status == DetectionStatus.DETECTED


class DetectionNoise:
    """Seeded per-agent noise and missed-detection model.

    Args:
        noise_pn: p_n in [0, 1]; the noise standard deviation is ``p_n * image_size`` [px].
        miss_pm: p_m in [0, 1], the probability of dropping a detection in a frame.
        image_size: image width W [px] (> 0).
        seed: run seed (integer >= 0).
        agent_id: agent id (integer >= 0); the generator is ``default_rng([seed, agent_id])``.
    """

    def __init__(self, *, noise_pn: float, miss_pm: float, image_size: int, seed: int, agent_id: int) -> None:
        if not (math.isfinite(noise_pn) and 0.0 <= noise_pn <= 1.0):
            raise ValueError(f"noise_pn must be in [0, 1], got {noise_pn}")
        if not (math.isfinite(miss_pm) and 0.0 <= miss_pm <= 1.0):
            raise ValueError(f"miss_pm must be in [0, 1], got {miss_pm}")
        if image_size <= 0:
            raise ValueError(f"image_size must be positive, got {image_size}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        if agent_id < 0:
            raise ValueError(f"agent_id must be >= 0, got {agent_id}")
        self._miss_pm = float(miss_pm)
        self._sigma_px = float(noise_pn) * float(image_size)
        self._rng = np.random.default_rng([int(seed), int(agent_id)])

    @property
    def sigma_px(self) -> float:
        """Noise standard deviation [px] on each image axis."""
        return self._sigma_px

    def apply(self, detection: TargetDetection) -> NoisyDetection:
        """Apply one frame of noise and drop test to ``detection``.

        Always consumes one uniform and two normals from the generator (fixed order), so the
        sequence is the same for every detection outcome and every (p_n, p_m).
        """
        drop_draw = float(self._rng.random())
        normals = self._rng.standard_normal(2)
        if not detection.detected:
            return NoisyDetection(DetectionStatus.NOT_VISIBLE, math.nan, math.nan, 0)
        if drop_draw < self._miss_pm:
            return NoisyDetection(DetectionStatus.DROPPED, math.nan, math.nan, detection.pixel_count)
        return NoisyDetection(
            DetectionStatus.DETECTED,
            detection.u + self._sigma_px * float(normals[0]),
            detection.v + self._sigma_px * float(normals[1]),
            detection.pixel_count,
        )
