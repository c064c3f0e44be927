"""The trajectory type shared by the shipped trajectories and the generated paths (one row per control step).

Kept apart from :mod:`flycam_world.core.trajectories` (which loads and builds the shipped ones and
resolves the generated names of :mod:`flycam_world.core.generated`) so that neither imports the other
back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray

__all__ = ["CONTROL_PERIOD_S", "Trajectory", "filtered_noise"]

#: dk [s], one row per control step
CONTROL_PERIOD_S = 0.04


@dataclass(frozen=True)
class Trajectory:
    """A target trajectory sampled at the control steps.

    Attributes:
        name: "LT", "ST", "T1", "T2" or the file stem.
        t: time [s], shape (n,), t[k] = k * dk.
        position: target centre [m], world frame, shape (n, 3); z is the height of the
            centre above the ground (constant).
        velocity: target velocity [m/s], world frame, shape (n, 3); vz = 0.
    """

    name: str
    t: FloatArray
    position: FloatArray
    velocity: FloatArray

    @property
    def steps(self) -> int:
        """Number of control steps (rows - 1)."""
        return int(self.t.shape[0]) - 1

    @property
    def duration(self) -> float:
        """t[-1] [s]."""
        return float(self.t[-1])

    @property
    def average_velocity(self) -> FloatArray:
        """(position[-1] - position[0]) / duration [m/s], world frame, shape (3,)."""
        return np.asarray((self.position[-1] - self.position[0]) / self.duration, dtype=float)

    @property
    def mean_velocity(self) -> FloatArray:
        """Mean of the velocity samples [m/s], world frame, shape (3,)."""
        return np.asarray(self.velocity.mean(axis=0), dtype=float)


def filtered_noise(rng: np.random.Generator, n: int, kernel_std_steps: float) -> FloatArray:
    """Zero-mean, unit-std Gaussian noise of length n smoothed by a Gaussian kernel."""
    half = math.ceil(4.0 * kernel_std_steps)
    white = rng.standard_normal(n + 2 * half)
    offsets = np.arange(-half, half + 1, dtype=float)
    kernel = np.exp(-0.5 * (offsets / kernel_std_steps) ** 2)
    kernel /= kernel.sum()
    smooth = np.convolve(white, kernel, mode="valid")
    smooth -= smooth.mean()
    return np.asarray(smooth / smooth.std(), dtype=float)
