"""Target detection in an RGB image (SPEC 2): the target is a saturated red box.

The world renders the target as a pure red box (RGB ~ (255, 0, 0), darker where shaded) on a
textured ground of greys, greens and browns. A pixel is a target pixel when its HSV colour is
saturated red (hue near 0/180 in OpenCV's 0..179 hue scale, high saturation, not black). The
detection is the centroid of *all* target pixels, in centred image coordinates (u right, v down,
``geometry.pixel_to_centred``), so a target cut by the image border gives the centroid of its
visible part.

Pure OpenCV + numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.geometry import pixel_to_centred

__all__ = [
    "RED_HUE_HIGH_MIN",
    "RED_HUE_LOW_MAX",
    "RED_SATURATION_MIN",
    "RED_VALUE_MIN",
    "TargetDetection",
    "detect_target",
    "red_mask",
]

# OpenCV 8-bit HSV: hue in [0, 179] (degrees / 2), saturation and value in [0, 255].
RED_HUE_LOW_MAX = 5
"""Largest hue [OpenCV units, deg/2] of the low red band [0, RED_HUE_LOW_MAX] (10 deg)."""
RED_HUE_HIGH_MIN = 175
"""Smallest hue [OpenCV units, deg/2] of the high red band [RED_HUE_HIGH_MIN, 179] (350 deg)."""
_HUE_MAX = 179
RED_SATURATION_MIN = 170
"""Smallest saturation [0..255] of a target pixel (0.67): browns and greys stay below or off-hue."""
RED_VALUE_MIN = 40
"""Smallest value (brightness) [0..255] of a target pixel: shaded red is kept, near-black dropped."""
_CHANNEL_MAX = 255
_RGB_CHANNELS = 3
_IMAGE_NDIM = 3


@dataclass(frozen=True)
class TargetDetection:
    """Where the target is in one image.

    Attributes:
        detected: True when at least one target pixel was found.
        u: centroid [px], centred image coordinates, to the image right; NaN when not detected.
        v: centroid [px], centred image coordinates, to the image bottom; NaN when not detected.
        pixel_count: number of target pixels (0 when not detected).
    """

    detected: bool
    u: float
    v: float
    pixel_count: int

    def __post_init__(self) -> None:
        if self.pixel_count < 0:
            raise ValueError(f"TargetDetection.pixel_count must be >= 0, got {self.pixel_count}")
        if self.detected:
            if not (math.isfinite(self.u) and math.isfinite(self.v)):
                raise ValueError(f"a detected target needs finite (u, v) [px], got ({self.u}, {self.v})")
        elif not (math.isnan(self.u) and math.isnan(self.v) and self.pixel_count == 0):
            raise ValueError(
                f"a target that is not detected must have u = v = NaN and pixel_count = 0, "
                f"got ({self.u}, {self.v}, {self.pixel_count})"
            )

    @classmethod
    def not_detected(cls) -> TargetDetection:
        """The detection of an image without target pixels."""
        return cls(detected=False, u=math.nan, v=math.nan, pixel_count=0)

    @classmethod
    def from_projection(
        cls, u: float, v: float, *, pixel_count: int = 1, image_size: int | None = None
    ) -> TargetDetection:
        """Detection from an exact projection of the target centre (the world's projection camera mode).

        Args:
            u: projected target centre [px], centred image coordinates, to the right.
            v: projected target centre [px], centred image coordinates, downwards.
            pixel_count: pixel count to report (the projection has no pixels; 1 by default).
            image_size: if given, the side W = H [px] of the square image; a centre outside
                ``[-W/2, W/2]`` on either axis gives "not detected" (borders count as inside).

        NaN coordinates (a point behind the camera, as ``geometry.project_points`` returns) give
        "not detected"; infinite coordinates raise ``ValueError``.
        """
        u, v = float(u), float(v)
        if math.isnan(u) or math.isnan(v):
            return cls.not_detected()
        if not (math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"projected target centre must be finite, got ({u}, {v}) px")
        if pixel_count < 1:
            raise ValueError(f"a projected detection needs pixel_count >= 1, got {pixel_count}")
        if image_size is not None:
            if image_size <= 0:
                raise ValueError(f"image_size must be positive, got {image_size}")
            half = image_size / 2.0
            if abs(u) > half or abs(v) > half:
                return cls.not_detected()
        return cls(detected=True, u=u, v=v, pixel_count=int(pixel_count))


def _check_image(image_rgb: np.ndarray) -> None:
    if not isinstance(image_rgb, np.ndarray):
        raise ValueError(f"image must be a numpy uint8 HxWx3 RGB array, got {type(image_rgb).__name__}")
    if (
        image_rgb.dtype != np.uint8
        or image_rgb.ndim != _IMAGE_NDIM
        or image_rgb.shape[2] != _RGB_CHANNELS
        or image_rgb.shape[0] == 0
        or image_rgb.shape[1] == 0
    ):
        raise ValueError(f"image must be uint8 HxWx3 RGB (non-empty), got {image_rgb.dtype} {image_rgb.shape}")


def red_mask(image_rgb: np.ndarray) -> NDArray[np.bool_]:
    """Boolean HxW mask of the saturated red (target) pixels of an RGB uint8 HxWx3 image."""
    _check_image(image_rgb)
    hsv = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2HSV)
    low = cv2.inRange(hsv, (0, RED_SATURATION_MIN, RED_VALUE_MIN), (RED_HUE_LOW_MAX, _CHANNEL_MAX, _CHANNEL_MAX))
    high = cv2.inRange(
        hsv, (RED_HUE_HIGH_MIN, RED_SATURATION_MIN, RED_VALUE_MIN), (_HUE_MAX, _CHANNEL_MAX, _CHANNEL_MAX)
    )
    mask: NDArray[np.bool_] = (low > 0) | (high > 0)
    return mask


def detect_target(image_rgb: np.ndarray) -> TargetDetection:
    """Find the red target in an RGB image.

    Args:
        image_rgb: uint8 array of shape (H, W, 3), channels R, G, B.

    Returns:
        The centroid of all saturated red pixels in centred image coordinates [px] (pixel
        (col, row) has its centre at ``u = col + 0.5 - W/2``, ``v = row + 0.5 - H/2``), or
        ``TargetDetection.not_detected()`` when there is none.

    Raises:
        ValueError: the image is not a non-empty uint8 HxWx3 array.
    """
    mask = red_mask(image_rgb)
    rows, cols = np.nonzero(mask)
    count = int(rows.size)
    if count == 0:
        return TargetDetection.not_detected()
    height, width = mask.shape
    uv = pixel_to_centred(float(cols.mean()), float(rows.mean()), width, height)
    return TargetDetection(detected=True, u=float(uv[0]), v=float(uv[1]), pixel_count=count)
