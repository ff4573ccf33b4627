"""Navigation filter of the estimator: position and velocity in NED at a delayed horizon.

The accelerometer rotated to NED plus gravity, ``a_rot_ned``, drives
p' = v, v' = a_rot − b, where b is a slowly wandering acceleration error (on N
and E it absorbs the tilt error × g and the accelerometer bias, on D the
accelerometer z bias).  The three axes are independent linear filters; N and E
see identical measurements and noise, so they share one 3×3 covariance.

Height.  The D axis has two more states: the barometer offset ``o``
(baro_alt = −p_d + o), a random walk at the baro's drift rate, and the GPS
altitude's slow error ``g`` (gps_d = p_d + g + white noise), a first-order
Gauss–Markov process (``gps_alt_wander_m``, ``gps_alt_wander_tau_s``).  A
receiver's altitude error is mostly that slow wander (docs/model.md §9: 1 m over
60 s, beside 0.5 m white); fused as white noise it moved the height by the
wander itself (0.5–2.6 m RMS over a 6-min replay, −2.3 m to +1.8 m after landing).
With ``g`` the GPS altitude only corrects the baro offset over times longer than
its correlation time, so the height is the barometer's: its error is the baro
drift since the start (0.0087 m/√s), ≈ 0.1–0.2 m over minutes.  The height is
referenced to where the vehicle aligned (p_d = 0 there, held by the baro); the
first GPS fix only names that point's altitude (home), so the reported height
above home reads 0 on the ground whatever the fix's error.  In that frame g is
the error relative to the home fix, w(t) − w(t₀) − n₀: it starts at the white
variance and its stationary variance is 2σ².  The GPS vertical velocity is
white and is fused as is; it observes the accelerometer z bias.

At rest without aiding (no GPS velocity fused for ``gps_timeout_s``), the
filter fuses v_ned = 0 at 10 Hz, as EKF2's zero-velocity update: the IMU is
still on every frame for ``at_rest_min_s`` (‖gyro − bias‖ and |‖f‖ − g| below
thresholds set by the sensor noise) and either the land detector says landed
(:meth:`Estimator.set_landed`) or the estimated speed is below
``at_rest_speed_max_m_s`` (a constant-velocity cruise is IMU-still too).

Latency (delayed-state approach, as PX4's EKF2 fusion horizon): every IMU frame
is pushed into a ring buffer ``gps_delay_s`` deep; the filter runs at the
delayed horizon t − L on the buffered frames, so a GPS fix measured at
t_s − gps_delay_s is fused at exactly its own time (within one IMU period), and
the baro sample, buffered with its frame, is fused in time order.  A separate
predictor carries p, v to the current time with the newest frames.  Because
the model is linear, a correction δx at the horizon propagates to now as
Φ(τ) δx (τ = t − t_horizon): δp_now = δp + τ δv − τ²/2 δb, δv_now = δv − τ δb.
So the current estimate equals re-running the buffer from the corrected
delayed state, at O(1) cost.

Home is set at the first good GPS fix (fix_type ≥ ``gps_min_fix_type``,
satellites ≥ ``gps_min_satellites``) or by :meth:`Estimator.set_home`; positions
are NED relative to home, dN = Δlat·π/180·R, dE = Δlon·π/180·R·cos(lat_home),
R = 6371 km (as the plant); vertically the GPS reads dD = −(alt − alt_home) + g.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Sequence

from ..geo import EARTH_RADIUS_M
from .attitude_filter import AttitudeFilter
from .health import HealthMonitor
from .params import EstimatorParams
from .records import GpsFix, ImuFrame, TiltWindow

_DEG = math.pi / 180.0


def kf_scalar(P: list[list[float]], h: Sequence[float], y: float, r: float, gate: float,
               force: bool = False):
    """Scalar Kalman update of the small symmetric covariance P (in place).

    Returns (K, test_ratio, accepted).  When the test ratio y²/(gate² s) exceeds
    1 the update is skipped unless ``force``.
    """
    n = len(P)
    Ph = [sum(P[i][k] * h[k] for k in range(n) if h[k] != 0.0) for i in range(n)]
    s = r + sum(h[i] * Ph[i] for i in range(n) if h[i] != 0.0)
    if not s > 0.0:
        return None, math.inf, False
    ratio = y * y / (gate * gate * s)
    if ratio > 1.0 and not force:
        return None, ratio, False
    K = [v / s for v in Ph]
    for i in range(n):
        Ki = K[i]
        row = P[i]
        for j in range(i, n):
            row[j] -= Ki * Ph[j]
    for i in range(n):
        for j in range(i + 1, n):
            P[j][i] = P[i][j]
    return K, ratio, True


class NavFilter:
    """Delayed (horizon) and now states per axis [p, v, b], the D axis with o and g.

    ``xd``/``xn``: the states at the horizon and now, ``[[p, v, b]_N, [p, v, b]_E,
    [p, v, b, o, g]_D]`` (m, m/s, m/s², m, m); ``Ph`` the 3×3 covariance N and E share,
    ``Pv`` the 5×5 of D; ``buf`` the buffered frames (:class:`ImuFrame`) not yet at the
    horizon, ``gps_pending`` the queued fixes (:class:`GpsFix`); ``home`` (lat_deg,
    lon_deg, alt_m, cos lat) or None; ``a_rot`` the latest R f + g e3 (m/s²) and ``a_kin_lp`` the
    low-passed a_rot − b (the manoeuvre indicator); ``still_since`` since when the IMU
    was still on every frame (None: it is not); ``landed`` the land detector's word;
    ``t_now`` the latest IMU frame (s).
    """

    __slots__ = ("_prm", "_mon", "_att", "_q_accel", "_q_bias_ne", "_q_bias_d", "_q_baro",
                 "_q_gps_alt", "_inv_tau_gps_alt", "home", "xd", "xn", "Ph", "Pv", "h_init",
                 "d_gps_init", "baro_init", "buf", "gps_pending", "t_gps_fused",
                 "t_gps_vel_fused", "window", "a_rot", "a_kin_lp", "still_since",
                 "t_zero_vel", "n_zero_vel", "landed", "t_now", "gps_h_rejected_since",
                 "gps_d_rejected_since")

    def __init__(self, params: EstimatorParams, monitor: HealthMonitor, att: AttitudeFilter,
                 home: tuple[float, float, float, float] | None) -> None:
        self._prm = params
        self._mon = monitor
        self._att = att              # the GPS tilt window feeds the attitude filter
        # process noise densities (per second), and 1/τ of the GPS altitude error g
        self._q_accel = params.nav_accel_noise_m_s2_rthz ** 2
        self._q_bias_ne = params.nav_accel_bias_walk_ne_m_s3_rthz ** 2
        self._q_bias_d = params.nav_accel_bias_walk_d_m_s3_rthz ** 2
        self._q_baro = params.baro_drift_m_rts ** 2
        self._q_gps_alt = 2.0 * params.gps_alt_wander_m ** 2 * 2.0 / params.gps_alt_wander_tau_s
        self._inv_tau_gps_alt = 1.0 / params.gps_alt_wander_tau_s
        self.home = home
        self.xd = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self.xn = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self.Ph = [[0.0] * 3 for _ in range(3)]     # shared by N and E
        self.Pv = [[0.0] * 5 for _ in range(5)]     # D axis: p, v, b, o (baro), g (GPS alt)
        self.h_init = False          # horizontal p, v taken from GPS
        self.d_gps_init = False      # vertical p, v taken from GPS
        self.baro_init = False
        self.buf: deque[ImuFrame] = deque()
        self.gps_pending: deque[GpsFix] = deque(maxlen=16)
        self.t_gps_fused: float | None = None      # arrival time of the latest fix whose
        self.t_gps_vel_fused: float | None = None  # horizontal position / velocity was fused
        self.window: TiltWindow | None = None      # GPS tilt window
        self.a_rot = (0.0, 0.0, 0.0)
        self.a_kin_lp = [0.0, 0.0, 0.0]
        self.still_since: float | None = None
        self.t_zero_vel: float = -math.inf         # horizon time of the last zero-velocity fusion
        self.n_zero_vel = 0
        self.landed = False
        self.t_now: float | None = None
        self.gps_h_rejected_since: float | None = None
        self.gps_d_rejected_since: float | None = None

    def start(self) -> None:
        """The state at the alignment.

        At rest (0.5 m/s 1σ) at the alignment point; the horizontal position is unknown
        (1 km 1σ) until the first GPS fix resets it; the vertical one is the origin of
        the height (0 by definition, 1 cm 1σ: the height is measured from where the
        vehicle aligned, as PX4's local z from where EKF2 started) and the baro offset
        waits for its sample.
        """
        self.xd = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self.xn = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        sb2 = self._prm.nav_init_accel_bias_sigma_m_s2 ** 2
        self.Ph = [[1e6, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, sb2]]
        self.Pv = [[1e-4, 0.0, 0.0, 0.0, 0.0], [0.0, 0.25, 0.0, 0.0, 0.0],
                   [0.0, 0.0, sb2, 0.0, 0.0], [0.0, 0.0, 0.0, 1e6, 0.0],
                   [0.0, 0.0, 0.0, 0.0, 0.0]]

    def move_home(self, new: tuple[float, float, float, float]) -> None:
        """Make ``new`` (lat_deg, lon_deg, alt_m, cos lat) the NED origin, shifting an
        estimate already made."""
        if self.home is not None and self.h_init:
            dn, de, dd = self.ned_of(new[0], new[1], new[2])     # new origin in the old frame
            for x in (self.xd, self.xn):
                x[0][0] -= dn
                x[1][0] -= de
                x[2][0] -= dd
                x[2][3] -= dd        # baro_alt = −p_d + o is invariant
        self.home = new

    def gps_vel_recent(self, t: float) -> bool:
        """A GPS velocity was fused within ``gps_timeout_s`` of ``t``."""
        tv = self.t_gps_vel_fused
        return tv is not None and t - tv < self._prm.gps_timeout_s

    def manoeuvre_accel(self, R, w_b, t: float) -> float:
        """Kinematic acceleration magnitude the gravity measurement must not see, m/s².

        The larger of the centripetal ‖w_b × v_b‖ (gyro and navigation velocity)
        and, while GPS aids the navigation filter, the low-passed kinematic
        acceleration a_rot − b.  The latter is immediate (no GPS lag) and,
        because b absorbs tilt error × g, is not fooled by a tilt error; without
        GPS b cannot do that, so it is not used (a tilt error would then look
        like a manoeuvre and switch off its own correction).
        """
        xn = self.xn
        vn, ve, vd = xn[0][1], xn[1][1], xn[2][1]
        # v_b = Rᵀ v_ned
        vbx = R[0] * vn + R[3] * ve + R[6] * vd
        vby = R[1] * vn + R[4] * ve + R[7] * vd
        vbz = R[2] * vn + R[5] * ve + R[8] * vd
        ox, oy, oz = w_b
        cx, cy, cz = oy * vbz - oz * vby, oz * vbx - ox * vbz, ox * vby - oy * vbx
        a2 = cx * cx + cy * cy + cz * cz
        tf = self.t_gps_vel_fused
        if tf is not None and t - tf < self._prm.velocity_dead_reckoning_s:
            ax, ay, az = self.a_kin_lp
            a2 = max(a2, ax * ax + ay * ay + az * az)
        return math.sqrt(a2)

    def advance(self, t: float, dt: float, R, fx: float, fy: float, fz: float,
                baro: float | None, gap: bool = False) -> None:
        """One IMU frame: rotate the specific force, predict now, buffer, run the horizon.

        ``R`` = R_ned_b after this frame's attitude update, ``f*`` the specific force
        less the accelerometer bias (body, m/s²), ``baro`` the pressure altitude (m) or None.
        ``gap``: the frame ends a sensor gap of ``dt``; the prediction over it uses the
        mean of the accelerations at its two ends (the horizon inflates the covariances,
        see :meth:`_horizon_step`).
        """
        p = self._prm
        self.t_now = t
        an = R[0] * fx + R[1] * fy + R[2] * fz
        ae = R[3] * fx + R[4] * fy + R[5] * fz
        ad = R[6] * fx + R[7] * fy + R[8] * fz + p.gravity_m_s2
        if gap:
            a0 = self.a_rot
            self.a_rot = (an, ae, ad)
            an, ae, ad = 0.5 * (a0[0] + an), 0.5 * (a0[1] + ae), 0.5 * (a0[2] + ad)
        else:
            self.a_rot = (an, ae, ad)
        if dt > 0.0:
            h2 = 0.5 * dt * dt
            alpha = dt / (p.accel_manoeuvre_filter_tau_s + dt)
            lp = self.a_kin_lp
            for i, x, a in ((0, self.xn[0], an), (1, self.xn[1], ae), (2, self.xn[2], ad)):
                acc = a - x[2]
                x[0] += x[1] * dt + acc * h2
                x[1] += acc * dt
                lp[i] += alpha * (acc - lp[i])
        corr = self._att.corr
        buf = self.buf
        buf.append(ImuFrame(t, dt, an, ae, ad, baro, corr[0], corr[1], corr[2], gap))
        t_release = t - p.gps_delay_s + 1e-9
        while buf and buf[0].t_s <= t_release:
            self._horizon_step(buf.popleft())

    def _horizon_step(self, e: ImuFrame) -> None:
        """Advance the delayed filter over one buffered frame, then fuse what is due."""
        t_e, dt, an, ae, ad = e.t_s, e.dt_s, e.a_n_m_s2, e.a_e_m_s2, e.a_d_m_s2
        p = self._prm
        if dt > 0.0:
            h2 = 0.5 * dt * dt
            for x, a in zip(self.xd, (an, ae, ad)):
                acc = a - x[2]
                x[0] += x[1] * dt + acc * h2
                x[1] += acc * dt
            self.xd[2][4] *= 1.0 - dt * self._inv_tau_gps_alt        # g: Gauss-Markov
            self._propagate_cov(dt, self._tilt_accel_q())
            if e.gap:
                self._across_gap(dt)
            w = self.window
            if w is not None:
                w.fdt_n_m_s += an * dt
                w.fdt_e_m_s += ae * dt
                w.fdt_d_m_s += (ad - self._prm.gravity_m_s2) * dt
                w.corr_dt_n += e.corr_n_rad * dt
                w.corr_dt_e += e.corr_e_rad * dt
                w.corr_dt_d += e.corr_d_rad * dt
                w.length_s += dt
        if e.baro_alt_m is not None:
            self._fuse_baro(e.baro_alt_m, t_e)
        ss = self.still_since
        if ss is not None and t_e - self.t_zero_vel >= self._prm.zero_velocity_interval_s:
            self._zero_velocity(ss, t_e)
        pend = self.gps_pending
        # a fix is fused at the frame nearest its measurement time; after a gap only one
        # measured within half a frame of its end (there is no state inside the gap)
        half = 0.5 * (min(dt, p.imu_dt_max_s) if e.gap else dt)
        oldest = t_e - (half if e.gap else p.gps_stale_s)
        while pend and pend[0].t_meas_s <= t_e + half + 1e-9:
            gm = pend.popleft()
            if gm.t_meas_s < oldest - 1e-9:
                # measured well before the horizon (queued before the alignment, or in an
                # IMU outage): fusing it now would put an old position at the wrong time
                self._mon.count("gps_stale")
                continue
            self._fuse_gps(gm, t_e)

    def _across_gap(self, gap_s: float) -> None:
        """The horizon crossed a sensor gap of ``gap_s`` (propagated on the mean of the
        accelerations at its ends): the position and velocity covariances grow by what an
        unobserved acceleration of ``gap_accel_sigma_m_s2`` per axis could have done in it,
        δv = a·gap, δp = a·gap²/2 (fully correlated).  The first measurements after the
        gap then pass their gates and re-initialise p and v with a gain near 1 (the baro
        the height within its noise, the GPS the rest), instead of being rejected against
        a stale state until the reset after ``gps_reset_after_s``.  The baro offset, the
        GPS altitude error and the acceleration errors are kept: they do not change in
        seconds.  The GPS tilt window restarts; zero-velocity waits for stillness again.
        """
        p = self._prm
        s2 = p.gap_accel_sigma_m_s2 ** 2
        g2 = gap_s * gap_s
        add_pp, add_pv, add_vv = s2 * g2 * g2 / 4.0, s2 * g2 * gap_s / 2.0, s2 * g2
        for P in (self.Ph, self.Pv):
            P[0][0] += add_pp
            P[0][1] += add_pv
            P[1][0] += add_pv
            P[1][1] += add_vv
        self.window = None
        self.gps_h_rejected_since = None
        self.gps_d_rejected_since = None

    def _zero_velocity(self, still_since: float, t_e: float) -> None:
        """At rest without GPS velocity: fuse v_ned = 0 (as EKF2's zero-velocity update).

        Without aiding the velocity would integrate the tilt and bias errors (metres of
        drift a minute); standing still, the IMU says it is 0.  Only while no GPS velocity
        was fused for ``gps_timeout_s``: with GPS, the GPS knows better than a still IMU,
        which cannot tell rest from a drift at constant velocity.  The still interval must
        cover the horizon frame (it is ``gps_delay_s`` old) by ``at_rest_min_s``.
        """
        p = self._prm
        tv = self.t_gps_vel_fused
        if self.t_now is None or (tv is not None and self.t_now - tv < p.gps_timeout_s):
            return
        if t_e - still_since < p.at_rest_min_s:
            return
        if not self.landed:
            xn = self.xn
            v2 = xn[0][1] ** 2 + xn[1][1] ** 2 + xn[2][1] ** 2
            if v2 > p.at_rest_speed_max_m_s ** 2:
                return
        self.t_zero_vel = t_e
        r = p.zero_velocity_noise_m_s ** 2
        xd = self.xd
        # N and E share one covariance and one gain (the gain does not depend on y)
        K, _, _ = kf_scalar(self.Ph, (0.0, 1.0, 0.0), 0.0, r, 1.0, force=True)
        for axis in (0, 1):
            y = -xd[axis][1]
            self.apply(axis, [k * y for k in K], t_e)
        y = -xd[2][1]
        K, _, _ = kf_scalar(self.Pv, (0.0, 1.0, 0.0, 0.0, 0.0), y, r, 1.0, force=True)
        self.apply(2, [k * y for k in K], t_e)
        self.n_zero_vel += 1

    def _tilt_accel_q(self) -> float:
        """Velocity noise density (m²/s³) from the tilt uncertainty a gap left, until the GPS
        tilt window has re-observed the tilt (``AttitudeFilter.gap_end_s`` set): the tilt
        error ε puts g·ε into a_rot on N and E until that window sees it, about
        ``gps_tilt_window_s`` later, so its variance over ``converged_tilt_sigma_rad``
        counts as white acceleration noise of density g²·(σ² − σ_conv²)·T_window.  Zero
        otherwise (a converged filter's tilt noise is in ``nav_accel_noise_m_s2_rthz``).
        Without it the GPS velocity was gated out for 2.6 s while a 12.5° tilt error drove
        the velocity off; putting it into b instead left b wrong once the tilt was
        corrected (2.7 m/s velocity error, 3.5 s of rejections; both measured)."""
        if self._att.gap_end_s is None:
            return 0.0
        p = self._prm
        Pa = self._att.P
        excess = 0.5 * (Pa[0][0] + Pa[1][1]) - p.converged_tilt_sigma_rad ** 2
        if excess <= 0.0:
            return 0.0
        return p.gravity_m_s2 ** 2 * excess * p.gps_tilt_window_s

    def _propagate_cov(self, dt: float, qv_h_extra: float = 0.0) -> None:
        """P ← Φ P Φᵀ + Q for [p, v, b] (and o, g on D) with p' = v, v' = a − b, o' = w_o,
        g' = −g/τ + w_g (the exponential to first order: dt/τ ≤ 1e-4 a frame; across a
        sensor gap dt/τ is up to 0.05 a 3 s gap, small beside the gap's own inflation).

        Written out per entry (P symmetric): with c = −dt²/2, Φ = [[1, dt, c], [0, 1, −dt],
        [0, 0, 1]] on [p, v, b], identity on o and φ = 1 − dt/τ on g.  The stationary
        variance of g is 2σ² in the home frame (the error relative to the first fix, see
        _fuse_gps).
        """
        qv, qbh, qbd = self._q_accel, self._q_bias_ne, self._q_bias_d
        qo, qg, itau = self._q_baro, self._q_gps_alt, self._inv_tau_gps_alt
        qv *= dt
        c = -0.5 * dt * dt
        for P in (self.Ph, self.Pv):
            P0, P1, P2 = P[0], P[1], P[2]
            p00, p01, p02, p11, p12, p22 = P0[0], P0[1], P0[2], P1[1], P1[2], P2[2]
            # rows p, v of Φ P
            m00 = p00 + dt * p01 + c * p02
            m01 = p01 + dt * p11 + c * p12
            m02 = p02 + dt * p12 + c * p22
            m11 = p11 - dt * p12
            m12 = p12 - dt * p22
            P0[0] = m00 + dt * m01 + c * m02
            P0[1] = P1[0] = m01 - dt * m02
            P0[2] = P2[0] = m02
            P1[1] = m11 - dt * m12 + qv
            P1[2] = P2[1] = m12
            if len(P0) == 3:
                P1[1] += qv_h_extra * dt
                P2[2] = p22 + qbh * dt
                continue
            P2[2] = p22 + qbd * dt
            P3, P4 = P[3], P[4]
            p03, p13, p23, p04, p14, p24 = P0[3], P1[3], P2[3], P0[4], P1[4], P2[4]
            P0[3] = P3[0] = p03 + dt * p13 + c * p23
            P1[3] = P3[1] = p13 - dt * p23
            P3[3] += qo * dt
            phi = 1.0 - dt * itau
            P0[4] = P4[0] = phi * (p04 + dt * p14 + c * p24)
            P1[4] = P4[1] = phi * (p14 - dt * p24)
            P2[4] = P4[2] = phi * p24
            P3[4] = P4[3] = phi * P3[4]
            P4[4] = phi * phi * P4[4] + qg * dt

    def apply(self, axis: int, delta: Sequence[float], t_e: float) -> None:
        """Add δx to the delayed state of one axis and Φ(τ) δx to the current state."""
        xd = self.xd[axis]
        xn = self.xn[axis]
        for i, v in enumerate(delta):
            xd[i] += v
        tau = (self.t_now - t_e) if self.t_now is not None else 0.0
        dp, dv, db = delta[0], delta[1], delta[2]
        xn[0] += dp + tau * dv - 0.5 * tau * tau * db
        xn[1] += dv - tau * db
        xn[2] += db
        if len(delta) > 3:
            xn[3] += delta[3]       # the baro offset; g (delta[4]) lives at the horizon only

    def _fuse_baro(self, z: float, t_e: float) -> None:
        p = self._prm
        xd = self.xd[2]
        P = self.Pv
        if not self.baro_init:
            # o = z + p_d: augment with the right correlations to p_d
            xd[3] = z + xd[0]
            self.xn[2][3] = xd[3]
            r = p.baro_noise_m ** 2
            P[3][3] = P[0][0] + r
            for i in (0, 1, 2, 4):
                P[i][3] = P[3][i] = P[i][0]
            self.baro_init = True
            return
        y = z - (-xd[0] + xd[3])
        K, ratio, ok = kf_scalar(P, (-1.0, 0.0, 0.0, 1.0, 0.0), y, p.baro_noise_m ** 2,
                                  p.gate_baro_sigma)
        self._mon.note_ratio("baro", ratio, t_e)
        if ok:
            self.apply(2, [k * y for k in K], t_e)
        else:
            self._mon.gate_count("baro")

    def ned_of(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        h = self.home
        k = _DEG * EARTH_RADIUS_M
        dlon = (lon - h[1] + 180.0) % 360.0 - 180.0          # across the antimeridian
        return (lat - h[0]) * k, dlon * k * h[3], -(alt - h[2])

    def _fuse_gps(self, gm: GpsFix, t_e: float) -> None:
        p = self._prm
        t_m, t_rx = gm.t_meas_s, gm.t_rx_s
        lat, lon, alt = gm.lat_deg, gm.lon_deg, gm.alt_m
        vn, ve, vd = gm.v_n_m_s, gm.v_e_m_s, gm.v_d_m_s
        sh, sv = gm.sigma_h_m, gm.sigma_v_m
        if self.home is None:
            return
        zn, ze, zd = self.ned_of(lat, lon, alt)
        rp_h, rp_d = sh * sh, sv * sv
        rv_h, rv_d = p.gps_vel_noise_ne_m_s ** 2, p.gps_vel_noise_d_m_s ** 2
        xd = self.xd

        # ---- horizontal: reset at the first fix and after long rejection ----
        since = self.gps_h_rejected_since
        if not self.h_init or (since is not None and t_e - since > p.gps_reset_after_s):
            if self.h_init:
                self._mon.gate_count("gps_reset_h")
            for axis, z, v in ((0, zn, vn), (1, ze, ve)):
                self.apply(axis, [z - xd[axis][0], v - xd[axis][1], 0.0], t_e)
            Pb = self.Ph[2][2]
            self.Ph = [[rp_h, 0.0, 0.0], [0.0, rv_h, 0.0], [0.0, 0.0, Pb]]
            self.h_init = True
            self.gps_h_rejected_since = None
            self.window = None
            self.t_gps_fused = self.t_gps_vel_fused = t_rx
        else:
            P = self.Ph
            ok_all = True
            for key, idx, r, gate, zs in (("gps_pos_ne", 0, rp_h, p.gate_gps_pos_sigma, (zn, ze)),
                                          ("gps_vel_ne", 1, rv_h, p.gate_gps_vel_sigma, (vn, ve))):
                yn = zs[0] - xd[0][idx]
                ye = zs[1] - xd[1][idx]
                h = (1.0, 0.0, 0.0) if idx == 0 else (0.0, 1.0, 0.0)
                s = P[idx][idx] + r
                ratio = max(yn * yn, ye * ye) / (gate * gate * s)
                self._mon.note_ratio(key, ratio, t_e)
                if ratio > 1.0:
                    self._mon.gate_count(key)
                    ok_all = False
                    continue
                K, _, _ = kf_scalar(P, h, yn, r, gate, force=True)
                self.apply(0, [k * yn for k in K], t_e)
                self.apply(1, [k * ye for k in K], t_e)
                if idx == 0:
                    self.t_gps_fused = t_rx
                else:
                    self.t_gps_vel_fused = t_rx
            if ok_all:
                self.gps_h_rejected_since = None
            elif since is None:
                self.gps_h_rejected_since = t_e

        # ---- vertical ----
        since = self.gps_d_rejected_since
        xv = xd[2]
        if not self.d_gps_init and self.Pv[0][0] < rp_d:
            # The height reference is the alignment point, carried by the barometer (or
            # still by the alignment itself): the first fix only names its altitude
            # (home).  In that frame the GPS altitude error is g = (w − w₀) − n₀: it
            # starts at the white noise n₀ of the home fix and wanders (variance towards
            # 2σ²) as the receiver's slow error w moves.
            self.apply(2, [0.0, 0.0, 0.0, 0.0, -xv[4]], t_e)
            P = self.Pv
            for i in range(5):
                P[i][4] = P[4][i] = 0.0
            P[4][4] = rp_d
            self.d_gps_init = True
            self.gps_d_rejected_since = since = None
        if not self.d_gps_init or (since is not None and t_e - since > p.gps_reset_after_s):
            if self.d_gps_init:
                self._mon.gate_count("gps_reset_d")
            dp = zd - xv[0]
            # keep baro_alt = −p_d + o consistent through the jump; the slow GPS error g
            # restarts at 0 (the white error of this fix is in p_d)
            self.apply(2, [dp, vd - xv[1], 0.0, dp if self.baro_init else 0.0,
                                -xv[4]], t_e)
            P = self.Pv
            Pb = P[2][2]
            Po = P[3][3]
            self.Pv = [[rp_d, 0.0, 0.0, 0.0, 0.0], [0.0, rv_d, 0.0, 0.0, 0.0],
                        [0.0, 0.0, Pb, 0.0, 0.0], [0.0, 0.0, 0.0, Po, 0.0],
                        [0.0, 0.0, 0.0, 0.0, 0.0]]
            if self.baro_init:
                r = p.baro_noise_m ** 2
                self.Pv[3][3] = rp_d + r
                self.Pv[0][3] = self.Pv[3][0] = rp_d
            self.d_gps_init = True
            self.gps_d_rejected_since = None
        else:
            P = self.Pv
            ok_all = True
            for key, idx, r, gate, z in (("gps_pos_d", 0, rp_d, p.gate_gps_pos_sigma, zd),
                                         ("gps_vel_d", 1, rv_d, p.gate_gps_vel_sigma, vd)):
                # GPS altitude: p_d + g + white noise; velocity: v_d + white noise
                if idx == 0:
                    y = z - xv[0] - xv[4]
                    h = (1.0, 0.0, 0.0, 0.0, 1.0)
                else:
                    y = z - xv[1]
                    h = (0.0, 1.0, 0.0, 0.0, 0.0)
                K, ratio, ok = kf_scalar(P, h, y, r, gate)
                self._mon.note_ratio(key, ratio, t_e)
                if ok:
                    self.apply(2, [k * y for k in K], t_e)
                else:
                    self._mon.gate_count(key)
                    ok_all = False
            if ok_all:
                self.gps_d_rejected_since = None
            elif since is None:
                self.gps_d_rejected_since = t_e

        self._gps_tilt(t_m, vn, ve, vd)

    def _gps_tilt(self, t_m: float, vn: float, ve: float, vd: float) -> None:
        """Close the GPS tilt window at this fix (fusing it) when it is long enough, and
        open the next one here."""
        p = self._prm
        w = self.window
        if w is not None and t_m - w.t0_s > p.gps_tilt_window_s + 0.35:
            w = None                                   # a fix was missed: restart
        if w is not None and w.length_s >= p.gps_tilt_window_s - 0.02:
            self._att.fuse_gps_tilt(w, vn, ve, vd, t_m)
            w = None
        if w is None:
            self.window = TiltWindow(t_m, vn, ve, vd)
