"""The EKF mode's rotor-speed filter (autopilot.rotor_filter): the model prediction is the
motor + rotor linearization of the design, so it tracks a commanded step without lag and
smooths the 1 % RAW_RPM noise to the steady Kalman filter's figure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.rotor_filter import RotorSpeedFilter
from autopilot.schedule import design_schedule

DT = 0.004


@pytest.fixture(scope="module")
def schedule():
    return design_schedule()


def linear_rotor(f: RotorSpeedFilter, omega, u):
    """One frame of the filter's own model, exactly discretised: the 'true' rotor."""
    out = []
    for k in range(4):
        a, b = f.a[k], f.b[k]
        e = math.exp(a * DT)
        out.append(f.omega_h[k] + e * (omega[k] - f.omega_h[k])
                   + (e - 1.0) / a * b * (u[k] - f.u_h[k]))
    return out


def test_needs_every_rotor_once_then_tracks_a_step_without_lag(schedule):
    f = RotorSpeedFilter(schedule)
    assert -9.0 < f.a[0] < -7.5 and 500.0 < f.b[0] < 570.0       # docs/model.md §7.15: −8.30, 535.3
    for k in range(3):
        f.correct(k, f.omega_h[k])
        assert f.value() is None                                  # rotor 4 not seen yet
    f.correct(3, f.omega_h[3])
    omega = list(f.omega_h)
    u = [uh + 0.5 for uh in f.u_h]                                # +0.5 V on every motor
    for _ in range(250):                                          # 1 s: the rotors speed up
        f.predict(np.array(u), DT)
        omega = linear_rotor(f, omega, u)
        for k in range(4):
            f.correct(k, omega[k])
    assert omega[0] - f.omega_h[0] > 25.0                         # a real step (≈ 32 rad/s)
    np.testing.assert_allclose(f.value(), omega, rtol=1e-12)


def test_smooths_one_percent_noise(schedule):
    rng = np.random.default_rng(7)
    f = RotorSpeedFilter(schedule)
    omega = list(f.omega_h)
    sigma = 0.01 * omega[0]
    errs = []
    for n in range(3000):
        u = [uh + 0.2 * math.sin(2 * math.pi * 0.5 * n * DT) for uh in f.u_h]
        f.predict(np.array(u), DT)
        omega = linear_rotor(f, omega, u)
        for k in range(4):
            f.correct(k, omega[k] + sigma * rng.standard_normal())
        if n > 250:
            errs.append(f.value()[0] - omega[0])
    # the model is exact, so the error obeys e = (1 − g) Φ e_prev + g n with the steady
    # gain g = 0.08 and Φ = exp(a Δt): std = g σ / sqrt(1 − ((1 − g) Φ)²) ≈ 0.175 σ
    g, phi = f.gain, math.exp(f.a[0] * DT)
    expected = g * sigma / math.sqrt(1.0 - ((1.0 - g) * phi) ** 2)
    assert 0.17 * sigma < expected < 0.18 * sigma
    assert np.std(errs) == pytest.approx(expected, rel=0.1)
    assert abs(np.mean(errs)) < 0.03 * sigma


def test_bad_measurements_are_ignored(schedule):
    f = RotorSpeedFilter(schedule)
    f.correct(5, 300.0)
    f.correct(0, math.nan)
    assert f.estimate is None
    for k in range(4):
        f.correct(k, 360.0)
    f.correct(1, math.inf)
    np.testing.assert_array_equal(f.value(), [360.0] * 4)


def test_reads_zero_with_the_motors_off(schedule):
    """Disarmed (0 V) with a stopped rotor read as 0 rpm: the estimate is 0 (issue 19: the
    hover linearization had it settle at 20 rad/s, 191 rpm in ESC_TELEMETRY)."""
    f = RotorSpeedFilter(schedule)
    for j in range(4):
        f.correct(j, 0.0)
    for _ in range(2500):                                  # 10 s of frames
        f.predict([0.0] * 4, DT)
        for j in range(4):
            f.correct(j, 0.0)
    assert np.all(f.value() == 0.0)
    # spinning down from hover with 0 V: decays to 0 (no floor above it)
    g = RotorSpeedFilter(schedule)
    for j in range(4):
        g.correct(j, g.omega_h[j])
    for _ in range(1000):                                  # 4 s = 33 time constants
        g.predict([0.0] * 4, DT)
    assert np.all(g.value() < 1e-6 * np.array(g.omega_h))
