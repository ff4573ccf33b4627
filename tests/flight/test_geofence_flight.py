"""Geofence in flight (in-process closed loop, truth estimator): the predictive margin,
Return leaving at once, and DO_CHANGE_SPEED for the reposition after it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.geo import global_from_ned
from autopilot.vehicle_api import MissionItem, MissionType
from flight_sim import Sim, airborne

NAN = math.nan
FENCE_M = 10.0


def wp(home, seq, n, e, alt):
    lat, lon, _ = global_from_ned([n, e, 0.0], home)
    return MissionItem(seq, 6, 16, 0, 0, 0, NAN, int(round(lat * 1e7)), int(round(lon * 1e7)),
                       alt)


@pytest.mark.parametrize("speed", [2.0, 3.0])
def test_return_on_a_breach_stays_within_3m_outside_and_leaves_at_once(speed):
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.cmd.set_param_override("GF_MAX_HOR_DIST", FENCE_M)
    sim.cmd.set_param_override("GF_ACTION", 3)                   # return
    sim.cmd.set_param_override("MPC_XY_CRUISE", speed)
    home = sim.plant.home
    sim.cmd.missions.replace(MissionType.MISSION, [wp(home, 0, 40, 0, 5)])
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()

    sim.run(12.0, script)
    a = sim.arrays()
    t, x = a["t"], a["x"]
    r = np.hypot(x[:, 0], x[:, 1])
    k_ret = int(np.argmax(a["mode"] == "return"))
    assert a["mode"][k_ret] == "return"
    k_far = int(np.argmax(r))
    p_ref = a["p_ref"]
    r_ref = np.hypot(p_ref[:, 0], p_ref[:, 1])
    k_far_ref = int(np.nanargmax(r_ref))
    v_ret = math.hypot(x[k_ret, 3], x[k_ret, 4])
    brake_s = speed / 1.5 + 1.5 / 3.0              # S-curve v → 0: MPC_ACC_HOR, MPC_JERK_AUTO
    print(f"\n{speed} m/s: return at r = {r[k_ret]:.2f} m ({v_ret:.2f} m/s), farthest "
          f"{r[k_far] - FENCE_M:.2f} m outside; the reference turns home "
          f"{t[k_far_ref] - t[k_ret]:.2f} s after the return began (S-curve stop "
          f"{brake_s:.2f} s), the vehicle {t[k_far] - t[k_ret]:.2f} s")
    assert v_ret > 0.95 * speed                    # caught at the mission's speed
    assert r[k_far] - FENCE_M <= 3.0
    # leaves at once: the reference's distance falls from the end of the stop on (no
    # climb, hold or turn on the spot first); two 4 ms frames of slack
    assert t[k_far_ref] - t[k_ret] <= brake_s + 0.008
    assert r[-1] < r[k_far] - 3.0                  # and keeps going home


def test_do_change_speed_applies_to_the_reposition_after_it():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    home = sim.plant.home
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            assert s.cmd.change_speed(3.0).ok
            lat, lon, _ = global_from_ned([40.0, 0.0, 0.0], home)
            st["go"] = s.cmd.reposition(lat, lon, 5.0, relative_alt=True)

    sim.run(12.0, script)
    assert st["go"].ok
    a = sim.arrays()
    v = np.hypot(a["x"][:, 3], a["x"][:, 4])
    print(f"\nreposition after DO_CHANGE_SPEED 3 m/s: top speed {v.max():.2f} m/s")
    # the reference cruises at 3 m/s; the LQR tracks a speed to 2 % (the §4.3 profile)
    assert v.max() == pytest.approx(3.0, abs=0.1)
