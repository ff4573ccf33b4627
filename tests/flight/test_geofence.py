"""Geofence geometry: polygons and circles from fence items, inclusion/exclusion, limits."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.geo import global_from_ned, ned_from_global
from autopilot.geofence import (FENCE_CIRCLE_EXCLUSION, FENCE_CIRCLE_INCLUSION,
                                FENCE_POLYGON_EXCLUSION, FENCE_POLYGON_INCLUSION, FenceError,
                                Geofence, point_in_polygon)
from autopilot.vehicle_api import MissionItem

HOME = (50.2885, 18.6773, 0.0)


def item(seq, cmd, n, e, p1=0.0):
    lat, lon, _ = global_from_ned([n, e, 0.0], HOME)
    return MissionItem(seq, 5, cmd, p1, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)),
                       0.0, mission_type=1)


def square(seq0, cmd, half):
    corners = [(-half, -half), (-half, half), (half, half), (half, -half)]
    return [item(seq0 + k, cmd, n, e, 4) for k, (n, e) in enumerate(corners)]


def test_geo_round_trip():
    p = np.array([123.4, -56.7, -8.9])
    lat, lon, alt = global_from_ned(p, HOME)
    assert ned_from_global(lat, lon, alt, HOME) == pytest.approx(p, abs=1e-6)


def test_point_in_polygon_concave():
    # an L shape
    v = np.array([[0, 0], [0, 10], [5, 10], [5, 5], [10, 5], [10, 0]], float)
    assert point_in_polygon((2, 2), v)
    assert point_in_polygon((8, 2), v)
    assert not point_in_polygon((8, 8), v)          # the notch
    assert point_in_polygon((0, 5), v)              # on an edge counts inside
    assert not point_in_polygon((-1, 5), v)


def test_inclusion_polygon_and_exclusion_circle():
    items = square(0, FENCE_POLYGON_INCLUSION, 20.0) + [item(4, FENCE_CIRCLE_EXCLUSION, 10, 0, 3.0)]
    fence = Geofence.from_items(items, HOME)
    assert len(fence.polygons) == 1 and len(fence.circles) == 1
    assert fence.breach([0, 0, -5]) is None
    assert "inclusion" in fence.breach([25, 0, -5])
    assert "exclusion" in fence.breach([11, 1, -5])
    assert fence.breach([14, 0, -5]) is None        # a degE7 quantum is ~1 cm: away from edges


def test_several_inclusions_are_a_union():
    items = [item(0, FENCE_CIRCLE_INCLUSION, 0, 0, 5.0), item(1, FENCE_CIRCLE_INCLUSION, 20, 0, 5.0)]
    fence = Geofence.from_items(items, HOME)
    assert fence.breach([0, 0, 0]) is None and fence.breach([20, 3, 0]) is None
    assert fence.breach([10, 0, 0]) is not None


def test_height_and_distance_limits():
    fence = Geofence()
    assert fence.breach([0, 0, -30], max_ver_m=25.0).startswith("above")
    assert fence.breach([0, 0, -20], max_ver_m=25.0) is None
    assert fence.breach([30, 40, 0], max_hor_m=49.0).startswith("beyond")
    assert fence.breach([30, 40, 0], max_hor_m=0.0) is None     # 0: off


def test_malformed_fences_are_errors():
    with pytest.raises(FenceError):     # a polygon of 4 with only 3 vertices
        Geofence.from_items(square(0, FENCE_POLYGON_INCLUSION, 5.0)[:3], HOME)
    mixed = square(0, FENCE_POLYGON_INCLUSION, 5.0)
    mixed[2] = item(2, FENCE_POLYGON_EXCLUSION, 5, 5, 4)
    with pytest.raises(FenceError):
        Geofence.from_items(mixed, HOME)
    with pytest.raises(FenceError):
        Geofence.from_items([item(0, FENCE_CIRCLE_INCLUSION, 0, 0, -1.0)], HOME)
    with pytest.raises(FenceError):
        Geofence.from_items([item(0, 16, 0, 0)], HOME)
    with pytest.raises(FenceError):
        Geofence.from_items([item(0, FENCE_CIRCLE_INCLUSION, 0, 0, 5.0)], None)
