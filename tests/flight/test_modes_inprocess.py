"""Flight modes and failsafes in the in-process closed loop (plant object + autopilot object).

Fast checks of the upper level on the full nonlinear plant (ground contact, battery,
sensors' GPS status), with the Commander driven per frame as the MAVLink face would.
The same scenarios over real UDP are in test_closed_loop_udp.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.failsafe import Action
from autopilot.flight_params import DEFAULTS
from autopilot.geo import global_from_ned
from autopilot.trajectory import MotionLimits, change_distance
from autopilot.vehicle_api import FlightMode, MissionItem, MissionType, Result
from flight_sim import Sim, airborne, stick

NAN = float("nan")
FRAME_S = 0.004


def wp(home, seq, n, e, alt, cmd=16, p1=0.0, p2=0.0, p3=0.0, p4=NAN):
    lat, lon, _ = global_from_ned([n, e, 0.0], home)
    return MissionItem(seq, 6, cmd, p1, p2, p3, p4, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), alt)


def first_time(a, cond):
    k = np.flatnonzero(cond)
    return a["t"][k[0]] if len(k) else None


def settled_speed_error(t, v, v_ref, settle_s=1.0):
    """|v − v_ref| / |v_ref| where the reference velocity has not changed for ``settle_s``."""
    out = []
    k0 = 0
    for k in range(len(t)):
        while t[k0] < t[k] - settle_s:
            k0 += 1
        if t[k] - t[0] < settle_s or np.linalg.norm(v_ref[k]) < 0.2:
            continue
        if np.max(np.abs(v_ref[k0:k + 1] - v_ref[k])) < 1e-6:
            out.append(np.linalg.norm(v[k] - v_ref[k]) / np.linalg.norm(v_ref[k]))
    return np.array(out)


def texts(sim):
    return sim.texts()


# --- takeoff, hold, land -------------------------------------------------------------------
def test_takeoff_hold_land_and_auto_disarm():
    sim = Sim()
    st = {}

    def script(s):
        if s.t >= 0.2 and "to" not in st:
            st["arm"] = s.cmd.arm()
            st["to"] = s.cmd.takeoff(3.0)
        if s.t >= 8.0 and "land" not in st:
            st["land"] = s.cmd.land()

    sim.run(25.0, script, stop=lambda s: "land" in st and not s.ap.flight.armed)
    a = sim.arrays()
    x = a["x"]
    assert st["to"].ok and st["land"].ok
    hold = (a["t"] > 6.0) & (a["t"] < 8.0)
    assert np.all(np.abs(x[hold, 2] - (-0.1 - 3.0)) < 0.05)     # 3 m above the resting CoM
    assert a["mode"][hold][0] == "hold"                         # takeoff → hold by itself
    assert not sim.ap.flight.armed                              # landed and disarmed itself
    assert abs(x[-1, 2] + 0.1) < 0.02 and np.hypot(*x[-1, :2]) < 0.05
    assert "Landed" in texts(sim) and "Disarmed (landed)" in texts(sim)
    assert sim.cmd.landed_state == 1                            # MAV_LANDED_STATE_ON_GROUND
    # descent limited to 1 m/s (VRS caveat) and touchdown at MPC_LAND_SPEED
    assert x[:, 5].max() < 1.05
    t_touch = first_time(a, (a["t"] > 9) & (x[:, 2] > -0.11))
    k = np.searchsorted(a["t"], t_touch - 0.3)
    assert x[k, 5] == pytest.approx(DEFAULTS["MPC_LAND_SPEED"], abs=0.1)


def test_home_is_where_the_vehicle_armed_and_set_home_outlasts_arming():
    """PX4's home: where the vehicle stood when it armed (Return lands there, relative
    altitude and the fence's distances count from there), not the NED origin; a home set
    by DO_SET_HOME stays across the next arming.  A first flight ends 6 m north of the
    origin; the second, armed there, returns there."""
    sim = Sim()
    origin = sim.plant.home
    lat6, lon6, _ = global_from_ned([6.0, 0.0, 0.0], origin)
    st = {}

    def script(s):
        if s.t >= 0.2 and "to" not in st:
            st["arm"], st["to"] = s.cmd.arm(), s.cmd.takeoff(3.0)
        if s.t >= 6.0 and "rep" not in st:
            st["rep"] = s.cmd.reposition(lat6, lon6, s.cmd.home[2] + 3.0)
        if s.t >= 14.0 and "land" not in st:
            st["land"] = s.cmd.land()

    sim.run(40.0, script, stop=lambda s: "land" in st and not s.ap.flight.armed)
    assert st["rep"].ok and not sim.ap.flight.armed
    assert np.hypot(*(sim.plant.x[:2] - [6.0, 0.0])) < 0.1
    # disarmed on the ground 6 m from its home: home followed it (farther than 1 m)
    assert np.hypot(*(sim.ap.flight.home_ned[:2] - [6.0, 0.0])) < 0.1
    # second flight, from 6 m north, with the fence 5 m about home: arming and the
    # return are about the new home, so neither breaches
    sim.cmd.set_param_override("GF_MAX_HOR_DIST", 5.0)
    t1 = sim.t
    st2 = {}

    def script2(s):
        if s.t >= t1 + 2.0 and "to" not in st2:
            st2["arm"], st2["to"] = s.cmd.arm(), s.cmd.takeoff(3.0)
        if s.t >= t1 + 8.0 and "rtl" not in st2:
            st2["rtl"] = s.cmd.return_to_launch()

    sim.run(t1 + 40.0, script2, stop=lambda s: "rtl" in st2 and not s.ap.flight.armed)
    assert st2["arm"].ok and st2["rtl"].ok, (st2, texts(sim)[-5:])
    assert not any("geofence" in t.lower() for t in texts(sim)), texts(sim)
    home = sim.cmd.home
    assert np.hypot(*(sim.ap.flight.home_ned[:2] - [6.0, 0.0])) < 0.1
    assert home[0] == pytest.approx(lat6, abs=0.1 / 111e3)
    assert np.hypot(*(sim.plant.x[:2] - sim.ap.flight.home_ned[:2])) < 0.1   # landed at home
    # DO_SET_HOME at the origin before a third arming: arming keeps it
    assert sim.cmd.set_home(origin[0], origin[1], origin[2]).ok
    sim.run(sim.t + 3.0)                                           # the rotors run down
    assert np.linalg.norm(sim.ap.flight.home_ned[:2]) < 1e-6       # not followed either
    out = sim.cmd.arm()                   # 6 m from the manual home, fence 5 m about it
    assert not out.ok and "beyond 5 m from home" in out.reason, out
    sim.cmd.set_param_override("GF_MAX_HOR_DIST", 0.0)
    assert sim.cmd.arm().ok
    assert np.linalg.norm(sim.ap.flight.home_ned[:2]) < 1e-6
    assert sim.cmd.disarm().ok


def test_disarm_in_air_refused_unless_forced():
    sim = Sim(airborne())
    sim.run(0.5)
    out = sim.cmd.disarm()
    assert out.result is Result.DENIED and "in the air" in out.reason
    assert sim.ap.flight.armed
    assert sim.cmd.disarm(force=True).ok and not sim.ap.flight.armed


def test_hold_brakes_a_moving_vehicle_smoothly():
    sim = Sim(airborne())
    st = {}

    def script(s):
        if s.t >= 0.5 and "off" not in st:
            s.cmd.set_position_target(v_ned=[2.0, 0.0, 0.0])
            st["off"] = s.cmd.set_mode(FlightMode.OFFBOARD)
        elif "off" in st and s.t < 4.0:
            s.cmd.set_position_target(v_ned=[2.0, 0.0, 0.0])
        if s.t >= 4.0 and "hold" not in st:
            st["hold"] = s.cmd.hold()
            st["x_hold"] = s.plant.x[0]

    sim.run(9.0, script)
    a = sim.arrays()
    x = a["x"]
    assert st["off"].ok and st["hold"].ok
    assert x[np.searchsorted(a["t"], 3.9), 3] == pytest.approx(2.0, abs=0.05)
    late = a["t"] > 8.0
    assert np.all(np.abs(x[late, 3:6]) < 0.02)
    # braking distance of the jerk-limited stop from 2 m/s: 1.83 m (+ a few cm lag)
    d = change_distance(2.0, 0.0, MotionLimits(DEFAULTS["MPC_ACC_HOR"], DEFAULTS["MPC_JERK_AUTO"]))
    assert x[-1, 0] - st["x_hold"] == pytest.approx(d, abs=0.1)
    assert np.all(x[a["t"] > 4.0, 0] <= x[-1, 0] + 0.1)         # no overshoot back and forth


# --- the paper's operator mode (§4.2) -----------------------------------------------------
def operator_run(position=True, x_stick=143, t_stick=6.0, duration=14.0):
    sim = Sim(airborne())
    st = {}

    def script(s):
        if s.t < 1.0:
            stick(s)
            return
        if "mode" not in st:
            stick(s)
            st["mode"] = s.cmd.set_mode(FlightMode.POSITION if position else FlightMode.ALTITUDE)
        stick(s, x=x_stick if s.t < 1.0 + t_stick else 0.0)

    sim.run(duration, script)
    assert st["mode"].ok
    return sim, sim.arrays()


def test_operator_mode_paper_4_2_stop():
    sim, a = operator_run()
    t, x = a["t"], a["x"]
    after = t >= 1.0
    travel = x[-1, 0] - x[np.searchsorted(t, 1.0), 0]
    assert 9.0 < travel < 14.0
    assert np.max(np.abs(x[after, 1])) < 0.005                    # paper: < 5 mm sideways
    assert np.max(np.abs(x[after, 2] + 10.0)) < 0.1               # height held (z integral)
    release = 7.0
    stopped = first_time(a, (t > release) & (np.linalg.norm(x[:, 3:6], axis=1) < 0.05))
    assert stopped is not None and stopped - release < 3.0        # stopped within 3 s
    # and stays on the spot
    assert np.ptp(x[t > stopped + 1.0, 0]) < 0.05
    assert set(a["sp_mode"][(t > 1.5) & (t < release)]) == {"operator"}
    assert a["sp_mode"][-1] == "hold"          # QS_POS_INT = 1 (default): hover with ∫p


def test_altitude_flavour_does_not_brake():
    sim, a = operator_run(position=False, duration=10.0)
    t, x = a["t"], a["x"]
    assert set(a["sp_mode"][t > 1.5]) == {"operator"}
    assert x[-1, 3] > 1.0                                        # drag slows it, slowly


def test_operator_throttle_climbs_and_centre_holds():
    sim = Sim(airborne())
    st = {}

    def script(s):
        if "mode" not in st:
            stick(s)
            st["mode"] = s.cmd.set_mode(FlightMode.ALTITUDE)
        stick(s, z=1000 if 1.0 <= s.t < 4.0 else 500, r=500 if 5.0 <= s.t < 7.0 else 0)

    sim.run(10.0, script)
    a = sim.arrays()
    t, x = a["t"], a["x"]
    climb = (t > 2.0) & (t < 4.0)
    assert -x[climb, 5].mean() == pytest.approx(DEFAULTS["MPC_Z_VEL_MAX_UP"], abs=0.1)
    z_hold = x[np.searchsorted(t, 5.0), 2]
    assert np.ptp(x[t > 5.0, 2]) < 0.1 and z_hold < -12.5
    # yaw stick at half: (0.5 - dz)/(1 - dz) of MPC_MAN_Y_MAX for 2 s
    q = sim.plant.x[6:10]
    yaw = math.degrees(math.atan2(2 * (q[1] * q[2] + q[0] * q[3]),
                                  q[0] ** 2 + q[1] ** 2 - q[2] ** 2 - q[3] ** 2))
    dz = DEFAULTS["MPC_HOLD_DZ"]
    assert yaw == pytest.approx((0.5 - dz) / (1 - dz) * DEFAULTS["MPC_MAN_Y_MAX"] * 2.0, abs=5.0)


def test_manual_takeoff_and_landing_with_the_throttle():
    sim = Sim()
    st = {}

    def script(s):
        z = 500 if s.t < 2.0 else 1000 if s.t < 5.0 else 500 if s.t < 7.0 else 0
        stick(s, z=z)
        if s.t >= 0.3 and "mode" not in st:
            st["mode"] = s.cmd.set_mode(FlightMode.ALTITUDE)
            st["arm"] = s.cmd.arm()

    sim.run(30.0, script, stop=lambda s: "arm" in st and not s.ap.flight.armed)
    a = sim.arrays()
    t, x = a["t"], a["x"]
    assert st["mode"].ok and st["arm"].ok
    assert np.all(np.abs(x[t < 2.0, 2] + 0.1) < 0.01)            # throttle centre: stays put
    assert x[:, 2].min() < -2.0                                  # climbed with the throttle
    assert not sim.ap.flight.armed and abs(x[-1, 2] + 0.1) < 0.02  # landed, disarmed itself
    assert "Disarmed (landed)" in texts(sim)


def test_manual_control_loss_returns():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    st = {}

    def script(s):
        if s.t < 2.0:
            stick(s, x=100 if s.t > 0.5 else 0)
            if "mode" not in st:
                st["mode"] = s.cmd.set_mode(FlightMode.POSITION)

    sim.run(5.0, script)
    a = sim.arrays()
    t_ret = first_time(a, a["mode"] == "return")
    assert st["mode"].ok
    assert t_ret is not None and t_ret - 2.0 <= DEFAULTS["COM_RC_LOSS_T"] + 1.0
    assert any("manual control lost" in s for s in texts(sim))


def test_operator_mode_needs_manual_control():
    sim = Sim(airborne())
    sim.run(0.3)
    out = sim.cmd.set_mode(FlightMode.POSITION)
    assert out.result is Result.DENIED and "manual control" in out.reason
    assert sim.cmd.mode is FlightMode.HOLD


# --- the paper's automatic mode (§4.3) ----------------------------------------------------
def paper_4_3_mission(home):
    return [MissionItem(0, 2, 178, 1, 1.0, -1), wp(home, 1, 10, 0, 10),
            MissionItem(2, 2, 178, 1, 2.0, -1), wp(home, 3, 30, 0, 20)]


def test_automatic_mode_paper_4_3_profile():
    sim = Sim(airborne())
    reached = []
    sim.cmd.missions.on_reached.append(lambda s: reached.append(s))
    sim.cmd.missions.replace(MissionType.MISSION, paper_4_3_mission(sim.plant.home))
    st = {}

    def script(s):
        if s.t >= 1.0 and "go" not in st:
            st["go"] = s.cmd.start_mission()

    sim.run(28.0, script)
    a = sim.arrays()
    t, x, vr = a["t"], a["x"], a["v_ref"]
    assert st["go"].ok
    leg1 = (x[:, 0] > 3.0) & (x[:, 0] < 8.0)
    leg2 = (x[:, 0] > 16.0) & (x[:, 0] < 27.0)
    assert np.all(np.abs(x[leg1, 3] - 1.0) < 0.05)               # 1 m/s ± 5 %
    assert np.all(np.abs(x[leg2, 3] - 2.0) < 0.1)                # 2 m/s ± 5 %
    assert np.all(np.abs(-x[leg2, 5] - 1.0) < 0.05)              # climbing 1 m/s ± 5 %
    # against the profile wherever its speed has been constant for 1 s (after each
    # transition): within 5 %
    assert settled_speed_error(t, x[:, 3:6], vr).max() < 0.05
    assert x[:, 0].max() - 30.0 < 0.5                            # stop overshoot
    assert np.linalg.norm(x[-1, :3] - [30.0, 0.0, -20.0]) < 0.05
    assert np.max(np.abs(x[:, 1])) < 0.01
    assert reached == [1, 3]
    # working points: on the grid, continuous, the segment's speed and climb
    wp_ = a["wp"][t > 1.0]
    assert wp_[:, 0].max() <= 3.0 and np.abs(wp_[:, 1]).max() <= 1.0
    assert np.max(np.abs(np.diff(wp_, axis=0))) < 0.01
    assert wp_[np.searchsorted(t[t > 1.0], 20.0)] == pytest.approx([2.0, 1.0], abs=0.01)


def test_mission_four_waypoints_through_return():
    sim = Sim()
    home = sim.plant.home
    items = [MissionItem(0, 6, 22, 0, 0, 0, NAN, 0, 0, 5.0), wp(home, 1, 10, 0, 5),
             wp(home, 2, 10, 10, 5), wp(home, 3, 0, 10, 5), wp(home, 4, -5, 5, 7),
             MissionItem(5, 2, 20)]
    reached, current = [], []
    sim.cmd.missions.on_reached.append(reached.append)
    sim.cmd.missions.on_current.append(current.append)
    sim.cmd.missions.replace(MissionType.MISSION, items)
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()
            st["arm"] = s.cmd.arm()

    sim.run(90.0, script, stop=lambda s: "go" in st and not s.ap.flight.armed)
    a = sim.arrays()
    x = a["x"]
    assert st["go"].ok and st["arm"].ok
    assert not sim.ap.flight.armed
    assert np.hypot(x[-1, 0], x[-1, 1]) < 1.0                    # within 1 m of home
    assert reached == [0, 1, 2, 3, 4, 5]
    assert current[-1] == 5 and sorted(set(current)) == [0, 1, 2, 3, 4, 5]
    # corners blended inside the 2 m acceptance radius
    for n, e in ((10, 0), (10, 10), (0, 10)):
        d = np.hypot(x[:, 0] - n, x[:, 1] - e).min()
        assert d < DEFAULTS["NAV_ACC_RAD"]
    assert "Mission finished" in texts(sim)


def test_loiter_turns_helix():
    sim = Sim(airborne())
    home = sim.plant.home
    sim.cmd.missions.replace(MissionType.MISSION,
                             [wp(home, 0, 10, 0, 16, cmd=18, p1=2, p3=5.0)])
    names = []
    st = {}

    def script(s):
        if s.t >= 0.5 and "go" not in st:
            st["go"] = s.cmd.start_mission()
        names.append(s.ap.flight.step.name if s.ap.flight.step else "")

    sim.run(45.0, script)
    a = sim.arrays()
    x = a["x"]
    on = np.array(names) == "mission: loiter turns"
    r = np.hypot(x[on, 0] - 10.0, x[on, 1])
    assert np.max(np.abs(r - 5.0)) < 0.5
    assert x[on][0, 2] == pytest.approx(-10.0, abs=0.05)
    assert x[on][-1, 2] == pytest.approx(-16.0, abs=0.1)         # a helix up to 16 m
    # two turns: the bearing from the centre advances by 4π, clockwise
    bearing = np.unwrap(np.arctan2(x[on, 1], x[on, 0] - 10.0))
    assert bearing[-1] - bearing[0] == pytest.approx(4 * math.pi, abs=0.1)


def test_do_jump_repeats_and_waypoint_hold_time():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    home = sim.plant.home
    items = [wp(home, 0, 3, 0, 5, p1=1.0), wp(home, 1, 0, 0, 5, p1=1.0),
             MissionItem(2, 2, 177, 0, 1)]                      # jump to 0, once
    reached = []
    sim.cmd.missions.on_reached.append(reached.append)
    sim.cmd.missions.replace(MissionType.MISSION, items)
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()

    sim.run(40.0, script, stop=lambda s: sim.cmd.runner.finished)
    assert reached == [0, 1, 0, 1]
    assert sim.cmd.runner.finished


def test_pause_and_resume_mission():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    home = sim.plant.home
    sim.cmd.missions.replace(MissionType.MISSION, [wp(home, 0, 20, 0, 5)])
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()
        if s.t >= 6.0 and "pause" not in st:
            st["pause"] = s.cmd.pause_mission()
            st["x_pause"] = s.plant.x[0]
        if s.t >= 10.0 and "resume" not in st:
            st["x_held"] = s.plant.x[0]
            st["resume"] = s.cmd.set_mode(FlightMode.MISSION)

    sim.run(30.0, script)
    a = sim.arrays()
    assert st["pause"].ok and st["resume"].ok
    assert st["x_held"] - st["x_pause"] < 2.5                    # braked, held
    assert np.linalg.norm(a["x"][-1, :3] - [20.0, 0.0, -5.0]) < 0.05


# --- guided / offboard ------------------------------------------------------------------------
def test_offboard_position_target_and_loss_to_hold():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    st = {}

    def script(s):
        if s.t < 8.0:
            s.cmd.set_position_target(p_ned=[5.0, -3.0, -6.0], yaw=math.radians(90))
            if "off" not in st and s.t > 0.2:
                st["off"] = s.cmd.set_mode(FlightMode.OFFBOARD)

    sim.run(11.0, script)
    a = sim.arrays()
    assert st["off"].ok
    k = np.searchsorted(a["t"], 7.9)
    assert np.linalg.norm(a["x"][k, :3] - [5.0, -3.0, -6.0]) < 0.1
    t_hold = first_time(a, (a["t"] > 8.0) & (a["mode"] == "hold"))
    assert t_hold is not None and t_hold - 8.0 <= DEFAULTS["COM_OF_LOSS_T"] + 1.0
    assert any("offboard" in s for s in texts(sim))


def test_offboard_refused_without_setpoints_and_attitude_target():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.run(0.3)
    assert sim.cmd.set_mode(FlightMode.OFFBOARD).result is Result.DENIED
    st = {}
    c, s_ = math.cos(math.radians(-2.5)), math.sin(math.radians(-2.5))  # pitch −5°: forward

    def script(s):
        s.cmd.set_attitude_target([c, 0.0, s_, 0.0], None, 0.5)
        if "off" not in st:
            st["off"] = s.cmd.set_mode(FlightMode.OFFBOARD)

    sim.run(4.0, script)
    a = sim.arrays()
    assert st["off"].ok
    assert a["x"][-1, 3] > 1.0 and abs(a["x"][-1, 2] + 5.0) < 0.1   # forward, height held
    assert sim.cmd.set_attitude_target([0.7, 0.7, 0, 0], None, 0.5).result is Result.DENIED


def test_reposition_flies_there_and_holds():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    home = sim.plant.home
    lat, lon, _ = global_from_ned([8.0, 4.0, 0.0], home)
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.reposition(lat, lon, home[2] + 7.0, math.radians(45))

    sim.run(16.0, script)
    a = sim.arrays()
    assert st["go"].ok and sim.cmd.mode is FlightMode.HOLD
    assert np.linalg.norm(a["x"][-1, :3] - [8.0, 4.0, -7.0]) < 0.05


# --- failsafes ----------------------------------------------------------------------------------
def test_gcs_loss_failsafe_returns_within_timeout():
    sim = Sim(airborne((3.0, 0.0, -5.0)))
    sim.cmd.set_param_override("COM_DL_LOSS_T", 3.0)

    def script(s):
        if s.t < 2.0:
            s.cmd.gcs_link(seen=True)

    sim.run(7.0, script)
    a = sim.arrays()
    t_ret = first_time(a, a["mode"] == "return")
    assert t_ret is not None and 2.0 + 3.0 - 0.01 < t_ret <= 2.0 + 3.0 + 1.0
    assert sim.cmd.failsafe_action is Action.RETURN


def test_gcs_loss_ignored_on_the_ground_and_before_a_gcs():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.cmd.set_param_override("COM_DL_LOSS_T", 1.0)
    sim.run(3.0)                                               # never seen
    assert sim.cmd.mode is FlightMode.HOLD
    ground = Sim()
    ground.cmd.set_param_override("COM_DL_LOSS_T", 1.0)
    ground.run(3.0, lambda s: s.cmd.gcs_link(True) if s.t < 0.5 else None)
    assert ground.cmd.mode is FlightMode.HOLD and ground.cmd.failsafe_action is Action.NONE


def test_battery_low_returns_and_critical_lands():
    sim = Sim(airborne((5.0, 0.0, -5.0)))

    def script(s):
        s.sim_param("SIM_BAT_SOC", 0.5 if s.t < 1.0 else 0.14 if s.t < 4.0 else 0.06)

    sim.run(6.0, script)
    a = sim.arrays()
    t_ret = first_time(a, a["mode"] == "return")
    t_land = first_time(a, a["mode"] == "land")
    # the charge is set before the frame at 1 s (4 s); the plant reports it at 10 Hz
    assert 1.0 <= t_ret <= 1.1 + FRAME_S and 4.0 <= t_land <= 4.1 + FRAME_S
    assert any("battery low" in s for s in texts(sim))
    assert any("battery critical" in s for s in texts(sim))


def test_geofence_breach_holds():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.cmd.set_param_override("GF_MAX_HOR_DIST", 5.0)
    home = sim.plant.home
    sim.cmd.missions.replace(MissionType.MISSION, [wp(home, 0, 20, 0, 5)])
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()

    sim.run(12.0, script)
    a = sim.arrays()
    x = a["x"]
    t_hold = first_time(a, (a["t"] > 1.0) & (a["mode"] == "hold"))
    assert t_hold is not None
    # the predictive check holds before the boundary (stopping distance ahead): the
    # vehicle stops near it, never 3 m beyond (test_geofence_flight.py has the figures)
    assert np.hypot(x[a["t"] <= t_hold, 0], x[a["t"] <= t_hold, 1]).max() < 5.0
    assert np.hypot(x[:, 0], x[:, 1]).max() < 5.0 + 3.0
    assert any("geofence" in s for s in texts(sim))


def test_polygon_fence_from_the_mission_protocol():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    home = sim.plant.home
    corners = [(-4, -4), (-4, 4), (4, 4), (4, -4)]
    fence = []
    for k, (n, e) in enumerate(corners):
        lat, lon, _ = global_from_ned([n, e, 0], home)
        fence.append(MissionItem(k, 5, 5001, 4, 0, 0, 0, int(round(lat * 1e7)),
                                 int(round(lon * 1e7)), 0.0, mission_type=1))
    sim.cmd.missions.replace(MissionType.FENCE, fence)
    sim.cmd.set_param_override("GF_ACTION", 3)                   # return
    sim.cmd.missions.replace(MissionType.MISSION, [wp(home, 0, 0, 10, 5)])
    st = {}

    def script(s):
        if s.t >= 0.3 and "go" not in st:
            st["go"] = s.cmd.start_mission()

    sim.run(8.0, script)
    a = sim.arrays()
    t_ret = first_time(a, a["mode"] == "return")
    assert t_ret is not None
    assert a["x"][a["t"] <= t_ret, 1].max() < 4.0                # predicted, before the edge
    assert a["x"][:, 1].max() < 4.0 + 3.0


def test_gps_loss_lands_in_place_and_disarms():
    sim = Sim(airborne((2.0, 1.0, -4.0)))

    def script(s):
        s.sim_param("SIM_GPS_NOFIX", s.t >= 1.0)

    sim.run(20.0, script, stop=lambda s: not s.ap.flight.armed)
    a = sim.arrays()
    t_land = first_time(a, a["mode"] == "land")
    assert 1.0 + DEFAULTS["COM_POS_FS_DELAY"] <= t_land <= 1.0 + DEFAULTS["COM_POS_FS_DELAY"] + 1.0
    assert "operator" in set(a["sp_mode"][a["t"] > t_land + 0.1])   # no horizontal feedback
    assert not sim.ap.flight.armed
    assert np.hypot(a["x"][-1, 0] - 2.0, a["x"][-1, 1] - 1.0) < 0.5   # in place
    assert any("GPS lost" in s for s in texts(sim))


# --- pre-arm checks ------------------------------------------------------------------------------
def test_prearm_refusals_each_announced():
    sim = Sim()
    sim.sim_param("SIM_BAT_SOC", 0.1)
    sim.sim_param("SIM_GPS_NOFIX", 1)
    sim.run(1.5)                          # the plant's next HIL_GPS and battery report say so
    sim.cmd.set_param_override("GF_MAX_HOR_DIST", 0.0)
    out = sim.cmd.arm()
    assert out.result is Result.DENIED and out.reason.startswith("Arming denied")
    denied = [t for t in texts(sim) if t.startswith("Arming denied")]
    assert any("battery" in t for t in denied) and any("GPS" in t for t in denied)
    assert not sim.ap.flight.armed
    sim.sim_param("SIM_BAT_SOC", 0.9)
    sim.sim_param("SIM_GPS_NOFIX", 0)
    sim.run(sim.t + 1.5)
    assert sim.cmd.arm().ok


def test_prearm_refuses_outside_fence_and_a_moving_vehicle():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.run(0.1)
    assert sim.cmd.disarm(force=True).ok   # flight termination: falling, rotors turning
    sim.run(0.2)
    out = sim.cmd.arm()
    assert not out.ok
    assert any("moving" in t or "rotors" in t for t in texts(sim))
    ground = Sim()
    ground.run(0.3)
    ground.cmd.set_param_override("GF_MAX_VER_DIST", 0.5)
    assert ground.cmd.arm().ok                # at home: inside
    assert ground.cmd.disarm().ok
    origin = ground.plant.home
    assert ground.cmd.set_home(origin[0], origin[1], origin[2] - 1.0).ok
    assert not ground.cmd.arm().ok            # 1.1 m above a home set below the ground
    assert any("geofence" in t for t in texts(ground))
