"""Geodetic ↔ local NED about home: the flat-Earth mapping the estimator uses.

The estimator (autopilot.estimator) turns GPS fixes into NED metres from home
with Δn = Δlat·π/180·R and Δe = Δlon·π/180·R·cos(lat_home) on a sphere of
radius R = :data:`EARTH_RADIUS_M` = 6 371 000 m (the mean radius; the plant's GPS
model and PX4 use the same); mission items, fences and guided targets go through
the same mapping so a waypoint lands where the estimate will say it is.  This is
the autopilot's one Earth radius.
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6371000.0   # mean radius, m: as the plant's GPS model and PX4


def ned_from_global(lat_deg: float, lon_deg: float, alt_msl_m: float, home) -> np.ndarray:
    """NED metres from home = (lat_deg, lon_deg, alt_msl_m) of the origin."""
    lat0, lon0, alt0 = home
    dn = math.radians(lat_deg - lat0) * EARTH_RADIUS_M
    dlon = (lon_deg - lon0 + 180.0) % 360.0 - 180.0
    de = math.radians(dlon) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([dn, de, alt0 - alt_msl_m])


def global_from_ned(p_ned, home) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_msl_m) of a NED point relative to home."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(p_ned[0] / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(p_ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - p_ned[2]
