"""Rotor speeds for the controller from the noisy rotor-speed sensor (EKF mode).

RAW_RPM carries 1 % noise (docs/model.md §9): about 3.6 rad/s at hover, which the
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

from .control_state import C_OMEGA


class RotorSpeedFilter:
    """Per-rotor steady-state Kalman filter; ``gain`` is its steady Kalman gain."""

    def __init__(self, schedule, gain: float = 0.08):
        i = int(np.argmin(np.abs(schedule.speeds)))
        j = int(np.argmin(np.abs(schedule.climbs)))
        A, B = schedule.A[i, j], schedule.B[i, j]
        # plain floats: the filter runs on every RAW_RPM, four times a frame
        self.a = [float(A[C_OMEGA + k, C_OMEGA + k]) for k in range(4)]
        self.b = [float(B[C_OMEGA + k, k]) for k in range(4)]
        self.omega_h = [float(w) for w in schedule.omega[i, j]]
        self.u_h = [float(u) for u in schedule.voltage[i, j]]
        self.gain = gain
        self.estimate: list[float] | None = None

    def predict(self, u, dt: float) -> None:
        """Advance with the voltages applied over the last frame (exact first-order step)."""
        if self.estimate is None:
            return
        est = self.estimate
        for k, uk in enumerate(np.asarray(u, dtype=float).tolist()):
            a = self.a[k]
            e = math.exp(a * dt)
            if uk <= 0.0:
                # Motor off (disarmed): the rotor spins down towards 0.  The hover
                # linearization would predict Ω_h − (b/|a|)·u_h ≈ 70 rad/s at 0 V, and the
                # filter settled at a quarter of it against 0-rpm measurements (191 rpm
                # reported while disarmed); far from hover the linear model does not hold.
                est[k] = e * est[k]
                continue
            x = e * (est[k] - self.omega_h[k]) + (e - 1.0) / a * self.b[k] * (uk - self.u_h[k])
            est[k] = max(self.omega_h[k] + x, 0.0)

    def correct(self, index: int, measured: float) -> None:
        if not (0 <= index < 4 and math.isfinite(measured)):
            return
        if self.estimate is None:
            self.estimate = [math.nan] * 4
        est = self.estimate
        if not math.isfinite(est[index]):
            est[index] = measured
        else:
            est[index] += self.gain * (measured - est[index])

    def value(self) -> np.ndarray | None:
        if self.estimate is None or not math.isfinite(sum(self.estimate)):
            return None
        return np.array(self.estimate)
