"""Sensor gaps are noticed and flown safely (issue 18, defect 2).

The vehicle in lockstep (the in-process loop: plant, autopilot and face in one process,
the same MAVLink bytes as over UDP, on simulated time); the test is a ground station on
the API link, and the plant's ``SIM_DROP_FOR`` sends no frames for 0.2, 1 or 3
simulated seconds while the vehicle hovers.  The plant runs on without waiting: the
motors hold the last command for the actuator time-out (0.5 s) and then get zero, so
the vehicle falls for the rest of the gap.  The autopilot sees the step in
``time_usec`` when frames resume; it must say so (STATUSTEXT, SYS_STATUS degraded),
hold, and never reach the ground faster than 1 m/s; 2 s after the frames resume its
estimate is within 0.5 m of the truth (on the EKF: of where its measurements put the
vehicle, see the test).  Each case is flown on the plant's truth and the 1 s one on the
EKF too, whose covariances grow across the gap (autopilot/estimator.py, "Sensor gaps").
The same gaps over real processes in real time: ``tests/sitl/test_realtime_hil.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.scenarios.session import InProcessSession, ScenarioError
from gcs_tools.statustext import StatusTextJoiner
from sitl.plant import DEFAULT_HOME

EARTH_RADIUS_M = 6371000.0      # the plant's sphere (sitl/sensors.py), for its GPS readings

M = mavlink
ACTUATOR_TIMEOUT_S = 0.5          # the plant's default


SETTLE_S = 30.0                   # hover before the gap, simulated seconds
AFTER_S = 8.0                     # flown after the gap ends


def fly_gap(run_dir, seed: int, gap_s: float, height_m: float, estimator: str):
    """Take off to ``height_m``, hover, drop the frames for ``gap_s``, fly on ``AFTER_S``:
    what the ground station saw, with the truth and control logs."""
    seen = {"texts": [], "sys_status": [], "mode": None}
    joiner = StatusTextJoiner()

    def listen(m):
        kind = m.get_type()
        if kind == "STATUSTEXT":
            seen["texts"].extend(text for _, text in joiner.feed(m))
        elif kind == "SYS_STATUS":
            seen["sys_status"].append(m)
        elif kind == "HEARTBEAT" and m.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
            seen["mode"] = mavutil.mode_string_v10(m)

    with InProcessSession(run_dir, estimator=estimator, seed=seed) as s:
        s.link.add_listener(listen)
        s.set_param("MIS_TAKEOFF_ALT", height_m)
        # as on PX4: NAV_TAKEOFF selects Takeoff, arming then climbs to MIS_TAKEOFF_ALT;
        # the EKF needs a while on the ground to be armable
        for command, params in ((M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan,
                                                         math.nan, math.nan)),
                                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))):
            for _ in range(120):
                try:
                    s.command(command, *params)
                    break
                except ScenarioError:
                    s.wait_until(s.t_s + 1.0)
            else:
                raise AssertionError(f"command {command} refused for 120 s: {seen['texts']}")
        # 1 m below: the EKF hovers up to a few dm off its reference height (issue 19 item 4)
        for _ in range(300):
            pos = s.latest.get("GLOBAL_POSITION_INT")
            if pos is not None and pos.relative_alt > (height_m - 1.0) * 1000:
                break
            s.wait_until(s.t_s + 1.0)
        else:
            raise AssertionError(f"not up at {height_m - 1.0} m by t={s.t_s:.0f} s")
        s.wait_until(s.t_s + SETTLE_S)                # settle in hover
        t_drop = s.loop.time_s
        s.set_sim("SIM_DROP_FOR", gap_s)
        s.wait_until(t_drop + gap_s + AFTER_S)
    truth = np.load(run_dir / "truth.npy")
    control = np.load(run_dir / "control.npy")
    return t_drop, truth, control, seen


# The EKF case flies the same gap on the estimator (autopilot/estimator.py, "Sensor gaps"):
# after the gap its covariances have grown by what the gap allows, the first baro and GPS
# re-initialise height, position and velocity, and the GPS tilt window the attitude (the
# gap turned the vehicle 10-25°, which the estimate cannot follow without frames).
CASES = [(0.2, 5.0, "truth", 25), (1.0, 10.0, "truth", 26), (3.0, 60.0, "truth", 27),
         (1.0, 10.0, "ekf", 28)]                  # the last: the plant's sensor seed


@pytest.mark.parametrize("gap_s,height_m,estimator,seed", CASES)
def test_sensor_gap_in_hover_is_caught_and_flown_safely(tmp_path, gap_s, height_m, estimator,
                                                        seed):
    t_drop, truth, control, seen = fly_gap(tmp_path, seed, gap_s, height_m, estimator)
    t = truth["t_s"]
    # where the gap really was: the autopilot's control log has no frame inside it
    tc = control["t_s"]
    steps = np.diff(tc)
    k = int(np.argmax(steps))
    t_stop, t_resume = tc[k], tc[k + 1]
    assert abs((t_resume - t_stop) - gap_s) < 0.01, (t_stop, t_resume)   # frame: 4 ms
    # said and reported
    assert any("Sensor frames missing" in s and "holding" in s for s in seen["texts"]), \
        seen["texts"]
    assert any(not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
               for s in seen["sys_status"]), "no degraded SYS_STATUS"
    assert seen["mode"] == "LOITER", seen["mode"]            # Hold (PX4 identity)
    # never on the ground faster than 1 m/s (truth log, 50 Hz)
    on_ground = truth["f_ground_d_N"] < 0.0
    after = t > t_stop
    assert not np.any(on_ground & after & (np.abs(truth["v_d_m_s"]) > 1.0))
    # the fall and the catch: it really fell (motors at zero after 0.5 s of the gap) ...
    z = truth["p_d_m"]
    fall_m = np.max(z[after]) - z[np.flatnonzero(t <= t_stop)[-1]]
    if gap_s > ACTUATOR_TIMEOUT_S:
        # one truth row (20 ms) of margin at each end of the motors-off window
        off = (t > t_stop + ACTUATOR_TIMEOUT_S + 0.02) & (t < t_resume - 0.02)
        assert np.any(off)
        for j in range(1, 5):
            assert np.all(truth[f"u{j}_cmd_V"][off] == 0.0)
        # it did come down: the truth-estimator hover holds its height to millimetres, the
        # rotors spin down over the first tenths of a second of the cut
        assert fall_m > 0.1
    # ... and ends in hover again: climbing or sinking less than 0.3 m/s in the last 2 s
    end = t > t_resume + 6.0
    assert np.all(np.abs(truth["v_d_m_s"][end]) < 0.3)
    # the estimate 2 s after the frames resumed: within 0.5 m of the truth
    def error_at(t_s):
        kc = np.flatnonzero(tc >= t_s)[0]
        jt = np.flatnonzero(t >= tc[kc])[0]
        return (np.array([control[f"p_{a}_m"][kc] for a in "ned"])
                - np.array([truth[f"p_{a}_m"][jt] for a in "ned"]))

    err = error_at(t_resume + 2.0)
    # truth rows are 20 ms apart: at most 20 ms x the speed then (under 3 m/s) = 6 cm of
    # the 0.5 m is timing
    if estimator == "truth":
        assert np.linalg.norm(err) < 0.5, err
        gps_share = 0.0
    else:
        # The EKF's horizontal estimate carries the GPS's slow error (docs/model.md §9:
        # wander 0.5 m per axis, 60 s correlation; and its origin is the first fix), which
        # no filter can see and no gap causes: in one run it was 1.05 m off the truth
        # before the gap, in another the wander moved 0.26 m in the 4 s around it while the
        # estimate, averaging fixes over ~10 s, lagged it by as much. So horizontally the
        # estimate is held to where the measurements put it: its error less the GPS's own
        # (from the truth log) 2 s after the gap, against the same difference once settled
        # (4-7 s after, the origin's offset). Vertically it is the barometer's, which the
        # gap does not move: within 0.5 m of the truth as it is.
        def gps_error(t0, t1):
            # the GPS reading logged at t was measured gps_delay 0.1 s (5 rows) before
            k = 5
            lat0, lon0 = DEFAULT_HOME[0], DEFAULT_HOME[1]
            n = np.radians(truth["gps_lat_deg"][k:] - lat0) * EARTH_RADIUS_M
            e = (np.radians(truth["gps_lon_deg"][k:] - lon0) * EARTH_RADIUS_M
                 * math.cos(math.radians(lat0)))
            m = (t[k:] >= t0) & (t[k:] <= t1) & np.isfinite(n)
            return np.array([np.mean(n[m] - truth["p_n_m"][:-k][m]),
                             np.mean(e[m] - truth["p_e_m"][:-k][m])])

        # 1 s of fixes (10) around +2 s: the white 0.3 m per axis averages to 0.1 m
        off_2 = err[:2] - gps_error(t_resume + 1.5, t_resume + 2.5)
        settled = np.mean([error_at(t_resume + d)[:2] for d in np.arange(4.0, 7.0, 0.1)],
                          axis=0) - gps_error(t_resume + 4.0, t_resume + 7.0)
        gps_share = np.linalg.norm(off_2 - settled)
        assert gps_share < 0.5, (off_2, settled)
        assert abs(err[2]) < 0.5, err
    print(f"gap {gap_s} s, {estimator}: fell {fall_m:.2f} m, lowest {-np.max(z[after]):.2f} m "
          f"above ground, estimate error {np.linalg.norm(err):.3f} m at +2 s "
          + (f"({gps_share:.3f} m off the GPS's word in the plane)" if estimator == "ekf"
             else ""))
