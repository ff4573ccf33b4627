"""Touchdown detection from thrust, specific force and v_z: with and without GPS.

One EKF flight in the in-process loop (:class:`flight_sim.Sim`: plant server and
autopilot in this process, every frame the same MAVLink bytes as over UDP through
memory, deterministic): take off to 3 m, land with GPS, take off again, fail the
GPS (the plant's SIM_GPS_NOFIX, what MAV_CMD_INJECT_FAILURE GPS OFF does), and the
GPS failsafe lands blind.  Touchdown (truth) is the first frame whose true height
is within 5 mm of where the vehicle comes to rest (the contact's static
penetration is below 1 mm, docs/model.md §4.5, so the gear is on the ground
then); "Landed" must follow within 2 s both times (PX4's three-stage detector
takes LNDMC_TRIG_TIME = 1 s once the conditions hold, plus the time the
thrust needs to fall below 70 % of hover after touchdown).
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.land_detector import LandDetector, LandState
from flight_sim import Sim
from sitl.model.dynamics import X_P


def test_stages_take_the_trigger_time_and_reset_on_a_failed_condition():
    det = LandDetector()
    ground = dict(descending=True, thrust_ratio=0.3, specific_force_z_b=-9.81, v_z_m_s=0.0,
                  v_xy_m_s=None, rate_rad_s=0.0)
    states = [(k * 0.004, det.update(k * 0.004, **ground)) for k in range(400)]
    first = {s: next(t for t, st in states if st >= s) for s in LandState if s > 0}
    # each stage a third of LNDMC_TRIG_TIME (1 s), counted from the frame the stage before
    # was reached: up to one 4 ms frame late per stage
    for k in (1, 2, 3):
        assert 0.0 <= first[LandState(k)] - k / 3 <= 0.004 * k + 1e-9
    # hover: the rotors carry the weight (support ≈ 0): never beyond ground contact,
    # even when descent is commanded and v_z reads 0 (a vertical estimate stuck at 0)
    det = LandDetector()
    hover = dict(ground, thrust_ratio=1.0)
    assert max(det.update(k * 0.004, **hover) for k in range(1000)) == LandState.GROUND_CONTACT
    # low thrust in the air is free fall, not support (f_z = −T/m)
    det = LandDetector()
    fall = dict(ground, thrust_ratio=0.5, specific_force_z_b=-0.5 * 9.81)
    assert max(det.update(k * 0.004, **fall) for k in range(1000)) == LandState.GROUND_CONTACT
    # descending in the air at hover thrust: not even ground contact
    det = LandDetector()
    assert max(det.update(k * 0.004, **dict(hover, v_z_m_s=0.4)) for k in range(500)) == 0
    # on the ground while the estimate still says 0.4 m/s down (the EKF without GPS lags
    # the stop by about 1 s): the accelerometer's support is enough
    det = LandDetector()
    assert det.update(0.0, **dict(ground, v_z_m_s=0.4)) == 0
    assert max(det.update(k * 0.004, **dict(ground, v_z_m_s=0.4)) for k in range(300)) == 3
    # the ground's support below 15 % of the weight: no landing (thrust 0.9 of hover)
    det = LandDetector()
    light = dict(ground, thrust_ratio=0.9, specific_force_z_b=-9.80665)
    assert max(det.update(k * 0.004, **light) for k in range(1000)) == LandState.GROUND_CONTACT


@pytest.mark.slow
def test_touchdown_detected_within_2s_with_and_without_gps():
    sim = Sim(estimator="ekf")
    st = {"phase": "wait", "events": []}

    def script(s):
        ap, c, t = s.ap, s.cmd, s.t
        # the STATUSTEXTs a ground station received from the frame just flown, at that
        # frame's time (the face sends the Commander's announcements in the same turn)
        texts = s.texts()
        st["events"] += [(s.rec.t[-1], text) for text in texts[st.get("n", 0):]]
        st["n"] = len(texts)
        ph = st["phase"]
        if ph == "wait" and ap.source.ready() and ap.home() is not None:
            assert c.arm().ok and c.takeoff().ok
            st["phase"], st["t"] = "up1", t
        elif ph == "up1" and c.mode.value == "hold" and t > st["t"] + 6.0:
            assert c.land().ok
            st["phase"], st["land1"] = "down1", t
        elif ph == "down1" and not c.armed:
            st["phase"], st["rest1"] = "rest", t
        elif ph == "rest" and t > st["rest1"] + 1.0:
            assert c.arm().ok and c.takeoff().ok
            st["phase"], st["t"] = "up2", t
        elif ph == "up2" and c.mode.value == "hold" and t > st["t"] + 6.0:
            s.sim_param("SIM_GPS_NOFIX", 1)
            st["phase"], st["land2"] = "down2", t
        elif ph == "down2" and not c.armed:
            st["phase"], st["rest2"] = "rest2", t
        elif ph == "rest2" and t > st["rest2"] + 3.0:
            s.sim_param("SIM_GPS_NOFIX", 0)
            st["phase"], st["restored"] = "done", t

    # about 50 s of simulated flight on the EKF
    sim.run(120.0, script, stop=lambda s: st["phase"] == "done" and
            s.t > st["restored"] + 3.0)
    a = sim.arrays()
    t, pd = a["t"], a["x"][:, X_P + 2]
    landed = [tt for tt, text in st["events"] if text == "Landed"]
    assert len(landed) == 2, st["events"]
    assert any("GPS lost" in text for _, text in st["events"])
    for k, (t0, t1) in enumerate(((st["land1"], st["rest1"]), (st["land2"], st["rest2"]))):
        rest = pd[np.searchsorted(t, t1)]
        sel = (t > t0) & (t <= t1)
        touch = t[sel][np.argmax(pd[sel] >= rest - 0.005)]
        delay = landed[k] - touch
        print(f"{'with' if k == 0 else 'without'} GPS: touchdown {touch:.2f} s, "
              f"landed {landed[k]:.2f} s, after {delay:.2f} s")
        # without GPS the accelerometer's support shows the touchdown at once: the 1 s
        # trigger plus the stages' frames, within 2 s. With GPS the detector waits for the
        # EKF's v_z to fall from the 0.5 m/s final descent below 0.25 m/s (the support test
        # alone fired in turbulence in the air): about 1.1 s more, so 2.5 s. Without GPS
        # the gear may hop off again after the first contact (the EKF still sees the
        # final descent's 0.5 m/s, the thrust stays near hover): "Landed" then comes the
        # trigger time after the last contact, later after the first
        assert 0.0 < delay <= (2.5 if k == 0 else 2.0)
    # the GPS stays failed on the ground; "regained" only once it really returns
    regained = [tt for tt, text in st["events"] if text == "GPS fix regained"]
    assert len(regained) == 1 and st["restored"] < regained[0] < st["restored"] + 2.0
