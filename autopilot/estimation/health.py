"""The estimator's health: rejected inputs, innovation gates, test ratios, and the report.

:func:`assess` is honest by construction: ``attitude_ok`` needs the alignment and
small tilt and heading covariances; ``position_ok`` needs a home, a GPS fix fused
within ``gps_timeout_s`` and a small position covariance; ``converged`` additionally
needs the gyro-bias covariance down and every innovation test ratio, seen for at
least ``converged_min_history_s`` and averaged (a running mean, then low-passed over
``test_ratio_filter_tau_s``), below ``converged_test_ratio``.  The gyro bias starts
from the mean gyro of the static alignment window when that window was still (1σ =
noise density / √T), so the bias covariance is down at once on a vehicle at rest; it
is not waited for.  ``reasons`` lists, in words short enough for a STATUSTEXT, every
check that fails.  A non-finite or out-of-range input is dropped and counted in
``rejected_inputs``; it never reaches the state.
"""

from __future__ import annotations

import math

from .params import EstimatorParams
from .records import EstimatorHealth

RATIO_KEYS = ("accel", "mag", "gps_tilt", "gps_pos_ne", "gps_pos_d", "gps_vel_ne", "gps_vel_d",
              "baro")


class HealthMonitor:
    """Counters and test ratios, written by every part of the estimator.

    ``rejected``: inputs dropped at the wire (key → count); ``gated``: innovation-gate
    rejections, forced fusions and resets; ``ratio``: the latest test ratio
    y²/(gate² s) per measurement; ``ratio_filtered``: its average (1 before any);
    ``ratio_first_t``: when each measurement was first seen.
    """

    __slots__ = ("_tau_s", "ratio", "ratio_filtered", "_ratio_t", "ratio_first_t", "rejected",
                 "gated")

    def __init__(self, params: EstimatorParams) -> None:
        self._tau_s = params.test_ratio_filter_tau_s
        self.ratio = {k: 0.0 for k in RATIO_KEYS}
        self.ratio_filtered = {k: 1.0 for k in RATIO_KEYS}
        self._ratio_t: dict[str, float | None] = {k: None for k in RATIO_KEYS}
        self.ratio_first_t: dict[str, float] = {}
        self.rejected: dict[str, int] = {}
        self.gated: dict[str, int] = {}

    def count(self, key: str) -> None:
        """One input dropped at the wire (malformed, non-finite, out of range, stale)."""
        self.rejected[key] = self.rejected.get(key, 0) + 1

    def gate_count(self, key: str) -> None:
        """One measurement rejected by its gate, forced through, or a reset made."""
        self.gated[key] = self.gated.get(key, 0) + 1

    def note_ratio(self, key: str, ratio: float, t: float) -> None:
        """The test ratio of one fusion of measurement ``key`` at ``t`` (s)."""
        self.ratio[key] = ratio
        t0 = self._ratio_t[key]
        self._ratio_t[key] = t
        rf = self.ratio_filtered
        if t0 is None:
            self.ratio_first_t[key] = t
            return
        # a running mean until the history is one time constant long, then the
        # low-pass: the filtered ratio is an average of what was seen, not a fixed wait
        # from its start value
        dt = max(t - t0, 0.0)
        span = t - self.ratio_first_t[key]
        tau = self._tau_s
        a = min(1.0, dt / min(tau, span)) if span > 0.0 else 1.0
        rf[key] += a * (min(ratio, 10.0) - rf[key])


def fix_reason(p: EstimatorParams, gps_fix: tuple[int, int] | None) -> str | None:
    """Why the latest fix (fix_type, satellites) is not used, or None."""
    if gps_fix is None:
        return None
    fix, sats = gps_fix
    if fix < p.gps_min_fix_type:
        return f"EKF: GPS fix type {fix} < {p.gps_min_fix_type}"
    if sats < p.gps_min_satellites:
        return f"EKF: GPS {sats} satellites < {p.gps_min_satellites}"
    return None


