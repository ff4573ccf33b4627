"""Closed loop on the simulated sensors (issue 4): the EKF against the plant's truth.

Plant and autopilot as two processes in lockstep; the vehicle starts on the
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

from gcs_tools.scenarios.paper import _fly_mission, _home, _ned_to_item, _speed_item
from gcs_tools.scenarios.session import Session
from sitl.model.frames import dcm_from_quat


@pytest.fixture(scope="module")
def ekf_flight(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ekf_flight")
    with Session(run_dir, estimator="ekf", seed=3) as s:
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
    assert np.max(drift) < 0.5, f"the hover wandered {np.max(drift):.2f} m"
    assert np.ptp(hover["p_d_m"]) < 0.5
    # the rotor-speed sensor has 1 % noise (3.6 rad/s); the model-based rotor filter keeps
    # it out of the voltages: unfiltered they jittered 0.16 V (3.6 %), filtered 0.035 V
    for j in range(1, 5):
        u = hover[f"u{j}_V"]
        assert abs(np.mean(u) - 4.46) < 0.1 and np.std(u) < 0.06
