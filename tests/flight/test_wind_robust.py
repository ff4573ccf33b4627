"""Flight in a steady wind with the position integral (QS_POS_INT = 1, the users' default),
flown through the pytest plugin's vehicle like a user's test.

Goals (issue: hold the spot in wind): a mission at 2 m/s in a 5 m/s crosswind keeps a
cross-track RMS within 0.2 m, reaches every waypoint within NAV_ACC_RAD, and touches
down within 0.3 m of its landing point. On the truth estimator, so the figures are the
controller's; the EKF adds its own horizontal error (GPS 0.3 m noise, 0.5 m wander).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.planfile import make_item

LEG_N_M = 20.0
ALT_M = 5.0
M_PER_DEG_LAT = 111_319.49


def _mission(lat0: float, lon0: float) -> list:
    """Takeoff, 20 m north, back to the start, land there: both legs across the wind."""
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    north = lat0 + LEG_N_M / M_PER_DEG_LAT
    nan = math.nan
    return [make_item(rel, mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan, lat0, lon0, ALT_M]),
            make_item(rel, mavlink.MAV_CMD_NAV_WAYPOINT, [0, 0, 0, nan, north, lon0, ALT_M]),
            make_item(rel, mavlink.MAV_CMD_NAV_WAYPOINT, [0, 0, 0, nan, lat0, lon0, ALT_M]),
            make_item(rel, mavlink.MAV_CMD_NAV_LAND, [0, 0, 0, nan, lat0, lon0, 0.0])]


@pytest.mark.slow
def test_mission_in_a_5_m_s_crosswind_stays_on_its_line_and_lands_on_its_point(
        quadsitl_vehicle):
    v = quadsitl_vehicle(estimator="truth", seed=7, wind_m_s=(0.0, 5.0, 0.0))  # blows east
    v.wait_until(lambda s: not math.isnan(s.lat_deg), sim_s=10, what="a global position")
    assert v.get_param("QS_POS_INT") == 1
    v.upload_mission(_mission(v.state.lat_deg, v.state.lon_deg))
    v.arm()
    v.set_mode("mission")
    v.wait_until(lambda s: s.landed and not s.armed, sim_s=120, what="mission flown, landed")
    v.stop()
    t = v.truth()
    n, e, h = t["p_n_m"] - t["p_n_m"][0], t["p_e_m"] - t["p_e_m"][0], -t["p_d_m"]
    assert abs(np.median(t["wind_e_m_s"][h > 2.0]) - 5.0) < 0.01     # the wind was there
    # the motors stopped on the ground: in this wind the land detector once took the
    # hover for a touchdown and cut them 4 m up (tests/flight/test_land_in_wind.py)
    u = sum(t[f"u{i}_cmd_V"] for i in range(1, 5))
    k_off = np.flatnonzero((u == 0.0) & (t["t_s"] > 10.0))[0]
    assert abs(h[k_off] - h[0]) < 0.05, f"motors off {h[k_off] - h[0]:.2f} m up"
    # on the legs: between 2 m from either end, at mission height (±0.5 m)
    on_leg = (n > 2.0) & (n < LEG_N_M - 2.0) & (np.abs(h - h[0] - ALT_M) < 0.5)
    # both 16 m stretches at 2 m/s, 50 Hz truth; half of it (the wind also moves the height)
    assert on_leg.sum() > 2 * 16 / 2.0 * 50 * 0.5
    # the height holds through the far waypoint, where the mission doubles back and r turns
    # on the spot (it once stepped its heading by 180°: the yaw loop saturated and the
    # vehicle climbed 1.4 m); 0.3 m: the 0.1 m the resting CoM sits above the ground (the
    # mission's heights are the ground's) plus the 0.2 m the legs are allowed across
    away = np.flatnonzero(n > 2.0)
    legs = slice(away[0], away[-1] + 1)
    assert np.max(np.abs(h[legs] - h[0] - ALT_M)) < 0.3, np.max(np.abs(h[legs] - h[0] - ALT_M))
    cross_rms = float(np.sqrt(np.mean(e[on_leg] ** 2)))
    print(f"cross-track RMS {cross_rms:.3f} m, max {np.max(np.abs(e[on_leg])):.3f} m")
    assert cross_rms < 0.2
    # every waypoint within NAV_ACC_RAD (2 m) in truth
    assert min(math.hypot(a - LEG_N_M, b) for a, b in zip(n, e)) < 2.0
    touchdown = math.hypot(n[-1], e[-1])
    print(f"touchdown {touchdown:.3f} m from the landing point")
    assert touchdown < 0.3
