"""Rotor speeds for the controller from the noisy rotor-speed sensor (EKF mode).

RAW_RPM carries 1 % noise (MODEL.md §9): about 3.6 rad/s at hover, which the
LQR's rotor-speed gains would turn into a 0.16 V jitter on every motor.  Each
rotor gets a one-state Kalman filter whose prediction is the motor + rotor
model linearized at hover (from the design: Ω̇ = a (Ω − Ω_h) + b (u − u_h),
a ≈ −8.3 1/s, b ≈ 535 rad/s²/V, the 120 ms time constant), corrected by each
measurement.  The prediction carries the fast part, so the filter is smooth
without lagging the commanded response.
"""

from __future__ import annotations

import math

import numpy as np

from .linearize import C_OMEGA


class RotorSpeedFilter:
    """Per-rotor steady-state Kalman filter; ``gain`` is its steady Kalman gain."""

    def __init__(self, schedule, gain: float = 0.08):
        i = int(np.argmin(np.abs(schedule.speeds)))
        j = int(np.argmin(np.abs(schedule.climbs)))
        A, B = schedule.A[i, j], schedule.B[i, j]
        self.a = np.array([A[C_OMEGA + k, C_OMEGA + k] for k in range(4)])
        self.b = np.array([B[C_OMEGA + k, k] for k in range(4)])
        self.omega_h = np.array(schedule.omega[i, j], dtype=float)
        self.u_h = np.array(schedule.voltage[i, j], dtype=float)
        self.gain = gain
        self.estimate = None

    def predict(self, u: np.ndarray, dt: float) -> None:
        """Advance with the voltages applied over the last frame (exact first-order step)."""
        if self.estimate is None:
            return
        x = self.estimate - self.omega_h
        e = np.exp(self.a * dt)
        forced = self.b * (np.asarray(u) - self.u_h)
        x = e * x + (e - 1.0) / self.a * forced
        self.estimate = np.maximum(self.omega_h + x, 0.0)

    def correct(self, index: int, measured: float) -> None:
        if not (0 <= index < 4 and math.isfinite(measured)):
            return
        if self.estimate is None:
            self.estimate = np.full(4, np.nan)
        if not math.isfinite(self.estimate[index]):
            self.estimate[index] = measured
        else:
            self.estimate[index] += self.gain * (measured - self.estimate[index])

    def value(self) -> np.ndarray | None:
        if self.estimate is None or not np.all(np.isfinite(self.estimate)):
            return None
        return self.estimate
