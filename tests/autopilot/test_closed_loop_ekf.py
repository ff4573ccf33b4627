"""Closed loop on the simulated sensors (issue 4): the EKF against the plant's truth.

Plant and autopilot in one process (a scenario's :class:`InProcessSession`: the
objects and MAVLink bytes of ``quadsitl up --lockstep``, on simulated time, so
a seed is one flight); the vehicle starts on the
ground (an estimator cannot be converged in mid-air), takes off, flies a 2 m/s
leg and hovers, driven through MAVLink only.  Bounds follow the sensor figures
of docs/model.md §9: GPS white noise 0.3 m and a Gauss-Markov wander of 0.5 m (1σ,
60 s), which no estimator can see, so the true position may sit up to ~1.5 m
(3σ) from the estimate; velocity and attitude are observable and tight.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.scenarios.paper import _home, _ned_to_item, _speed_item
from gcs_tools.scenarios.session import InProcessSession, VehicleSession
from sitl.model.frames import dcm_from_quat


@pytest.fixture(scope="module")
def ekf_flight(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ekf_flight")
    with InProcessSession(run_dir, estimator="ekf", seed=3) as s:
        home = _home(s)
        items = [_ned_to_item(home, 0.0, 0.0, 5.0, command=mavlink.MAV_CMD_NAV_TAKEOFF),
                 _speed_item(2.0), _ned_to_item(home, 30.0, 0.0, 5.0, p2=0.5)]
        s.upload_mission(items)
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        s.set_mode("mission")
        t_start = s.t_s
        reached = None
        while reached is None:
            for m in s.pump(0.05):
                if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == len(items) - 1:
                    reached = s.t_s
            assert s.t_s < t_start + 120, "mission did not finish"
        s.wait_until(reached + 15.0)
    truth, ctl = s.truth(), s.control()
    return truth, ctl, reached


def _estimate_at(ctl, t, name):
    return np.interp(t, ctl["t_s"], ctl[name])


def test_ekf_tracks_truth_in_the_2m_s_leg_and_the_hover(ekf_flight):
    truth, ctl, reached = ekf_flight
    t = truth["t_s"]
    speed = np.hypot(truth["v_n_m_s"], truth["v_e_m_s"])
    leg = speed > 1.9                                   # the 2 m/s leg, after its ramp
    hover = t > reached + 3.0
    assert leg.sum() > 100 and hover.sum() > 100
    v_err = np.sqrt(sum((truth[f"v_{a}_m_s"] - _estimate_at(ctl, t, f"v_{a}_m_s")) ** 2
                        for a in "ned"))
    p_err = np.sqrt(sum((truth[f"p_{a}_m"] - _estimate_at(ctl, t, f"p_{a}_m")) ** 2
                        for a in "ne"))
    z_err = np.abs(truth["p_d_m"] - _estimate_at(ctl, t, "p_d_m"))
    for window, name in ((leg, "2 m/s leg"), (hover, "hover")):
        assert np.max(v_err[window]) < 0.2, f"{name}: velocity error {np.max(v_err[window]):.3f}"
        assert np.max(p_err[window]) < 1.5, f"{name}: position error {np.max(p_err[window]):.2f}"
        assert np.max(z_err[window]) < 1.5, f"{name}: height error {np.max(z_err[window]):.2f}"
    # attitude: the angle between the estimated and the true body frames
    worst = 0.0
    for k in np.flatnonzero(leg | hover)[::25]:
        R_true = dcm_from_quat(truth["q0"][k], truth["q1"][k], truth["q2"][k], truth["q3"][k])
        q = [_estimate_at(ctl, t[k], f"q{i}") for i in range(4)]
        R_est = dcm_from_quat(*(np.array(q) / np.linalg.norm(q)))
        c = (np.trace(R_true.T @ R_est) - 1.0) / 2.0
        worst = max(worst, math.degrees(math.acos(min(1.0, max(-1.0, c)))))
    assert worst < 2.0, f"attitude error {worst:.2f} deg"


def test_ekf_hover_holds_the_spot_and_the_voltages_settle(ekf_flight):
    truth, ctl, reached = ekf_flight
    t = truth["t_s"]
    hover = truth[t > reached + 3.0]
    drift = np.hypot(hover["p_n_m"] - hover["p_n_m"][0], hover["p_e_m"] - hover["p_e_m"][0])
    # the hold follows the estimate, and the estimate the GPS's slow error (Gauss-Markov,
    # sigma 0.5 m, tau 60 s, docs/model.md §9): over the 12 s window it changes by
    # 0.5*sqrt(2*(1 - exp(-12/60))) = 0.30 m per axis (1 sigma); in the plane it exceeds
    # 1.0 m with probability exp(-1.0**2 / (2 * 0.30**2)) = 0.4 %.  (0.5 m, the bound
    # before, is exceeded 25 % of the time by that law; a run measured 0.82 m.)
    assert np.max(drift) < 1.0, f"the hover wandered {np.max(drift):.2f} m"
    assert np.ptp(hover["p_d_m"]) < 0.5
    # the rotor-speed sensor has 1 % noise (3.6 rad/s); the model-based rotor filter keeps
    # it out of the voltages: unfiltered they jittered 0.16 V (3.6 %).  Filtered, what is
    # left is the EKF's own hover noise (GPS, magnetometer): 0.045-0.061 V over seeds 3 and 4
    # and the runs of CI, the command times moving with the wall clock.  The bound separates
    # the two: half the unfiltered spread.  (0.06, the bound before, sat inside the
    # filtered spread and failed a run at 0.0607.)
    for j in range(1, 5):
        u = hover[f"u{j}_V"]
        assert abs(np.mean(u) - 4.46) < 0.1, f"motor {j}: mean {np.mean(u):.3f} V"
        assert np.std(u) < 0.08, f"motor {j}: voltage spread {np.std(u):.4f} V"


# ------------------------------------------------------------------------------------------
# Height on the EKF (issue 19): two minutes on the ground, then a flight with climbs.
#
# The height is the barometer's, referenced to where the vehicle aligned; the GPS altitude
# only corrects its offset, and slowly, because the receiver's own slow error (1 m,
# 60 s Gauss-Markov, docs/model.md §9) is larger than the baro's drift (0.1 Pa/√s,
# 0.0087 m/√s at 488 m).  So the height error is the baro drift since the start plus its
# white noise (1.5 Pa, 0.13 m, filtered): 1σ ≈ 0.0087·√t, 0.10 m at 2 min and 0.14 m at
# the end of this 4.5-min run.  The bounds are the goals: 0.5 m max is 3.5σ of the
# drift at the end, 0.3 m RMS 2σ, 0.2 m on the ground at 2 min 2σ.
# About 270 s of simulated time; in process a CPU core flies it in about half a minute.

GROUND_S = 120.0
HEIGHT_MSGS = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ALTITUDE", "VFR_HUD",
               "HOME_POSITION")


def _recorder(s: VehicleSession, out: list):
    """Every height message the link receives, with the vehicle time it arrived at: also
    those a command's wait for its ACK reads (HOME_POSITION goes out in the turn that
    arms, right beside the ACK)."""
    def listen(m):
        if m.get_type() in HEIGHT_MSGS and m.get_srcSystem() == s.target.system:
            out.append((s.t_s, m))
    s.link.add_listener(listen)


def _fly_until(s: VehicleSession, until_s: float, done=None) -> None:
    while s.t_s < until_s:
        for m in s.pump(0.05):
            if done is not None and done(m):
                return


@pytest.fixture(scope="module")
def ekf_climbs(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ekf_climbs")
    msgs: list = []
    with InProcessSession(run_dir, estimator="ekf", seed=1) as s:
        _recorder(s, msgs)
        _fly_until(s, GROUND_S)
        home = _home(s)
        wp = lambda n, e, up, hold: _ned_to_item(home, n, e, up, p1=hold, p2=0.5)  # noqa: E731
        items = [_ned_to_item(home, 0.0, 0.0, 5.0, command=mavlink.MAV_CMD_NAV_TAKEOFF),
                 _speed_item(2.0), wp(0.0, 0.0, 5.0, 10.0), wp(0.0, 0.0, 8.0, 15.0),
                 wp(15.0, 0.0, 8.0, 5.0), wp(15.0, 0.0, 3.0, 15.0), wp(0.0, 0.0, 5.0, 20.0)]
        s.upload_mission(items)
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        s.set_mode("mission")
        t_start = s.t_s
        _fly_until(s, t_start + 200.0, done=lambda m: m.get_type() == "MISSION_ITEM_REACHED"
                and m.seq == len(items) - 1)
        assert s.t_s < t_start + 200.0, "mission did not finish"
        t_land = s.t_s
        s.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        _fly_until(s, t_land + 30.0)
    return dict(truth=s.truth(), ctl=s.control(), msgs=msgs, t_start=t_start, t_land=t_land)


def _height_errors(f):
    truth, ctl = f["truth"], f["ctl"]
    t = truth["t_s"]
    # the estimate's height is from where the vehicle stood at the start, its CoM on the gear
    h_true = -(truth["p_d_m"] - truth["p_d_m"][0])
    h_est = -_estimate_at(ctl, t, "p_d_m")
    return t, h_est - h_true, h_true


def test_ekf_height_in_a_climbing_flight(ekf_climbs):
    t, err, h_true = _height_errors(ekf_climbs)
    air = (t > ekf_climbs["t_start"]) & (t < ekf_climbs["t_land"]) & (h_true > 0.5)
    assert air.sum() * 0.02 > 60.0                    # a minute and more in the air
    assert h_true[air].max() > 7.5 and h_true[air].min() < 3.5      # it did climb and descend
    truth, ctl = ekf_climbs["truth"], ekf_climbs["ctl"]
    horiz = np.hypot(truth["p_n_m"] - _estimate_at(ctl, t, "p_n_m"),
                     truth["p_e_m"] - _estimate_at(ctl, t, "p_e_m"))
    rms, worst = float(np.sqrt(np.mean(err[air] ** 2))), float(np.max(np.abs(err[air])))
    figures = (f"height error {rms:.3f} m RMS, {worst:.3f} m max; horizontal "
               f"{float(np.sqrt(np.mean(horiz[air] ** 2))):.3f} m RMS")
    assert rms <= 0.3, figures
    assert worst <= 0.5, figures


def test_ekf_height_on_the_ground_after_two_minutes(ekf_climbs):
    t, err, _ = _height_errors(ekf_climbs)
    k = np.searchsorted(t, GROUND_S - 0.5)
    assert abs(err[k]) <= 0.2
    # and what the vehicle tells a ground station (MAVSDK's relative altitude)
    rel = [m.relative_alt * 1e-3 for ts, m in ekf_climbs["msgs"]
           if m.get_type() == "GLOBAL_POSITION_INT" and GROUND_S - 5.0 < ts < GROUND_S]
    assert rel and max(abs(r) for r in rel) <= 0.2, rel


def test_every_reported_altitude_agrees_with_the_estimate(ekf_climbs):
    """LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD, HOME_POSITION: one height.

    Home is where the vehicle stood when it armed (PX4's rule); the NED origin, where the
    estimator started, does not move.  Every message is turned into a height in the
    origin's frame with the HOME_POSITION heard last before it (sent at once when home
    moves) and compared with the estimate logged at its own time stamp: 0.02 m covers one
    4 ms frame at the 2 m/s climb rate (8 mm) and the mm rounding; VFR_HUD has no time
    stamp, so it is compared only where the estimate moves by less than 0.1 m/s over the
    0.25 s between messages (plus the same 0.02 m).
    """
    f = ekf_climbs
    ctl, msgs = f["ctl"], f["msgs"]
    homes = [(ts, m) for ts, m in msgs if m.get_type() == "HOME_POSITION"]
    assert homes
    # the origin (home's altitude plus its depth in the local frame) stays put
    origin_alt = homes[0][1].altitude * 1e-3 + homes[0][1].z
    off = [(round(ts, 2), m.altitude, round(m.z, 4)) for ts, m in homes
           if abs(m.altitude * 1e-3 + m.z - origin_alt) >= 2e-3]
    assert not off, (origin_alt, off[:5])
    # home follows the vehicle only while it is disarmed on the ground (PX4: when the
    # estimate has moved on by more than 1 m, 0.5 m vertically: the EKF's horizontal
    # estimate wanders with the GPS on the ground) and moves to where the vehicle stands
    # at arming; in the air it stays put
    t_arm, t_land = f["t_start"], f["t_land"]
    flying = [m for ts, m in homes if t_arm + 0.1 < ts < t_land]
    assert flying, "no HOME_POSITION in flight"
    assert len({(m.latitude, m.longitude, m.altitude) for m in flying}) == 1
    after = flying
    # the estimate at the arming itself: the control log's first armed row (t_start is when
    # the ground script had also set Mission mode, later by a wall-clock round trip; on a
    # busy machine the takeoff had begun and moved the estimate 2 cm by then)
    t_armed = float(ctl["t_s"][np.flatnonzero(ctl["armed"] > 0.5)[0]])
    z_arm = float(_estimate_at(ctl, np.array([t_armed]), "p_d_m")[0])
    assert abs(after[-1].z - z_arm) <= 0.02, (after[-1].z, z_arm)
    seen = set()
    checks = []                           # (kind, received at, height in the origin frame, its time)
    vfr = []                              # (index of the next stamped message, height)
    home = None
    for ts, m in msgs:
        kind = m.get_type()
        if kind == "HOME_POSITION":
            home = m
            continue
        if home is None:
            continue
        home_alt, home_z = home.altitude * 1e-3, home.z
        if kind == "LOCAL_POSITION_NED":
            checks.append((kind, ts, -m.z, m.time_boot_ms * 1e-3))
        elif kind == "GLOBAL_POSITION_INT":
            h = m.relative_alt * 1e-3
            assert abs((m.alt * 1e-3 - home_alt) - h) <= 2e-3
            checks.append((kind, ts, h - home_z, m.time_boot_ms * 1e-3))
        elif kind == "ALTITUDE":
            h = m.altitude_relative
            assert abs(m.altitude_local + home_z - h) < 2e-3
            assert abs((m.altitude_amsl - home_alt) - h) < 2e-3
            checks.append((kind, ts, h - home_z, m.time_usec * 1e-6))
        elif kind == "VFR_HUD":
            vfr.append((len(checks), m.alt - origin_alt))
    tm = np.array([c[3] for c in checks])
    # VFR_HUD has no time stamp: it was sent between the stamped messages received just
    # before and just after it, so its height must lie within what the estimate read
    # over that interval (± 0.02 m as above)
    t_log = ctl["t_s"]
    h_log = -np.asarray(ctl["p_d_m"])
    for i, h in vfr:
        if i == 0 or i >= len(checks) or tm[i] - tm[i - 1] > 1.0:
            continue
        w = (t_log >= tm[i - 1] - 0.004) & (t_log <= tm[i] + 0.004)
        assert h_log[w].min() - 0.02 <= h <= h_log[w].max() + 0.02, (tm[i - 1], tm[i], h)
        seen.add("VFR_HUD")
    h_est = -_estimate_at(ctl, tm, "p_d_m")
    for (kind, ts, h, _), he in zip(checks, h_est):
        assert abs(h - he) <= 0.02, (kind, ts, h, he)
        seen.add(kind)
    assert seen == {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ALTITUDE", "VFR_HUD"}

