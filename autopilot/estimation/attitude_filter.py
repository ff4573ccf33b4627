"""Attitude filter of the estimator: a multiplicative EKF on [δθ_ned, δb_g, δb_a(x, y)].

Error state δx = [δθ_ned (3), δb_g (3), δb_a (2)]: the attitude error in NED,
``R_true = (I + [δθ×]) R_est``, the gyro bias and the accelerometer bias on
body x and y.  In NED the error dynamics do not depend on the body rate:
δθ' = −R_ned_b (δb_g + n_g), biases random walks, so the 8×8 covariance
propagation is a few dozen float operations.  The measurements are all scalar
with sparse H rows, fused sequentially in plain Python floats:

* accelerometer as gravity direction (every IMU frame): the NED tilt error is
  ``y = unit(R (f_b − b_a)) × (−e3)`` ≈ δθ⊥ + (R δb_a / g) × (−e3).  Its noise
  is a floor for accelerometer noise and unmodelled hover accelerations,
  **de-weighted** by |‖f‖ − g| and by a manoeuvre acceleration (the larger of
  the centripetal ‖w_b × v_b‖ and, while GPS aids the navigation filter, the
  low-passed kinematic acceleration a_rot − b of that filter, which has no GPS
  lag and is not fooled by a tilt error because b absorbs tilt × g), and
  skipped when ‖f‖ is far from g.  ‖f‖ alone cannot see a coordinated turn or
  a gentle acceleration (1 m/s² changes ‖f‖ by 0.5 %).
* magnetometer, heading only: the field is rotated to NED with the current
  attitude and its horizontal part gives a heading; H = e_z, so the
  inclination (the vertical part) is projected out and a magnetic disturbance
  cannot tilt the attitude.  The tilt uncertainty leaking through the
  inclination (tan(inc) × tilt error) is added to the measurement noise.
* GPS velocity-change window (every ``gps_tilt_window_s``, at the delayed
  horizon): over a window between two GPS fixes the integral of R_est f_b must
  equal Δv_gps − g e3 T.  This is exact kinematics, valid during any manoeuvre
  where the gravity assumption fails, and it keeps the tilt right while the
  gravity measurement is de-weighted.

The accelerometer bias states exist because, without them, a horizontal
accelerometer bias b is seen as a body-fixed tilt offset ε = b/g, and under a
sustained yaw rate ω the filter can only explain that offset as a gyro bias
error ε × ω (3.5 mrad/s for 0.05 m/s² at 0.5 rad/s).  With them, rotation makes
b observable.  At a fixed heading it is not: the tilt then carries the bias
as ‖b‖/g (0.3° per 0.05 m/s²), which the covariance reports honestly.

Why an MEKF rather than a Mahony complementary filter: the pre-arm checks want
an honest convergence signal, and the EKF gives one (the covariance, and
innovation test ratios normalised by it).  It also weights the three tilt
sources correctly against each other as the de-weighting changes, converges
fast from the alignment and slowly afterwards without a hand-made gain
schedule, and carries the accelerometer bias, which a fixed-gain filter cannot
separate from gyro bias under rotation.  Written in NED error form with scalar
updates it costs about 40 µs a frame in CPython (the whole update_imu, GPS
fusion included, averages under 50 µs: ``benchmarks/estimator_update.py``).
"""

from __future__ import annotations

import math

from ..attitude import dcm_from_quat, quat_from_rotvec, quat_multiply_unit
from .health import HealthMonitor
from .params import EstimatorParams
from .records import TiltWindow


