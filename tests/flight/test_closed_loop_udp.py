"""Closed-loop flights over real UDP in lockstep: the paper's tests and the failsafes.

Each scenario flies the vehicle as users start it (flight_procs.py ``MavlinkFlight``, on
``gcs_tools.testing.SitlVehicle``): plant *and* autopilot as processes (``quadsitl up
--lockstep --estimator truth``), the test a ground station on the API port 14540+i,
driving only through MAVLink (MISSION_*, COMMAND_LONG, MANUAL_CONTROL, PARAM_SET,
HEARTBEAT); figures from the plant's truth log and the autopilot's control log.  Conditions
are the paper's: the full state measured, no wind.

The exception is the §4.3 profile on the EKF: the plant process (``UdpFlight``, on
``gcs_tools.testing.SitlPlant``) and the autopilot object over the real HIL link, the test
calling the Commander each frame as the MAVLink face would.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from autopilot.flight_params import DEFAULTS
from autopilot.geo import global_from_ned
from autopilot.vehicle_api import MissionItem, MissionType
from flight_procs import MavlinkFlight, UdpFlight

NAN = float("nan")
HOME = (50.2885, 18.6773, 0.0)          # the plant's default home (sitl.plant.DEFAULT_HOME)
AIRBORNE_10M = {"position_ned_m": [0.0, 0.0, -10.0], "airborne": True}
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
LQR_OPERATOR = 1                                     # control.npy's operator-mode code


def wp(seq, n, e, alt, cmd=16, p1=0.0, p2=0.0, p3=0.0, p4=NAN, home=HOME):
    lat, lon, _ = global_from_ned([n, e, 0.0], home)
    return MissionItem(seq, 6, cmd, p1, p2, p3, p4, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), alt)


def paper_4_3_items():
    return [MissionItem(0, 2, 178, 1, 1.0, -1), wp(1, 10, 0, 10),
            MissionItem(2, 2, 178, 1, 2.0, -1), wp(3, 30, 0, 20)]


def square_items():
    return [MissionItem(0, 6, 22, 0, 0, 0, NAN, 0, 0, 5.0), wp(1, 10, 0, 5), wp(2, 10, 10, 5),
            wp(3, 0, 10, 5), wp(4, -5, 5, 7), MissionItem(5, 2, 20)]


def helix_items():
    return [wp(0, 10, 0, 16, cmd=18, p1=2, p3=5.0)]


def first_time(t, cond):
    k = np.flatnonzero(cond)
    return t[k[0]] if len(k) else None


def return_started(ctl, t0: float):
    """When the control log's reference first moves after ``t0``: a Return from a hold
    begins with its climb to RTL_RETURN_ALT (the LQR mode does not tell it: with the
    position integral, the users' default, the climb flies in the hold design too)."""
    v_ref = np.stack([ctl[f"v_ref_{a}_m_s"] for a in "ned"], axis=1)
    return first_time(ctl["t_s"], (ctl["t_s"] > t0) & (np.linalg.norm(v_ref, axis=1) > 0.01))


def truth_arrays(log):
    p = np.stack([log["p_n_m"], log["p_e_m"], log["p_d_m"]], axis=1)
    v = np.stack([log["v_n_m_s"], log["v_e_m_s"], log["v_d_m_s"]], axis=1)
    return log["t_s"], p, v


# --- the paper's §4.2 operator test ---------------------------------------------------------
def check_operator_4_2(t, p, v, release_s=7.0):
    """The §4.2 figures: travel, sideways drift, height error, time to stop."""
    after = t >= 1.0
    k1 = np.searchsorted(t, 1.0)
    travel = p[-1, 0] - p[k1, 0]
    drift = np.max(np.abs(p[after, 1] - p[k1, 1]))
    dz = np.max(np.abs(p[after, 2] - p[k1, 2]))
    speed = np.linalg.norm(v, axis=1)
    stopped = first_time(t, (t > release_s) & (speed < 0.05))
    assert 9.0 < travel < 14.0, travel
    assert drift < 0.005, f"sideways drift {drift * 1e3:.2f} mm"     # paper: < 5 mm
    assert dz < 0.1, f"height error {dz:.3f} m"                      # with the z integral
    assert stopped is not None and stopped - release_s < 3.0         # stated bound: 3 s
    assert np.ptp(p[t > stopped + 1.0, 0]) < 0.05                    # and stays there
    print(f"\n§4.2: travel {travel:.2f} m, sideways {drift * 1e3:.2f} mm, height "
          f"{dz * 1e3:.1f} mm, stopped {stopped - release_s:.2f} s after release, drift after "
          f"{np.ptp(p[t > stopped + 1.0, 0]) * 1e3:.1f} mm")
    return travel, drift, dz, stopped - release_s


def test_operator_mode_paper_4_2(tmp_path):
    # paced at 2x real time: the sticks are sent on the wall clock
    with MavlinkFlight(tmp_path, 31, initial_state=AIRBORNE_10M, speed=2.0) as m:
        # the vehicle holds from its start: the test's clock starts when it connects
        t0 = m.sim_s
        m.wait_sim(t0 + 1.0, each=lambda: m.manual(0, 0, 500, 0))
        m.manual(0, 0, 500, 0)
        assert m.set_mode("position") == ACCEPTED
        m.wait_sim(t0 + 7.0, each=lambda: m.manual(143, 0, 500, 0))   # 143/1000·35° = 5°
        release = m.sim_s
        m.wait_sim(t0 + 14.0, each=lambda: m.manual(0, 0, 500, 0))
    t, p, v = truth_arrays(m.truth())
    k = (t >= t0) & (t <= t0 + 14.0)
    check_operator_4_2(t[k] - t0, p[k], v[k], release_s=release - t0)


# --- the paper's §4.3 automatic test ----------------------------------------------------------
def check_profile_4_3(t, p, v):
    """Speeds in the cruise parts after each transition within 5 %; the stop overshoot."""
    leg1 = (p[:, 0] > 3.0) & (p[:, 0] < 8.0)
    leg2 = (p[:, 0] > 16.0) & (p[:, 0] < 27.0)
    e1 = np.max(np.abs(v[leg1, 0] - 1.0)) / 1.0
    e2 = np.max(np.abs(v[leg2, 0] - 2.0)) / 2.0
    ez = np.max(np.abs(-v[leg2, 2] - 1.0)) / 1.0
    overshoot = p[:, 0].max() - 30.0
    assert e1 < 0.05 and e2 < 0.05 and ez < 0.05, (e1, e2, ez)
    assert overshoot < 0.5
    assert np.linalg.norm(p[-1] - [30.0, 0.0, -20.0]) < 0.1
    print(f"\n§4.3: 1 m/s leg {e1:.2%}, 2 m/s leg {e2:.2%}, climb {ez:.2%}, overshoot "
          f"{overshoot * 100:.1f} cm, end {np.linalg.norm(p[-1] - [30.0, 0.0, -20.0]) * 100:.1f} cm")
    return e1, e2, ez, overshoot


def test_automatic_mode_paper_4_3(tmp_path):
    with MavlinkFlight(tmp_path, 32, initial_state=AIRBORNE_10M) as m:
        m.wait("HOME_POSITION", 60)                    # global items need home
        assert m.upload_mission(paper_4_3_items()) == mavlink.MAV_MISSION_ACCEPTED
        m.run_for(1.0)
        assert m.set_mode("mission") == ACCEPTED
        m.run_for(28.0)
        m.wait("MISSION_ITEM_REACHED", 10.0, lambda r: r.seq == 3)
    assert m.reached == [1, 3]
    check_profile_4_3(*truth_arrays(m.truth()))


def test_automatic_mode_paper_4_3_with_the_estimator(tmp_path):
    """The same profile flown on the EKF with the default sensor noise, from the ground
    (the estimate must converge before arming).  Stated tolerances: speed within 10 % of
    the profile in the cruise parts (true velocity); the stop point (in the autopilot's
    frame) not overshot by the estimate by more than 0.5 m, and held within 0.2 m; the
    true end point within 2 m of the waypoint (the GPS's wandering error, σ 0.5 m
    horizontal and 1 m vertical with a 60 s correlation time, is not observable)."""
    f = UdpFlight(tmp_path, estimator="ekf")
    items = [MissionItem(0, 6, 22, 0, 0, 0, NAN, 0, 0, 10.0)] + [
        MissionItem(it.seq + 1, it.frame, it.command, it.param1, it.param2, it.param3,
                    it.param4, it.x, it.y, it.z) for it in paper_4_3_items()]
    f.cmd.missions.replace(MissionType.MISSION, items)
    st = {}

    def script(ap):
        if "arm" not in st and ap.source.ready() and ap.home() is not None:
            st["go"] = ap.commander.start_mission()
            st["arm"] = ap.commander.arm()

    def settled(ap):            # 5 s of hold after the mission
        if ap.commander.runner.finished and "done" not in st:
            st["done"] = ap.state.t_s
        return "done" in st and ap.state.t_s > st["done"] + 5.0

    a = f.run(80.0, script, stop=settled)
    assert st["go"].ok and st["arm"].ok
    assert f.cmd.runner.finished
    est, x = a["est"], a["x"]
    # the stop point as the autopilot sees it: the waypoint in its NED frame, whose origin
    # (the estimator's home) carries the first GPS fix's error
    stop = a["ref"][-1]
    leg1 = (est[:, 0] > 3.0) & (est[:, 0] < 8.0)
    leg2 = (est[:, 0] > 16.0) & (est[:, 0] < 27.0)
    e1 = np.max(np.abs(x[leg1, 3] - 1.0))
    e2 = np.max(np.abs(x[leg2, 3] - 2.0)) / 2.0
    ez = np.max(np.abs(-x[leg2, 5] - 1.0))
    overshoot = est[:, 0].max() - stop[0]
    assert e1 < 0.1 and e2 < 0.1 and ez < 0.1, (e1, e2, ez)
    assert overshoot < 0.5
    print(f"\n§4.3 EKF: 1 m/s leg {e1:.2%}, 2 m/s leg {e2:.2%}, climb {ez:.2%}, overshoot "
          f"{overshoot * 100:.1f} cm (estimate), held {np.linalg.norm(est[-1, :3] - stop) * 100:.1f}"
          f" cm, true end {np.linalg.norm(x[-1, :3] - [30.0, 0.0, -20.0]):.2f} m off")
    assert np.linalg.norm(stop - [30.0, 0.0, -20.0]) < 1.5
    assert np.linalg.norm(est[-1, :3] - stop) < 0.2
    assert np.linalg.norm(x[-1, :3] - [30.0, 0.0, -20.0]) < 2.0


# --- a mission from the ground through Return -------------------------------------------------
def test_four_waypoint_mission_return_lands_home_and_disarms(tmp_path):
    with MavlinkFlight(tmp_path, 33) as m:
        m.wait("HOME_POSITION", 60)
        assert m.upload_mission(square_items()) == mavlink.MAV_MISSION_ACCEPTED
        m.run_for(1.0)
        assert m.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert m.command(mavlink.MAV_CMD_MISSION_START, 0, 0) == ACCEPTED
        t_go = m.sim_s
        m.wait("HEARTBEAT", 200, lambda h: h.get_srcComponent() == 1 and
               h.rx_sim_s > t_go + 10 and
               not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    t, p, v = truth_arrays(m.truth())
    assert m.reached == [0, 1, 2, 3, 4, 5]
    armed = m.control()["armed"]
    assert armed.max() == 1.0 and armed[-1] == 0.0                # disarmed by itself
    assert np.hypot(p[-1, 0], p[-1, 1]) < 1.0                      # within 1 m of home
    assert p[:, 2].min() < -4.5                                      # it did fly
    print(f"\nmission: landed {np.hypot(p[-1, 0], p[-1, 1]) * 100:.1f} cm from home")


def check_helix(t, p, turning):
    r = np.hypot(p[turning, 0] - 10.0, p[turning, 1])
    assert np.max(np.abs(r - 5.0)) < 0.5
    assert p[turning][-1, 2] == pytest.approx(-16.0, abs=0.1)
    bearing = np.unwrap(np.arctan2(p[turning, 1], p[turning, 0] - 10.0))
    assert bearing[-1] - bearing[0] == pytest.approx(4 * math.pi, abs=0.15)
    print(f"\nhelix: radius error max {np.max(np.abs(r - 5.0)) * 100:.1f} cm, end height "
          f"{-p[turning][-1, 2]:.2f} m, turns {(bearing[-1] - bearing[0]) / (2 * math.pi):.3f}")
    return np.max(np.abs(r - 5.0))


def test_loiter_turns_helix(tmp_path):
    with MavlinkFlight(tmp_path, 34, initial_state=AIRBORNE_10M) as m:
        m.wait("HOME_POSITION", 60)
        assert m.upload_mission(helix_items()) == mavlink.MAV_MISSION_ACCEPTED
        m.run_for(0.5)
        assert m.set_mode("mission") == ACCEPTED
        m.run_for(43.5)
    t, p, v = truth_arrays(m.truth())
    speed = np.linalg.norm(v, axis=1)
    # the turns: from the stop at the circle's entry point (5, 0) to the end
    t_entry = first_time(t, (np.hypot(p[:, 0] - 5.0, p[:, 1]) < 0.3) & (speed < 0.05))
    check_helix(t, p, t > t_entry)


# --- failsafes, triggered in the plant or on the link ------------------------------------------------
def test_gps_failure_lands_in_place_and_disarms(tmp_path):
    start = {"position_ned_m": [2.0, 1.0, -4.0], "airborne": True}
    delay = DEFAULTS["COM_POS_FS_DELAY"]
    with MavlinkFlight(tmp_path, 35, initial_state=start) as m:
        m.run_for(1.0)
        assert m.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS,
                         mavlink.FAILURE_TYPE_OFF, 0) == ACCEPTED
        t_off = m.sim_s
        m.wait("HEARTBEAT", 120, lambda h: h.get_srcComponent() == 1 and
               h.rx_sim_s > t_off + 2 and
               not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    t_inject = m.plant_event_time("gps failure: off")
    ctl = m.control()
    t_land = first_time(ctl["t_s"], (ctl["t_s"] > t_inject) & (ctl["mode"] == LQR_OPERATOR))
    armed = ctl["armed"]
    p_end = truth_arrays(m.truth())[1][-1]
    assert any("GPS lost" in s for s in m.texts)
    assert t_land is not None and t_land - t_inject <= delay + 1.0   # GPS at 10 Hz, then delay
    print(f"\nGPS loss: land after {t_land - t_inject:.3f} s (timeout {delay:g} s), landed "
          f"{np.hypot(p_end[0] - 2.0, p_end[1] - 1.0) * 100:.1f} cm from the spot")
    assert armed[-1] == 0                                            # landed, disarmed itself
    assert np.hypot(p_end[0] - 2.0, p_end[1] - 1.0) < 0.5             # in place


def test_battery_low_returns(tmp_path):
    start = {"position_ned_m": [5.0, 0.0, -5.0], "airborne": True}
    with MavlinkFlight(tmp_path, 36, initial_state=start) as m:
        m.run_for(1.0)
        # the plant's SIM_BAT_SOC, routed through the autopilot to the plant component
        m.link.mav.param_set_send(1 + m.instance, 25, b"SIM_BAT_SOC", 0.12,
                                  mavlink.MAV_PARAM_TYPE_REAL32)
        m.run_for(3.0)
    t_set = m.plant_event_time("SIM_BAT_SOC")
    ctl = m.control()
    t_ret = return_started(ctl, t_set)
    assert any("battery low" in s for s in m.texts)
    assert t_ret is not None and t_ret - t_set <= 1.0                # BATTERY_STATUS at 10 Hz
    print(f"\nbattery low: return after {t_ret - t_set:.3f} s")


def test_ground_station_heartbeat_loss_returns(tmp_path):
    start = {"position_ned_m": [5.0, 0.0, -5.0], "airborne": True}
    timeout = 3.0
    # Real time at 1x.  Heartbeats leave on the wall clock (5 Hz).  COM_DL_LOSS_T runs
    # on two clocks (autopilot/gcs/heartbeat.py): the face's wall-clock monitor and the
    # commander's on the plant's clock; the loss is declared when either expires.  A
    # busy machine runs the plant slower than 1x, so then the wall clock fires first.
    with MavlinkFlight(tmp_path, 37, initial_state=start, speed=1.0) as m:
        m.link.mav.param_set_send(1 + m.instance, 1, b"COM_DL_LOSS_T", timeout,
                                  mavlink.MAV_PARAM_TYPE_REAL32)
        m.run_for(2.0)
        m.send_heartbeats = False
        t_stop = m.sim_s
        m.wait_sim(t_stop + timeout + 2.0)
    ctl = m.control()
    t_ret = return_started(ctl, t_stop)
    assert any("ground station" in s for s in m.texts)
    # Not before the time-out on one of the clocks.  Sim: the vehicle heard the last
    # heartbeat no earlier than the sim time this GCS knew when it sent it (that view
    # lags, never leads).  Wall: it heard it after it left, and the announcement of the
    # loss arrives after the loss.
    k_hb = max(k for k, s in enumerate(m.heartbeat_sim_s) if s <= t_stop)
    wall_lost = next(w for w, s in zip(m.text_wall, m.texts) if "ground station" in s)
    wall_after = wall_lost - m.heartbeat_wall[k_hb]
    assert (t_ret is not None and t_ret > m.heartbeat_sim_s[k_hb] + timeout
            or wall_after > timeout), (t_ret, m.heartbeat_sim_s[k_hb], wall_after)
    # ... and by the wall time-out at the latest: + the face's slow tick (0.1 s) and
    # this process's lag in reading the announcement (≤ 1 s on a loaded machine)
    assert wall_after <= timeout + 1.0, wall_after
    # (no bound on the plant's clock: paced lockstep catches up after a stall, so
    # simulated time can outrun the wall clock for a while)


def test_arming_refused_with_a_reason(tmp_path):
    with MavlinkFlight(tmp_path, 38) as m:
        m.run_for(0.5)
        m.link.mav.param_set_send(1 + m.instance, 25, b"SIM_BAT_SOC", 0.1,
                                  mavlink.MAV_PARAM_TYPE_REAL32)
        # the pilot sees the charge drop, then tries to arm
        m.wait("BATTERY_STATUS", 10, lambda b: 0 <= b.battery_remaining <= 10)
        assert m.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ACCEPTED
        m.wait("STATUSTEXT", 10, lambda s: "Arming denied" in s.text)
    assert any("Arming denied" in s and "battery" in s for s in m.texts)
