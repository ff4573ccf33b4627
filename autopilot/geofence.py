"""Geofence: the fence list of the mission protocol, plus PX4's distance and height limits.

Fence items (MAV_MISSION_TYPE_FENCE, MISSION_ITEM_INT with x, y in degE7):

| command | meaning |
| --- | --- |
| MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001), param1 = vertex count | one vertex of an inclusion polygon; ``param1`` consecutive items make the polygon |
| MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION (5002) | the same, exclusion |
| MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003), param1 = radius (m) | inclusion circle about (x, y) |
| MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION (5004) | exclusion circle |
| MAV_CMD_NAV_FENCE_RETURN_POINT (5000) | kept, not used by Return |

The vehicle is inside when it is inside at least one inclusion area (if
there is any), outside every exclusion area, within GF_MAX_HOR_DIST of home
and at most GF_MAX_VER_DIST above it (each 0 = off), as PX4 does.  Geometry
is in the local NED plane about the origin (:mod:`autopilot.geo`); the distances are
from home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geo import ned_from_global

FENCE_RETURN_POINT = 5000
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
FENCE_COMMANDS = (FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION,
                  FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION)

# frames whose x, y are lat/lon degE7 (MAV_FRAME_GLOBAL*, *_INT, *_TERRAIN_ALT*)
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)
LOCAL_NED_FRAME = 1


class FenceError(ValueError):
    """The fence list is malformed (a polygon with too few or inconsistent vertices, ...)."""


@dataclass(frozen=True)
class Polygon:
    vertices_ne: np.ndarray        # (n, 2) m
    inclusion: bool

    def contains(self, p_ne) -> bool:
        return point_in_polygon(p_ne, self.vertices_ne)


@dataclass(frozen=True)
class Circle:
    center_ne: np.ndarray          # (2,) m
    radius_m: float
    inclusion: bool

    def contains(self, p_ne) -> bool:
        return math.hypot(p_ne[0] - self.center_ne[0], p_ne[1] - self.center_ne[1]) <= self.radius_m


def point_in_polygon(p_ne, vertices_ne) -> bool:
    """Even-odd ray casting in the NE plane (a point on an edge counts as inside)."""
    x, y = float(p_ne[0]), float(p_ne[1])
    v = np.asarray(vertices_ne, float)
    n = len(v)
    inside = False
    for i in range(n):
        x1, y1 = v[i]
        x2, y2 = v[(i + 1) % n]
        # on the edge?
        cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        if abs(cross) < 1e-9 and min(x1, x2) - 1e-9 <= x <= max(x1, x2) + 1e-9 \
                and min(y1, y2) - 1e-9 <= y <= max(y1, y2) + 1e-9:
            return True
        if (y1 > y) != (y2 > y):
            x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_at:
                inside = not inside
    return inside


def _item_ne(item, home) -> np.ndarray:
    if item.frame == LOCAL_NED_FRAME:
        return np.array([item.x * 1e-4, item.y * 1e-4])
    if item.frame in GLOBAL_FRAMES:
        if home is None:
            raise FenceError("fence in global coordinates but home is not known yet")
        return ned_from_global(item.x * 1e-7, item.y * 1e-7, home[2], home)[:2]
    raise FenceError(f"fence item {item.seq}: frame {item.frame} not supported")


@dataclass
class Geofence:
    polygons: list = field(default_factory=list)
    circles: list = field(default_factory=list)
    return_point_ne: np.ndarray | None = None

    @classmethod
    def from_items(cls, items, home) -> "Geofence":
        """Parse a fence list (MissionItem-like objects) about ``home`` (lat, lon, alt)."""
        fence = cls()
        items = sorted(items, key=lambda it: it.seq)
        k = 0
        while k < len(items):
            it = items[k]
            cmd = it.command
            if cmd in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
                n = int(round(it.param1))
                if n < 3:
                    raise FenceError(f"fence item {it.seq}: polygon with {n} vertices")
                group = items[k:k + n]
                if len(group) < n or any(g.command != cmd or int(round(g.param1)) != n
                                         for g in group):
                    raise FenceError(f"fence item {it.seq}: polygon of {n} vertices is "
                                     f"interrupted")
                fence.polygons.append(Polygon(np.array([_item_ne(g, home) for g in group]),
                                              cmd == FENCE_POLYGON_INCLUSION))
                k += n
                continue
            if cmd in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
                if not (math.isfinite(it.param1) and it.param1 > 0):
                    raise FenceError(f"fence item {it.seq}: circle radius {it.param1!r}")
                fence.circles.append(Circle(_item_ne(it, home), float(it.param1),
                                            cmd == FENCE_CIRCLE_INCLUSION))
            elif cmd == FENCE_RETURN_POINT:
                fence.return_point_ne = _item_ne(it, home)
            else:
                raise FenceError(f"fence item {it.seq}: command {cmd} is not a fence command")
            k += 1
        return fence

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles

    def breach(self, p_ned, max_hor_m: float = 0.0, max_ver_m: float = 0.0,
               home_ned=(0.0, 0.0, 0.0)) -> str | None:
        """Why ``p_ned`` (NED from the origin) is outside the fence, or None when inside.
        The distances are measured from ``home_ned``, the areas are in the origin's frame."""
        p_ne = (float(p_ned[0]), float(p_ned[1]))
        if max_ver_m > 0.0 and float(home_ned[2]) - float(p_ned[2]) > max_ver_m:
            return f"above the maximum height {max_ver_m:g} m"
        if max_hor_m > 0.0 and math.hypot(p_ne[0] - float(home_ned[0]),
                                          p_ne[1] - float(home_ned[1])) > max_hor_m:
            return f"beyond {max_hor_m:g} m from home"
        areas = self.polygons + self.circles
        inclusions = [a for a in areas if a.inclusion]
        if inclusions and not any(a.contains(p_ne) for a in inclusions):
            return "outside the inclusion fence"
        for a in areas:
            if not a.inclusion and a.contains(p_ne):
                return "inside an exclusion fence"
        return None