class AttitudeFilter:
    """Nominal attitude and biases, and the 8×8 error covariance ``P``.

    ``q`` = q_ned_b (scalar first); ``bg`` gyro bias (rad/s, body); ``ba`` accelerometer
    bias on body x and y (m/s²); ``w_b`` the latest gyro minus bias (rad/s); ``corr`` the
    Σ of the attitude corrections injected (NED rotation vector, rad), which the GPS tilt
    window takes out again; ``heading_known`` once a magnetometer heading was used.
    ``accel_rejected_since`` / ``mag_rejected_since``: when the gate started rejecting
    that measurement (None: it is accepted), for fusing it anyway after
    ``accel_force_after_s`` / ``mag_force_after_s``.  ``gap_end_s``: when a sensor gap
    ended, until the GPS tilt window has re-observed the tilt (None: no gap pending).
    """

    __slots__ = ("_prm", "_mon", "q", "bg", "ba", "P", "w_b", "corr", "heading_known",
                 "accel_rejected_since", "mag_rejected_since", "gap_end_s")

    def __init__(self, params: EstimatorParams, monitor: HealthMonitor) -> None:
        self._prm = params
        self._mon = monitor
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.ba = [0.0, 0.0]
        self.P = [[0.0] * 8 for _ in range(8)]
        self.w_b = (0.0, 0.0, 0.0)
        self.corr = [0.0, 0.0, 0.0]
        self.heading_known = False
        self.accel_rejected_since: float | None = None
        self.mag_rejected_since: float | None = None
        self.gap_end_s: float | None = None      # a gap ended then; no GPS tilt window since

    def start(self, q_ned_b, with_mag: bool, gyro_bias_b: list[float],
              gyro_bias_sigma_rad_s: float) -> None:
        """Take the alignment's attitude and gyro bias, with the initial covariance."""
        p = self._prm
        self.q = list(q_ned_b)
        self.heading_known = with_mag
        P = [[0.0] * 8 for _ in range(8)]
        P[0][0] = P[1][1] = p.init_tilt_sigma_rad ** 2
        P[2][2] = p.init_heading_sigma_rad ** 2 if with_mag else math.pi ** 2
        sb = gyro_bias_sigma_rad_s
        for i in (3, 4, 5):
            P[i][i] = sb * sb
        P[6][6] = P[7][7] = p.init_accel_bias_sigma_m_s2 ** 2
        self.P = P
        self.bg = gyro_bias_b
        self.ba = [0.0, 0.0]

    def predict(self, wx: float, wy: float, wz: float, dt: float) -> tuple:
        """q ← q ⊗ Exp((w − b) dt) and P over ``dt``; sets ``w_b``, returns R_ned_b."""
        bg = self.bg
        ox, oy, oz = wx - bg[0], wy - bg[1], wz - bg[2]
        self.w_b = (ox, oy, oz)
        q0, q1, q2, q3 = self.q
        if dt > 0.0:
            q0, q1, q2, q3 = quat_multiply_unit(q0, q1, q2, q3,
                                                *quat_from_rotvec(ox * dt, oy * dt, oz * dt))
            self.q = [q0, q1, q2, q3]
            R = dcm_from_quat(q0, q1, q2, q3)
            self._propagate(R, dt)
            return R
        return dcm_from_quat(q0, q1, q2, q3)

    def predict_across_gap(self, wx: float, wy: float, wz: float, gap_s: float,
                           t: float) -> tuple:
        """No IMU frames for ``gap_s``: q turns at the mean of the rates at the gap's two
        ends (the previous frame's ``w_b`` and this one's, the best guess without samples),
        P is propagated over the gap and each attitude error variance grows by what an
        unobserved departure of ``gap_rate_sigma_rad_s`` from that mean turns in the gap
        (capped at ``gap_attitude_sigma_max_rad``); returns R_ned_b.

        The gravity direction, the magnetic heading and above all the GPS tilt window
        (which a multirotor needs: its accelerometer points along the thrust, so a hover
        on a wrong tilt looks level to it) then correct the attitude with the gain that
        uncertainty calls for, instead of the small one of a converged filter (a 7° error
        took 5 s to leave before).
        """
        p = self._prm
        bg = self.bg
        ox0, oy0, oz0 = self.w_b
        ox, oy, oz = wx - bg[0], wy - bg[1], wz - bg[2]
        mx, my, mz = 0.5 * (ox0 + ox), 0.5 * (oy0 + oy), 0.5 * (oz0 + oz)
        self.w_b = (ox, oy, oz)
        q0, q1, q2, q3 = quat_multiply_unit(*self.q, *quat_from_rotvec(mx * gap_s, my * gap_s,
                                                                      mz * gap_s))
        self.q = [q0, q1, q2, q3]
        R = dcm_from_quat(q0, q1, q2, q3)
        self._propagate(R, gap_s)
        s = min(p.gap_rate_sigma_rad_s * gap_s, p.gap_attitude_sigma_max_rad)
        P = self.P
        for i in (0, 1, 2):
            P[i][i] += s * s
        # whatever was being rejected is judged again against the grown covariance
        self.accel_rejected_since = None
        self.mag_rejected_since = None
        self.gap_end_s = t
        return R

    def gravity_waits(self, t: float, gps_vel_recent: bool) -> bool:
        """After a gap the gravity direction waits for the GPS tilt window.

        With the grown tilt covariance it would otherwise take the thrust direction for
        the vertical within a few frames, and a vehicle catching itself after a gap is
        accelerating: in a synthetic straight flight it left a 4.5° error that the filter
        then held with a 0.45° σ.  The window's exact kinematics set the tilt instead
        (:meth:`fuse_gps_tilt` ends the wait).  Without GPS velocity, the gravity
        direction is the only tilt source: it waits at most ``gps_timeout_s`` after the
        gap, and not while no GPS velocity is fused.
        """
        since = self.gap_end_s
        if since is None:
            return False
        if gps_vel_recent or t - since < self._prm.gps_timeout_s:
            return True
        self.gap_end_s = None
        return False

    def _propagate(self, R, dt: float) -> None:
        """P ← Φ P Φᵀ + Q, Φ = [[I, −R dt, 0], [0, I, 0], [0, 0, I]] for [δθ_ned, δb_g, δb_a]."""
        p = self._prm
        P = self.P
        # M = R dt; B = P_θb, C = P_bb (3×3 blocks); written out rather than as nested
        # comprehensions, each of which is a function call in CPython 3.11
        M = (R[0] * dt, R[1] * dt, R[2] * dt, R[3] * dt, R[4] * dt, R[5] * dt,
             R[6] * dt, R[7] * dt, R[8] * dt)
        A0, A1, A2 = P[0], P[1], P[2]
        P3, P4, P5 = P[3], P[4], P[5]
        B = [[A0[3], A0[4], A0[5]], [A1[3], A1[4], A1[5]], [A2[3], A2[4], A2[5]]]
        C0, C1, C2 = (P3[3], P3[4], P3[5]), (P4[3], P4[4], P4[5]), (P5[3], P5[4], P5[5])
        Bn = []      # B' = B − M C
        Ea = []      # P_θa' = P_θa − M P_ba
        for i in range(3):
            m0, m1, m2 = M[3 * i], M[3 * i + 1], M[3 * i + 2]
            Bi = B[i]
            Bn.append([Bi[0] - (m0 * C0[0] + m1 * C1[0] + m2 * C2[0]),
                       Bi[1] - (m0 * C0[1] + m1 * C1[1] + m2 * C2[1]),
                       Bi[2] - (m0 * C0[2] + m1 * C1[2] + m2 * C2[2])])
            Pi = P[i]
            Ea.append((Pi[6] - (m0 * P3[6] + m1 * P4[6] + m2 * P5[6]),
                       Pi[7] - (m0 * P3[7] + m1 * P4[7] + m2 * P5[7])))
        # A' = A − M Bᵀ − B' Mᵀ + Qθ
        qth = (p.gyro_noise_rad_s_rthz ** 2) * dt
        for i in range(3):
            Mi0, Mi1, Mi2 = M[3 * i], M[3 * i + 1], M[3 * i + 2]
            Bni = Bn[i]
            for j in range(i, 3):
                Bj = B[j]
                v = (P[i][j] - (Mi0 * Bj[0] + Mi1 * Bj[1] + Mi2 * Bj[2])
                     - (Bni[0] * M[3 * j] + Bni[1] * M[3 * j + 1] + Bni[2] * M[3 * j + 2]))
                if i == j:
                    v += qth
                P[i][j] = v
                P[j][i] = v
        P3, P4, P5, P6, P7 = P[3], P[4], P[5], P[6], P[7]
        for i in range(3):
            row = P[i]
            Bni = Bn[i]
            row[3], row[4], row[5] = Bni[0], Bni[1], Bni[2]
            P3[i], P4[i], P5[i] = Bni[0], Bni[1], Bni[2]
            row[6], row[7] = Ea[i][0], Ea[i][1]
            P6[i], P7[i] = Ea[i][0], Ea[i][1]
        qb = (p.gyro_bias_walk_rad_s2_rthz ** 2) * dt
        P3[3] += qb
        P4[4] += qb
        P5[5] += qb
        qa = (p.accel_bias_walk_m_s3_rthz ** 2) * dt
        P6[6] += qa
        P7[7] += qa

    def scalar(self, dxa, h0, h1, h2, h6, h7, y, r, gate, force=False):
        """Scalar update of the attitude error state; H = [h0 h1 h2 0 0 0 h6 h7]."""
        P = self.P
        Ph = [row[0] * h0 + row[1] * h1 + row[2] * h2 + row[6] * h6 + row[7] * h7 for row in P]
        s = h0 * Ph[0] + h1 * Ph[1] + h2 * Ph[2] + h6 * Ph[6] + h7 * Ph[7] + r
        y = y - (h0 * dxa[0] + h1 * dxa[1] + h2 * dxa[2] + h6 * dxa[6] + h7 * dxa[7])
        ratio = y * y / (gate * gate * s)
        if ratio > 1.0 and not force:
            return ratio, False
        inv = 1.0 / s
        K = [v * inv for v in Ph]
        for i in range(8):
            Ki = K[i]
            dxa[i] += Ki * y
            row = P[i]
            for j in range(i, 8):
                row[j] -= Ki * Ph[j]
        for i in range(1, 8):
            row = P[i]
            for j in range(i):
                row[j] = P[j][i]
        return ratio, True


    def fuse_gravity(self, dxa, R, fx: float, fy: float, fz: float, fn: float, dev: float,
                     a_man: float, t: float) -> bool:
        """Accelerometer as gravity direction: NED tilt error components (x, y).

        ``f*`` the specific force less the accelerometer bias (body, m/s²), ``fn`` its
        norm, ``dev`` = |fn − g|, ``a_man`` the manoeuvre acceleration (m/s²).
        y = unit(R f) × (−e3) = (−z_y, z_x, 0) = δθ⊥ + (R δb_a / g) × (−e3):
        H = [e_x | 0 | −R[1, :2]/g] and [e_y | 0 | R[0, :2]/g].
        """
        p = self._prm
        g = p.gravity_m_s2
        inv = 1.0 / fn
        zx = (R[0] * fx + R[1] * fy + R[2] * fz) * inv
        zy = (R[3] * fx + R[4] * fy + R[5] * fz) * inv
        excess = a_man - p.accel_manoeuvre_deadband_m_s2
        sig = p.accel_tilt_noise_m_s2 ** 2 + (p.accel_norm_deweight * dev) ** 2
        if excess > 0.0:
            sig += (p.accel_manoeuvre_deweight * excess) ** 2
        r = sig / (g * g)
        since = self.accel_rejected_since
        force = since is not None and t - since > p.accel_force_after_s
        gate = p.gate_accel_sigma
        ig = 1.0 / p.gravity_m_s2
        r1, ok1 = self.scalar(dxa, 1.0, 0.0, 0.0, -R[3] * ig, -R[4] * ig, -zy, r, gate, force)
        r2, ok2 = self.scalar(dxa, 0.0, 1.0, 0.0, R[0] * ig, R[1] * ig, zx, r, gate, force)
        mon = self._mon
        mon.note_ratio("accel", max(r1, r2), t)
        if ok1 and ok2:
            self.accel_rejected_since = None
            if force:
                mon.gate_count("accel_forced")
        else:
            mon.gate_count("accel")
            if since is None:
                self.accel_rejected_since = t
        return ok1 or ok2

    def fuse_mag(self, dxa, R, mag, t: float) -> bool:
        """Magnetic heading only: yaw of the field rotated to NED, H = e_z."""
        p = self._prm
        mon = self._mon
        mx, my, mz = mag
        mn = R[0] * mx + R[1] * my + R[2] * mz
        me = R[3] * mx + R[4] * my + R[5] * mz
        md = R[6] * mx + R[7] * my + R[8] * mz
        bh2 = mn * mn + me * me
        if bh2 < p.mag_min_horizontal_gauss ** 2:
            mon.gate_count("mag_weak")
            return False
        if not self.heading_known:
            # aligned without a magnetometer: take the heading from this sample
            self.heading_known = True
        y = p.mag_declination_rad - math.atan2(me, mn)
        y = (y + math.pi) % (2.0 * math.pi) - math.pi
        P = self.P
        # heading noise: field noise over the horizontal field, a floor, and the
        # tilt uncertainty leaking through the inclination (tan inc · tilt)
        r = (p.mag_noise_gauss ** 2 / bh2 + p.mag_heading_noise_floor_rad ** 2
             + (md * md / bh2) * 0.5 * (P[0][0] + P[1][1]))
        since = self.mag_rejected_since
        force = since is not None and t - since > p.mag_force_after_s
        ratio, ok = self.scalar(dxa, 0.0, 0.0, 1.0, 0.0, 0.0, y, r, p.gate_mag_sigma, force)
        mon.note_ratio("mag", ratio, t)
        if ok:
            self.mag_rejected_since = None
            if force:
                mon.gate_count("mag_forced")
        else:
            mon.gate_count("mag")
            if since is None:
                self.mag_rejected_since = t
        return ok

    def inject(self, dxa) -> tuple:
        """q ← Exp(δθ_ned) ⊗ q, b ← b + δb; returns the new R_ned_b."""
        ex, ey, ez = dxa[0], dxa[1], dxa[2]
        q0, q1, q2, q3 = quat_multiply_unit(*quat_from_rotvec(ex, ey, ez), *self.q)
        self.q = [q0, q1, q2, q3]
        bg = self.bg
        bg[0] += dxa[3]
        bg[1] += dxa[4]
        bg[2] += dxa[5]
        ba = self.ba
        ba[0] += dxa[6]
        ba[1] += dxa[7]
        c_ = self.corr
        c_[0] += ex
        c_[1] += ey
        c_[2] += ez
        return dcm_from_quat(q0, q1, q2, q3)

    def fuse_gps_tilt(self, w: TiltWindow, vn: float, ve: float, vd: float, t_m: float) -> None:
        """Tilt from the GPS velocity change over the window ``w`` (closed by the fix of
        velocity ``v*`` measured at ``t_m``) against the integral of R f."""
        p = self._prm
        T = w.length_s
        g = p.gravity_m_s2
        fi = (w.fdt_n_m_s / T, w.fdt_e_m_s / T, w.fdt_d_m_s / T)          # mean R f (NED)
        an, ae, ad = (vn - w.v_n0_m_s) / T, (ve - w.v_e0_m_s) / T, (vd - w.v_d0_m_s) / T
        fg = (an, ae, ad - g)                                               # from GPS
        ni = math.sqrt(fi[0] ** 2 + fi[1] ** 2 + fi[2] ** 2)
        ng = math.sqrt(fg[0] ** 2 + fg[1] ** 2 + fg[2] ** 2)
        if not (ni > 0.5 * g and ng > 0.5 * g):
            return
        zx, zy, zz = fi[0] / ni, fi[1] / ni, fi[2] / ni
        ux, uy, uz = fg[0] / ng, fg[1] / ng, fg[2] / ng
        # y = ẑ × û = δθ⊥ at the window; remove corrections injected since
        yx = zy * uz - zz * uy
        yy = zz * ux - zx * uz
        yz = zx * uy - zy * ux
        c = self.corr
        cx, cy, cz = c[0] - w.corr_dt_n / T, c[1] - w.corr_dt_e / T, c[2] - w.corr_dt_d / T
        cu = cx * ux + cy * uy + cz * uz
        yx -= cx - cu * ux
        yy -= cy - cu * uy
        yz -= cz - cu * uz
        # orthonormal basis of the plane ⊥ û
        e1x, e1y, e1z = 1.0 - ux * ux, -ux * uy, -ux * uz
        n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
        e2x, e2y, e2z = uy * e1z - uz * e1y, uz * e1x - ux * e1z, ux * e1y - uy * e1x
        sig = math.sqrt(2.0) * p.gps_vel_noise_ne_m_s / (T * ng)
        r = sig * sig + p.gps_tilt_noise_floor_rad ** 2
        # accel-bias columns: e1·((R δb_a/‖f‖) × û) = (e2ᵀ R) δb_a/‖f‖ and
        # e2·(…) = −(e1ᵀ R) δb_a/‖f‖
        # (R of now stands for the window's mean attitude)
        R = dcm_from_quat(*self.q)
        k = 1.0 / ng
        a16 = (e2x * R[0] + e2y * R[3] + e2z * R[6]) * k
        a17 = (e2x * R[1] + e2y * R[4] + e2z * R[7]) * k
        a26 = -(e1x * R[0] + e1y * R[3] + e1z * R[6]) * k
        a27 = -(e1x * R[1] + e1y * R[4] + e1z * R[7]) * k
        dxa = [0.0] * 8
        gate = p.gate_gps_tilt_sigma
        r1, ok1 = self.scalar(dxa, e1x, e1y, e1z, a16, a17,
                              e1x * yx + e1y * yy + e1z * yz, r, gate)
        r2, ok2 = self.scalar(dxa, e2x, e2y, e2z, a26, a27,
                              e2x * yx + e2y * yy + e2z * yz, r, gate)
        self._mon.note_ratio("gps_tilt", max(r1, r2), t_m)
        if ok1 or ok2:
            self.inject(dxa)
            self.gap_end_s = None
        if not (ok1 and ok2):
            self._mon.gate_count("gps_tilt")
