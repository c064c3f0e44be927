"""Where each PX4 SITL vehicle starts: SIH home coordinates for the Eq. 11 take-off points (pure).

PX4's SIH simulator starts a vehicle on the ground at the geodetic point of its parameters
``SIH_LOC_LAT0``, ``SIH_LOC_LON0`` (degrees, float32 parameters) and ``SIH_LOC_H0`` (m AMSL). The
flycam world frame (ENU, origin at the target's start point on the ground) is pinned to a reference
point (:data:`REFERENCE_LAT_DEG`, :data:`REFERENCE_LON_DEG`, PX4's own SIH default); drone i's home is
the point below its Eq. 11 start position. The conversion is PX4's own local projection
(azimuthal equidistant on a sphere of radius :data:`EARTH_RADIUS_M`, ``lib/geo`` ``MapProjection``),
so the local frames of the estimators and the world frame agree.

A float32 parameter holds a latitude near 47 deg to about 4e-6 deg (0.4 m): :func:`sih_home` rounds the
coordinates as PX4 stores them and returns where the vehicle really starts, which the scene node uses
as that vehicle's home (the rest of the difference between the world frame and a vehicle's local
frame is its estimator's origin error, a few centimetres in SIH).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.geometry import FloatArray

__all__ = ["EARTH_RADIUS_M", "REFERENCE_LAT_DEG", "REFERENCE_LON_DEG", "SihHome", "project", "reproject", "sih_home"]

EARTH_RADIUS_M = 6371000.0
"""PX4's ``CONSTANTS_RADIUS_OF_EARTH`` [m]."""
REFERENCE_LAT_DEG = 47.397742
"""Latitude [deg] of the world origin (PX4's default SIH_LOC_LAT0)."""
REFERENCE_LON_DEG = 8.545594
"""Longitude [deg] of the world origin (PX4's default SIH_LOC_LON0)."""


def project(lat_deg: float, lon_deg: float, ref_lat_deg: float = REFERENCE_LAT_DEG,
            ref_lon_deg: float = REFERENCE_LON_DEG) -> tuple[float, float]:
    """(north, east) [m] of a geodetic point from the reference point (PX4 ``MapProjection::project``)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    ref_lat, ref_lon = math.radians(ref_lat_deg), math.radians(ref_lon_deg)
    cos_d_lon = math.cos(lon - ref_lon)
    arg = min(1.0, max(-1.0, math.sin(ref_lat) * math.sin(lat) + math.cos(ref_lat) * math.cos(lat) * cos_d_lon))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 0.0 else 1.0
    north = k * (math.cos(ref_lat) * math.sin(lat) - math.sin(ref_lat) * math.cos(lat) * cos_d_lon) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(lon - ref_lon) * EARTH_RADIUS_M
    return north, east


def reproject(north_m: float, east_m: float, ref_lat_deg: float = REFERENCE_LAT_DEG,
              ref_lon_deg: float = REFERENCE_LON_DEG) -> tuple[float, float]:
    """(lat, lon) [deg] of a point (north, east) [m] from the reference point (PX4 ``MapProjection::reproject``)."""
    ref_lat, ref_lon = math.radians(ref_lat_deg), math.radians(ref_lon_deg)
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return ref_lat_deg, ref_lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(ref_lat) + x * sin_c * math.cos(ref_lat) / c)
    lon = ref_lon + math.atan2(y * sin_c, c * math.cos(ref_lat) * cos_c - x * math.sin(ref_lat) * sin_c)
    return math.degrees(lat), math.degrees(lon)


@dataclass(frozen=True)
class SihHome:
    """A vehicle's SIH start.

    Attributes:
        lat_deg, lon_deg: the parameter values (as float32 stores them).
        world_position: where that puts the vehicle [m, world ENU], on the ground (z = 0).
    """

    lat_deg: float
    lon_deg: float
    world_position: FloatArray


def sih_home(world_xy: tuple[float, float] | FloatArray) -> SihHome:
    """The SIH home of a vehicle that should start below ``world_xy`` = (east, north) [m, world ENU]."""
    east, north = (float(v) for v in world_xy)
    lat, lon = reproject(north, east)
    lat32, lon32 = float(np.float32(lat)), float(np.float32(lon))
    real_north, real_east = project(lat32, lon32)
    return SihHome(lat_deg=lat32, lon_deg=lon32, world_position=np.array([real_east, real_north, 0.0]))
