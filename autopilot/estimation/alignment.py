"""Initial alignment: the static window that gives the first attitude and gyro bias.

Until the estimator is aligned every IMU frame goes here.  A frame is static when
|‖f‖ − g| < ``align_accel_tolerance_m_s2`` and ‖w‖ < ``align_gyro_max_rad_s``; a
frame that is not restarts the window.  After ``align_time_s`` of static frames with
a magnetometer sample (or ``align_mag_timeout_s`` without one) the mean specific
force gives roll and pitch, the mean field levelled by them the heading, and the
mean gyro the bias when the window really was still (:meth:`AlignmentWindow.gyro_bias`).
"""

from __future__ import annotations

import math

from ..attitude import dcm_from_quat, quat_from_euler
from .health import HealthMonitor
from .params import EstimatorParams


class AlignmentWindow:
    """Sums over the static window: ``n_f`` frames of Σf (m/s²) and Σw, Σw² (gyro, rad/s),
    ``n_m`` magnetometer samples of Σm (gauss), from ``t0_s`` (None: empty)."""

    __slots__ = ("n_f", "f_x", "f_y", "f_z", "n_m", "m_x", "m_y", "m_z", "t0_s",
                 "w_x", "w_y", "w_z", "ww_x", "ww_y", "ww_z")

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Empty the window (a frame that was not static restarts it)."""
        self.n_f = 0
        self.f_x = self.f_y = self.f_z = 0.0
        self.n_m = 0
        self.m_x = self.m_y = self.m_z = 0.0
        self.t0_s: float | None = None
        self.w_x = self.w_y = self.w_z = 0.0
        self.ww_x = self.ww_y = self.ww_z = 0.0

    def step(self, p: EstimatorParams, mon: HealthMonitor, t: float, fx: float, fy: float,
             fz: float, wx: float, wy: float, wz: float, mag) -> bool | None:
        """Add one frame; returns None while the window is not done, else whether it
        aligns with a magnetometer heading (True) or without one (False)."""
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        static = (abs(fn - p.gravity_m_s2) < p.align_accel_tolerance_m_s2
                  and wx * wx + wy * wy + wz * wz < p.align_gyro_max_rad_s ** 2)
        if not static:
            if self.n_f:
                mon.count("align_restart")
            self.clear()
            return None
        if self.t0_s is None:
            self.t0_s = t
        self.n_f += 1
        self.f_x += fx
        self.f_y += fy
        self.f_z += fz
        self.w_x += wx
        self.w_y += wy
        self.w_z += wz
        self.ww_x += wx * wx
        self.ww_y += wy * wy
        self.ww_z += wz * wz
        if mag is not None:
            self.n_m += 1
            self.m_x += mag[0]
            self.m_y += mag[1]
            self.m_z += mag[2]
        elapsed = t - self.t0_s
        if elapsed >= p.align_time_s and self.n_m > 0:
            return True
        if elapsed >= max(p.align_mag_timeout_s, p.align_time_s) and self.n_m == 0:
            return False
        return None

    def attitude(self, p: EstimatorParams, with_mag: bool) -> tuple:
        """(q_ned_b, roll, pitch, yaw) of the window: the mean specific force is −g along
        body z; the mean field, levelled by roll and pitch, gives the heading."""
        n = self.n_f
        fx, fy, fz = self.f_x / n, self.f_y / n, self.f_z / n
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.sqrt(fy * fy + fz * fz))
        yaw = 0.0
        if with_mag:
            n_m = self.n_m
            mb = (self.m_x / n_m, self.m_y / n_m, self.m_z / n_m)
            R = dcm_from_quat(*quat_from_euler(roll, pitch, 0.0))
            ml_x = R[0] * mb[0] + R[1] * mb[1] + R[2] * mb[2]
            ml_y = R[3] * mb[0] + R[4] * mb[1] + R[5] * mb[2]
            yaw = p.mag_declination_rad - math.atan2(ml_y, ml_x)
        return quat_from_euler(roll, pitch, yaw), roll, pitch, yaw

    def gyro_bias(self, p: EstimatorParams, mon: HealthMonitor,
                  t: float) -> tuple[list[float], float]:
        """Gyro bias and its 1σ from the static alignment window, or (0, prior) if it moved.

        At rest the gyro reads its bias plus white noise (the earth's rate, 7e-5 rad/s at
        most, is below the noise of a MEMS gyro and not modelled): the window mean
        estimates the bias with 1σ = N_g / √T.  It is used only if the window really was
        still: every axis's sample spread within ``align_gyro_still_factor`` × the noise
        per sample and the mean within 3σ of the bias prior; otherwise a slow rotation
        (a vehicle carried by hand) would be taken for bias, and the prior is kept.
        """
        n = self.n_f
        T = t - self.t0_s
        if n < 10 or T <= 0.0:
            return [0.0, 0.0, 0.0], p.init_gyro_bias_sigma_rad_s
        dt = T / max(n - 1, 1)
        noise = p.gyro_noise_rad_s_rthz / math.sqrt(dt)            # 1σ per sample
        mean = [self.w_x / n, self.w_y / n, self.w_z / n]
        for i, sq in enumerate((self.ww_x, self.ww_y, self.ww_z)):
            var = max(sq / n - mean[i] * mean[i], 0.0)
            if (var > (p.align_gyro_still_factor * noise) ** 2
                    or abs(mean[i]) > 3.0 * p.init_gyro_bias_sigma_rad_s):
                mon.count("align_gyro_not_still")
                return [0.0, 0.0, 0.0], p.init_gyro_bias_sigma_rad_s
        sigma = p.gyro_noise_rad_s_rthz / math.sqrt(T)
        return mean, min(sigma, p.init_gyro_bias_sigma_rad_s)
