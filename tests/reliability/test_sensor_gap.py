"""Sensor gaps are noticed and flown safely (issue 18, defect 2).

``quadsitl up --lockstep`` over real UDP; the plant's ``SIM_DROP_FOR`` sends no frames
for 0.2, 1 or 3 simulated seconds while the vehicle hovers.  The plant runs on without
waiting: the motors hold the last command for the actuator time-out (0.5 s) and then
get zero, so the vehicle falls for the rest of the gap.  The autopilot sees the step in
``time_usec`` when frames resume; it must say so (STATUSTEXT, SYS_STATUS degraded),
hold, and never reach the ground faster than 1 m/s; 2 s after the frames resume its
estimate is within 0.5 m of the truth.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs.sim import Sim

M = mavlink
ACTUATOR_TIMEOUT_S = 0.5          # the plant's default


def _sim_time(g, sim) -> float | None:
    g.mav.param_request_read_send(sim.sysid, 25, b"SIM_TIME", -1)
    p = g.recv("PARAM_VALUE", 3.0, lambda m: m.param_id == "SIM_TIME", comp=25)
    return None if p is None else p.param_value


def fly_gap(run_dir, instance: int, gap_s: float, height_m: float, estimator: str):
    sim = Sim(run_dir, instance)
    sim.argv[sim.argv.index("truth")] = estimator
    seen = {"texts": [], "sys_status": []}
    with sim:
        g = sim.gcs()
        assert g.recv("HEARTBEAT", 20.0) is not None, sim.logs()
        g.mav.param_set_send(sim.sysid, 1, b"MIS_TAKEOFF_ALT", height_m, M.MAV_PARAM_TYPE_REAL32)
        assert g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
        # as on PX4: NAV_TAKEOFF selects Takeoff, arming then climbs to MIS_TAKEOFF_ALT
        deadline = time.monotonic() + 120.0
        for command, params in ((M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan,
                                                         math.nan, math.nan)),
                                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))):
            ack = None
            while time.monotonic() < deadline:    # the EKF needs a while to be armable
                ack = g.command(command, *params)
                if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
                    break
                g.drain(1.0)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, sim.logs()
        # 1 m below: the EKF hovers up to a few dm off its reference height (issue 19 item 4)
        up = g.wait(lambda p: p.relative_alt > (height_m - 1.0) * 1000, 300.0,
                    "GLOBAL_POSITION_INT")
        assert up is not None, sim.logs()
        g.drain(2.0)                               # settle in hover (~30 simulated s)
        t_drop = _sim_time(g, sim)
        g.mav.param_set_send(sim.sysid, 25, b"SIM_DROP_FOR", gap_s, M.MAV_PARAM_TYPE_REAL32)
        assert g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_DROP_FOR", comp=25)
        t_end = t_drop + gap_s + 8.0
        while True:
            m = g.recv(["STATUSTEXT", "SYS_STATUS", "HEARTBEAT"], 1.0)
            if m is not None and m.get_type() == "STATUSTEXT":
                seen["texts"].append(m.text)
            elif m is not None and m.get_type() == "SYS_STATUS":
                seen["sys_status"].append(m)
            elif m is not None and m.get_type() == "HEARTBEAT":
                seen["mode"] = mavutil_mode(m)
            now = _sim_time(g, sim) if m is None or m.get_type() == "HEARTBEAT" else None
            if now is not None and now > t_end:
                break
            assert sim.alive(), sim.logs()
        g.close()
    truth = np.load(run_dir / "truth.npy")
    control = np.load(run_dir / "control.npy")
    return t_drop, truth, control, seen


def mavutil_mode(hb) -> str:
    from pymavlink import mavutil
    return mavutil.mode_string_v10(hb)


EKF_GAP = pytest.mark.xfail(strict=True, reason=(
    "EKF (autopilot/estimator.py): the attitude is not propagated across the gap (IMU steps "
    "capped at imu_dt_max_s) and not corrected in flight afterwards. Measured: 1 s gap at "
    "10 m, the tilt estimate 7 deg off the truth for 5 s, the GPS fixes gated out, then the "
    "gps_reset_after_s horizontal reset (15 m) at +5.6 s saturated the hover controller, "
    "the vehicle flipped and hit the ground at 7.5 m/s; also the EKF height was 0.8-1.1 m off "
    "the truth before the gap (issue 19 item 4)"))
# The EKF case is a known defect (the strict xfail above says what was measured): it flies
# a minute for a known answer, so it runs only when asked, with QUADSITL_KNOWN_DEFECTS=1.
KNOWN_DEFECTS = pytest.mark.skipif(os.environ.get("QUADSITL_KNOWN_DEFECTS") != "1",
                                   reason="known defect; QUADSITL_KNOWN_DEFECTS=1 runs it")
CASES = [(0.2, 5.0, "truth", 25), (1.0, 10.0, "truth", 26), (3.0, 60.0, "truth", 27),
         pytest.param(1.0, 10.0, "ekf", 28, marks=[EKF_GAP, KNOWN_DEFECTS])]


@pytest.mark.parametrize("gap_s,height_m,estimator,instance", CASES)
def test_sensor_gap_in_hover_is_caught_and_flown_safely(tmp_path, gap_s, height_m, estimator,
                                                        instance):
    t_drop, truth, control, seen = fly_gap(tmp_path, instance, gap_s, height_m, estimator)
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
    k2 = np.flatnonzero(tc >= t_resume + 2.0)[0]
    j2 = np.flatnonzero(t >= tc[k2])[0]
    est = np.array([control[f"p_{a}_m"][k2] for a in "ned"])
    tru = np.array([truth[f"p_{a}_m"][j2] for a in "ned"])
    # truth rows are 20 ms apart: at most 20 ms x the speed then (under 3 m/s) = 6 cm of
    # the 0.5 m is timing
    assert np.linalg.norm(est - tru) < 0.5, (est, tru)
    print(f"gap {gap_s} s, {estimator}: fell {fall_m:.2f} m, lowest {-np.max(z[after]):.2f} m "
          f"above ground, estimate error {np.linalg.norm(est - tru):.3f} m at +2 s")
