"""The estimator across a sensor gap (issue 18): no IMU frames and no GPS for a while.

Synthetic truth and sensors as in test_estimator.py (docs/model.md §9 figures).  The
gap falls in the acceleration ramp of a straight flight, where the attitude pitches and
the velocity changes while nothing is measured; the estimator must propagate honestly
(its covariances grown by what the gap allows), take the first measurements after it
instead of gating them out, and be back on the truth within a couple of GPS periods.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from autopilot.estimator import Estimator
from test_estimator import (attitude_errors, bias_tilt_deg, scenario, truth_in_est_frame,
                            window)

GAP = (13.0, 14.0)          # s: inside the 12-16 s ramp of 2 m/s (0.5 m/s² at its middle)


def run_with_gap(tr, se, gap, announce: bool = True):
    """Feed the estimator as test_estimator.run does, with no IMU frame and no GPS fix
    arriving in ``gap``; ``announce``: tell it of the gap first, as the autopilot does."""
    est = Estimator()
    n = len(tr.t)
    q, p = np.zeros((n, 4)), np.zeros((n, 3))
    health = {}
    gi = 0
    skipped = False
    for k in range(n):
        t = float(tr.t[k])
        if gap[0] <= t < gap[1]:
            skipped = True
            q[k], p[k] = q[k - 1], p[k - 1]      # no frame: the estimate as it stood
            continue
        if skipped and announce:
            est.reset_after_gap(t - gap[0])
        skipped = False
        mag = tuple(se.mag[k]) if k % 5 == 0 else None
        baro = float(se.baro[k]) if k % 5 == 2 else None
        est.update_imu(t, tuple(se.accel[k]), tuple(se.gyro[k]), mag_b=mag, baro_alt_m=baro)
        while gi < len(se.gps) and se.gps[gi][0] <= t + 1e-9:
            t_rx, lat, lon, alt, vel = se.gps[gi]
            gi += 1
            if gap[0] <= t_rx < gap[1]:
                continue
            est.update_gps(t_rx, lat, lon, alt, vel, 3, 10)
        s = est.state()
        q[k], p[k] = s.q_ned_b, s.p_ned
        health[k] = est.health()
    return SimpleNamespace(est=est, q=q, p=p, health=health, home=est.state().home)


def test_across_a_gap_the_estimate_comes_back_on_the_first_measurements():
    tr, se = scenario("straight", 20.0, seed=12)
    r = run_with_gap(tr, se, GAP)
    k0 = int(np.searchsorted(tr.t, GAP[1]))             # the first frame after the gap
    frame = 0.004
    at = lambda dt_s: k0 + int(round(dt_s / frame))     # noqa: E731
    print_figures(tr, r, k0)
    hl = r.est.health()
    # the first measurements were taken, not gated out, and no reset was needed
    for key in ("gps_pos_ne", "gps_vel_ne", "gps_pos_d", "gps_vel_d", "baro", "gps_reset_h",
                "gps_reset_d"):
        assert key not in hl.innovation_rejections, hl.innovation_rejections
    assert hl.rejected_inputs["imu_gap"] == 1
    # reported honestly: right after the gap (once the delayed horizon has crossed it,
    # 0.1 s) neither the attitude nor the position is claimed good; both are again
    h = r.health[at(0.1)]
    assert not h.attitude_ok and not h.position_ok
    assert h.pos_sigma_ne_m > 3.0 and h.tilt_sigma_rad > math.radians(5.0)
    assert r.health[at(2.0)].attitude_ok and r.health[at(0.5)].position_ok
    p_err = np.linalg.norm(r.p - truth_in_est_frame(tr, r), axis=1)
    # from the second fix after the gap: one fix's white noise (0.3 m per horizontal axis,
    # 0.5 m vertical, the baro's 0.12 m holding the height) at most, 3σ in the plane
    m = window(tr, GAP[1] + 0.2, 20.0)
    assert np.max(p_err[m]) < 1.0
    # after ten fixes the filter averages them: within 0.5 m (the straight-flight bound)
    m = window(tr, GAP[1] + 1.0, 20.0)
    assert np.max(p_err[m]) < 0.5
    # the tilt: within 3σ of its own reported uncertainty (plus the tilt an unobservable
    # accelerometer bias explains) once the GPS tilt window has seen it, 1.5 s on, and
    # inside 1° from 3 s on (a converged filter's σ is 0.45° here); before the fix the
    # gravity direction took the ramp's thrust for the vertical and left 3-4.5° held
    err = attitude_errors(tr, r)
    tilt = np.hypot(err[:, 0], err[:, 1])
    m = window(tr, GAP[1] + 1.5, 20.0)
    bias_tilt = bias_tilt_deg(tr, m)
    for k in np.flatnonzero(m)[::25]:
        assert tilt[k] < 3.0 * math.degrees(r.health[k].tilt_sigma_rad) + bias_tilt, tr.t[k]
    assert np.max(tilt[window(tr, GAP[1] + 3.0, 20.0)]) < 1.0
    assert np.max(np.abs(err[window(tr, GAP[1] + 3.0, 20.0), 2])) < 2.0     # heading


def test_a_gap_is_a_gap_whether_announced_or_seen():
    """The autopilot announces the gap (reset_after_gap) before the frame that ends it;
    the estimator sees it anyway in the step of that frame's time (> imu_dt_max_s)."""
    tr, se = scenario("straight", 16.0, seed=13)
    told = run_with_gap(tr, se, GAP, announce=True)
    seen = run_with_gap(tr, se, GAP, announce=False)
    assert np.array_equal(told.q, seen.q) and np.array_equal(told.p, seen.p)


def print_figures(tr, r, k_end):
    err = attitude_errors(tr, r)
    pt = truth_in_est_frame(tr, r)
    for dt in (0.0, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0):
        k = k_end + int(round(dt / 0.004))
        h = r.health[k]
        print(f"+{dt:4.2f} tilt {np.hypot(err[k, 0], err[k, 1]):6.3f} head {err[k, 2]:+6.3f} deg "
              f"p_err {np.round(r.p[k] - pt[k], 3)} pos_ok {h.position_ok} att_ok "
              f"{h.attitude_ok} tilt_sig {math.degrees(h.tilt_sigma_rad):.2f} "
              f"pos_sig {h.pos_sigma_ne_m:.2f} {h.pos_sigma_d_m:.2f}")
    print(r.est.health().innovation_rejections, r.est.health().rejected_inputs)