def assess(p: EstimatorParams, t: float | None, aligned: bool, att, nav, mon: HealthMonitor,
           t_gps_rx: float | None, gps_fix: tuple[int, int] | None) -> EstimatorHealth:
    """The health report at ``t`` (s) of the attitude filter ``att``, the navigation filter
    ``nav`` and the monitor; ``t_gps_rx`` is the arrival of the latest good fix and
    ``gps_fix`` the (fix_type, satellites) of the latest fix."""
    Pa = att.P
    Ph = nav.Ph
    Pv = nav.Pv
    h_init = nav.h_init
    heading_known = att.heading_known
    tilt_sig = math.sqrt(max(Pa[0][0] + Pa[1][1], 0.0)) if aligned else math.inf
    head_sig = math.sqrt(max(Pa[2][2], 0.0)) if aligned and heading_known else math.inf
    bias_sig = math.sqrt(max(Pa[3][3], Pa[4][4], Pa[5][5], 0.0)) if aligned else math.inf
    pos_ne = math.sqrt(max(Ph[0][0], 0.0)) if h_init else math.inf
    pos_d = math.sqrt(max(Pv[0][0], 0.0)) if aligned else math.inf
    vel_sig = math.sqrt(max(Ph[1][1], Pv[1][1], 0.0)) if aligned else math.inf
    t_fused, t_vel_fused = nav.t_gps_fused, nav.t_gps_vel_fused
    gps_age = None if (t_gps_rx is None or t is None) else t - t_gps_rx
    fused_age = None if (t_fused is None or t is None) else t - t_fused
    vel_age = None if (t_vel_fused is None or t is None) else t - t_vel_fused
    gps_ok = gps_age is not None and gps_age < p.gps_timeout_s
    home_set = nav.home is not None
    rf = mon.ratio_filtered
    reasons: list[str] = []

    if not aligned:
        reasons.append("EKF: attitude not aligned (need static IMU+mag)")
    else:
        if tilt_sig > p.attitude_ok_tilt_sigma_rad:
            reasons.append("EKF: tilt uncertain")
        if not heading_known:
            reasons.append("EKF: no magnetometer heading")
        elif head_sig > p.attitude_ok_heading_sigma_rad:
            reasons.append("EKF: heading uncertain")
    attitude_ok = aligned and not reasons
    if attitude_ok and rf["accel"] > 1.0:
        attitude_ok = False
        reasons.append("EKF: accel tilt innovations high")

    if not home_set:
        reasons.append(fix_reason(p, gps_fix) or "EKF: no home (waiting for GPS fix)")
    if t_gps_rx is None:
        if home_set:
            reasons.append(fix_reason(p, gps_fix) or "EKF: no GPS fix")
    elif not gps_ok:
        reasons.append(f"EKF: GPS lost ({gps_age:.1f} s)")
        fr = fix_reason(p, gps_fix)
        if fr:
            reasons.append(fr)
    fused_recent = fused_age is not None and fused_age < p.gps_timeout_s
    if gps_ok and not fused_recent:
        reasons.append("EKF: GPS not fused yet" if t_fused is None
                       else "EKF: GPS rejected (innovation gate)")
    position_ok = (aligned and home_set and h_init and gps_ok and fused_recent
                   and max(pos_ne, pos_d) < p.position_ok_sigma_m)
    if aligned and h_init and max(pos_ne, pos_d) >= p.position_ok_sigma_m:
        reasons.append("EKF: position uncertain")
    dr_ok = vel_age is not None and vel_age < p.velocity_dead_reckoning_s
    velocity_ok = aligned and h_init and dr_ok and vel_sig < p.velocity_ok_sigma_m_s
    if aligned and h_init and vel_sig >= p.velocity_ok_sigma_m_s:
        reasons.append("EKF: velocity uncertain")

    conv_reasons: list[str] = []
    if aligned:
        if tilt_sig > p.converged_tilt_sigma_rad or head_sig > p.converged_heading_sigma_rad:
            conv_reasons.append("EKF: attitude not converged")
        if bias_sig > p.converged_gyro_bias_sigma_rad_s:
            conv_reasons.append("EKF: gyro bias not converged")
        if pos_ne > p.converged_pos_sigma_m or pos_d > p.converged_pos_sigma_m \
                or vel_sig > p.converged_vel_sigma_m_s:
            conv_reasons.append("EKF: position not converged")
        for key, label in (("accel", "accel"), ("mag", "mag"), ("gps_pos_ne", "GPS pos"),
                           ("gps_pos_d", "GPS alt"), ("gps_vel_ne", "GPS vel"),
                           ("baro", "baro")):
            t0 = mon.ratio_first_t.get(key)
            if t0 is None or t is None or t - t0 < p.converged_min_history_s:
                conv_reasons.append(f"EKF: {label} innovations not checked yet")
            elif rf[key] > p.converged_test_ratio:
                conv_reasons.append(f"EKF: {label} innovations high ({rf[key]:.2f})")
    reasons.extend(conv_reasons)
    converged = attitude_ok and position_ok and velocity_ok and not conv_reasons
    still_since = nav.still_since
    return EstimatorHealth(
        aligned=aligned, attitude_ok=attitude_ok, velocity_ok=velocity_ok,
        position_ok=position_ok, gps_ok=gps_ok, home_set=home_set, converged=converged,
        test_ratios=dict(mon.ratio), test_ratios_filtered=dict(rf),
        tilt_sigma_rad=tilt_sig, heading_sigma_rad=head_sig, gyro_bias_sigma_rad_s=bias_sig,
        pos_sigma_ne_m=pos_ne, pos_sigma_d_m=pos_d, vel_sigma_m_s=vel_sig,
        gps_age_s=gps_age, rejected_inputs=dict(mon.rejected),
        innovation_rejections=dict(mon.gated), reasons=reasons,
        at_rest=(still_since is not None and t is not None
                 and t - still_since >= p.at_rest_min_s),
        zero_velocity_fusions=nav.n_zero_vel)
