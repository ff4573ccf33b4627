"""Wind model: steady wind, Dryden turbulence (MIL-F-8785C), discrete gusts.

docs/model.md §9 and the paper's §4.5.  Every expected number below is written out
by hand (or from a closed form) rather than produced by the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg, signal

from sitl.wind import Gust, WindModel, dryden_parameters, dryden_step_gains

SQ3 = math.sqrt(3.0)
# Output row of the normalised second-order Dryden filter, and its stationary
# state covariance (from the module's state-space choice; checked below against
# the transfer function itself).
C_2 = np.array([(1.0 - SQ3) / math.sqrt(2.0), math.sqrt(1.5)])
P_2 = np.array([[0.5, 0.5], [0.5, 1.0]])


def run(model: WindModel, steps: int, height_m: float, v_ned, t0: float = 0.0) -> np.ndarray:
    """(steps, 3) array of the wind NED returned by consecutive updates."""
    dt = model.dt
    upd = model.update
    out = [upd(t0 + k * dt, height_m, v_ned) for k in range(steps)]
    return np.asarray(out)


def autocorr(x: np.ndarray, lag: int) -> float:
    """Sample autocorrelation of a zero-mean series at ``lag`` samples."""
    return float(np.dot(x[:-lag], x[lag:]) / (len(x) - lag) / np.mean(x * x))


def r_first(tau, T):
    """Autocorrelation of H_u's output over sigma^2: exp(-tau/T)."""
    return math.exp(-tau / T)


def r_second(tau, T):
    """Autocorrelation of H_v's (H_w's) output over sigma^2: (1 - tau/(2T)) exp(-tau/T)."""
    return (1.0 - tau / (2.0 * T)) * math.exp(-tau / T)


# --- steady wind ---------------------------------------------------------------------------

@pytest.mark.parametrize("from_deg, expected", [
    (0.0, (-8.0, 0.0, 0.0)),        # from the north: blows toward the south
    (90.0, (0.0, -8.0, 0.0)),       # from the east: toward the west
    (180.0, (8.0, 0.0, 0.0)),
    (270.0, (0.0, 8.0, 0.0)),
    (-90.0, (0.0, 8.0, 0.0)),       # same as 270
    (45.0, (-8.0 / math.sqrt(2.0), -8.0 / math.sqrt(2.0), 0.0)),
    (120.0, (4.0, -8.0 * math.sqrt(3.0) / 2.0, 0.0)),
])
def test_steady_wind_components(from_deg, expected):
    m = WindModel(np.random.default_rng(0), 1e-3)
    m.set_steady(8.0, from_deg)
    w = m.update(0.0, 10.0, (0.0, 0.0, 0.0))
    assert w == pytest.approx(expected, abs=1e-12)
    assert m.mean_ned == pytest.approx(expected, abs=1e-12)


def test_steady_wind_cardinal_directions_are_exact():
    m = WindModel(np.random.default_rng(0), 1e-3)
    m.set_steady(5.0, 90.0, down_m_s=-0.7)          # from the east, 0.7 m/s updraft
    assert m.update(0.0, 10.0, (0.0, 0.0, 0.0)) == (0.0, -5.0, -0.7)


def test_turbulence_off_gives_exactly_the_steady_wind_and_draws_nothing():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    m = WindModel(rng, 1e-3)
    m.set_steady(6.0, 30.0, 0.2)
    m.set_turbulence(0.0)
    expected = m.mean_ned
    for k in range(2000):
        assert m.update(k * 1e-3, 5.0 + k, (k * 0.01, -3.0, 1.0)) == expected
    assert m.turbulence_ned == (0.0, 0.0, 0.0)
    assert rng.bit_generator.state == state


def test_turbulence_switched_off_again_returns_exactly_the_steady_wind():
    m = WindModel(np.random.default_rng(3), 1e-3)
    m.set_steady(6.0, 30.0)
    m.set_turbulence(10.0)
    w = m.update(0.0, 10.0, (0.0, 0.0, 0.0))
    assert w != m.mean_ned
    m.set_turbulence(0.0)
    assert m.update(1e-3, 10.0, (0.0, 0.0, 0.0)) == m.mean_ned
    assert m.turbulence_ned == (0.0, 0.0, 0.0)


# --- discrete gusts --------------------------------------------------------------------------

def test_sdg_profile_shape():
    # A = 4 m/s from the east (blows toward -E), rise 2 s, hold 3 s, start at 1 s.
    g = Gust(amplitude_m_s=4.0, from_deg=90.0, rise_s=2.0, hold_s=3.0, start_s=1.0)
    m = WindModel(np.random.default_rng(0), 1e-3)
    m.add_gust(g)
    expected_east = {
        0.0: 0.0, 1.0: 0.0,                   # before and at t0
        1.5: -2.0 * (1 - math.cos(math.pi * 0.25)),   # (A/2)(1 - cos(pi/4)) = 0.5858
        2.0: -2.0,                            # t0 + t_r/2: A/2
        3.0: -4.0,                            # t0 + t_r: A
        4.5: -4.0, 6.0: -4.0,                 # held to t0 + t_r + hold
        7.0: -2.0,                            # half way down the mirror ramp
        8.0: 0.0, 20.0: 0.0,                  # released
    }
    for t, e in expected_east.items():
        w = m.update(t, 10.0, (0.0, 0.0, 0.0))
        assert w[0] == pytest.approx(0.0, abs=1e-12), t
        assert w[1] == pytest.approx(e, abs=1e-12), t
        assert w[2] == 0.0
        assert m.gust_ned == w
        assert g.ned(t) == pytest.approx(w, abs=1e-12)
    assert g.end_s == 8.0
    assert -2.0 * (1 - math.cos(math.pi * 0.25)) == pytest.approx(-0.585786, abs=1e-6)


def test_sdg_without_release_is_held_and_vertical_component():
    g = Gust(amplitude_m_s=3.0, from_deg=180.0, rise_s=1.0, hold_s=0.0, start_s=0.0,
             release=False, down_m_s=-1.0)        # from the south with a 1 m/s updraft
    assert g.end_s == math.inf
    assert g.ned(0.5) == pytest.approx((1.5, 0.0, -0.5), abs=1e-12)
    for t in (1.0, 2.0, 1000.0):
        assert g.ned(t) == pytest.approx((3.0, 0.0, -1.0), abs=1e-12)


def test_paper_hover_gust_as_two_gusts_or_one():
    # Paper §4.5: 3.5 m/s along +X and 3 m/s along +Y with a 5 s rise time.
    t0, rise = 2.0, 5.0
    two = WindModel(np.random.default_rng(0), 1e-3)
    two.set_steady(0.0, 0.0)
    two.add_gust(Gust.from_ned(3.5, 0.0, 0.0, rise, 10.0, t0))
    two.add_gust(Gust.from_ned(0.0, 3.0, 0.0, rise, 10.0, t0))
    one_gust = Gust.from_ned(3.5, 3.0, 0.0, rise, 10.0, t0)
    # |(3.5, 3)| = 4.6098 m/s, blowing toward 40.60 deg, i.e. from 220.60 deg.
    assert one_gust.amplitude_m_s == pytest.approx(4.60977, abs=1e-5)
    assert one_gust.from_deg == pytest.approx(220.601, abs=1e-3)
    one = WindModel(np.random.default_rng(0), 1e-3)
    one.add_gust(one_gust)
    at = {t0: (0.0, 0.0), t0 + rise / 2: (1.75, 1.5), t0 + rise: (3.5, 3.0),
          t0 + rise + 10.0: (3.5, 3.0), t0 + 2 * rise + 10.0: (0.0, 0.0)}
    for t, (n, e) in at.items():
        w2 = two.update(t, 10.0, (0.0, 0.0, 0.0))
        w1 = one.update(t, 10.0, (0.0, 0.0, 0.0))
        assert w2 == pytest.approx((n, e, 0.0), abs=1e-12)
        assert w1 == pytest.approx((n, e, 0.0), abs=1e-12)
    two.clear_gusts()
    assert two.update(t0 + rise, 10.0, (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("ned", [(3.5, 0.0, 0.0), (0.0, -3.0, 0.5), (-1.0, -2.0, 0.0),
                                 (2.0, 2.0, -1.0), (0.0, 0.0, 2.0)])
def test_gust_from_ned_round_trip(ned):
    g = Gust.from_ned(*ned, rise_s=1.0, hold_s=1.0, start_s=0.0)
    assert g.peak_ned == pytest.approx(ned, abs=1e-12)
    assert 0.0 <= g.from_deg < 360.0


def test_gust_from_north_blows_south():
    g = Gust(2.0, 0.0, 1.0, 0.0, 0.0, release=False)
    assert g.peak_ned == (-2.0, 0.0, 0.0)
    assert Gust.from_ned(-2.0, 0.0, 0.0, 1.0, 0.0, 0.0).from_deg == 0.0


# --- Dryden parameters --------------------------------------------------------------------

def test_dryden_parameters_at_10_m_agl():
    # By hand, h = 10 m, W20 = 10 m/s:
    #   h_ft = 10/0.3048 = 32.8084 ft, d = 0.177 + 0.000823*32.8084 = 0.2040013
    #   sigma_w = 0.1*10 = 1.0 m/s
    #   d^0.4 = exp(0.4 ln 0.2040013) = exp(-0.6358515) = 0.5294844 -> sigma_u = 1.888630 m/s
    #   d^1.2 = 0.5294844^3 = 0.1484429 -> L_u = 32.8084/0.1484429 ft = 221.017 ft = 67.3660 m
    #   L_w = h_ft = 32.8084 ft = 10.0 m
    p = dryden_parameters(10.0, 10.0)
    assert p.sigma_w_m_s == pytest.approx(1.0, rel=1e-12)
    assert p.sigma_u_m_s == pytest.approx(1.888630, rel=2e-6)
    assert p.sigma_v_m_s == p.sigma_u_m_s
    assert p.L_u_m == pytest.approx(67.3660, rel=2e-6)
    assert p.L_v_m == p.L_u_m
    assert p.L_w_m == pytest.approx(10.0, rel=1e-12)


@pytest.mark.parametrize("height_m", [-2.0, 0.0, 3.0, 3.048])
def test_dryden_parameters_below_10_ft_hold_the_10_ft_values(height_m):
    # h_ft = 10: d = 0.177 + 0.00823 = 0.18523; d^0.4 = 0.509430, d^1.2 = 0.132209
    # sigma_u = 2.0/0.509430 = 3.925956 (W20 = 20), L_u = 10 ft/0.132209 = 75.638 ft = 23.0548 m
    p = dryden_parameters(height_m, 20.0)
    assert p.sigma_w_m_s == pytest.approx(2.0)
    assert p.sigma_u_m_s == pytest.approx(3.925956, rel=2e-6)
    assert p.L_u_m == pytest.approx(23.0548, rel=2e-6)
    assert p.L_w_m == pytest.approx(3.048, rel=1e-12)


@pytest.mark.parametrize("height_m", [304.8, 500.0, 5000.0])
def test_dryden_parameters_above_1000_ft_hold_the_1000_ft_values(height_m):
    # h_ft = 1000: d = 0.177 + 0.823 = 1, so sigma_u = sigma_w and L_u = L_w = 1000 ft.
    p = dryden_parameters(height_m, 15.0)
    assert p.sigma_u_m_s == pytest.approx(1.5, rel=1e-12)
    assert p.sigma_w_m_s == pytest.approx(1.5, rel=1e-12)
    assert p.L_u_m == pytest.approx(304.8, rel=1e-12)
    assert p.L_w_m == pytest.approx(304.8, rel=1e-12)


# --- exactness of the discretisation ------------------------------------------------------

@pytest.mark.parametrize("lambda_dt", [1e-9, 7.4e-6, 1e-3, 4.9e-3, 5.1e-3, 0.033, 0.3, 2.0, 40.0])
def test_discrete_gains_preserve_the_stationary_covariance(lambda_dt):
    g = dryden_step_gains(lambda_dt)
    eps = np.finfo(float).eps                    # 2.2e−16
    assert g.a == pytest.approx(math.exp(-lambda_dt), rel=1e-15)       # one exp: ≤ 4.5 ε
    # first order: g22 = √(1 − a²) and the check's own a² + g22²: about four roundings of
    # terms ≤ 1, so ≤ 4 ε.  (The old 2e−16 was below one ulp of 1.0: luck.)  A gain off
    # by one part in 1e12, far below anything physical, still fails it.
    assert g.a ** 2 + g.g22 ** 2 == pytest.approx(1.0, abs=4 * eps)
    phi = g.a * np.array([[1.0, lambda_dt], [0.0, 1.0]])
    G = np.array([[g.g11, g.g21], [0.0, g.g22]])
    # second order: φ P φᵀ + G Gᵀ − P with entries ≤ 1 (P_2): each entry sums ≤ 6 products,
    # ≤ 8 roundings, so ≤ 8 ε; ×2 → 16 ε = 3.6e−15 (was 4e−16, under 2 ulps: luck)
    assert np.max(np.abs(phi @ P_2 @ phi.T + G @ G.T - P_2)) < 16 * eps
    assert C_2 @ P_2 @ C_2 == pytest.approx(1.0, abs=1e-15)            # 3 products: ≤ 4.5 ε


def test_discrete_noise_covariance_matches_a_50_digit_reference():
    """G G^T = Q_d element by element, to 1e-13 relative, over 11 decades of lambda Dt.

    Q_d = [[f2/4, f1/2], [f1/2, f0]] with f0 = 1 - e^-u, f1 = 1 - e^-u (1 + u),
    f2 = 2 - e^-u (2 + 2u + u^2), u = 2 lambda Dt, evaluated with 50 digits
    (in double precision these cancel catastrophically for small u).
    """
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 50
    worst = 0.0
    for e in np.geomspace(1e-10, 30.0, 300):
        u = mp.mpf(2.0 * float(e))
        x = mp.e ** (-u)
        q = (((2 - x * (2 + 2 * u + u * u)) / 4), (1 - x * (1 + u)) / 2, 1 - x)
        g = dryden_step_gains(float(e))
        got = (g.g11 ** 2 + g.g21 ** 2, g.g21 * g.g22, g.g22 ** 2)
        worst = max(worst, max(float(abs(mp.mpf(a) / b - 1)) for a, b in zip(got, q)))
    # 1e−13 = 450 ε: the cancellation-free forms lose a few ulps per operation; the naive
    # 1 − e^(−u) loses ~ε/u relative, 1e−6 at u = 2e−10, and fails by 1e7
    assert worst < 1e-13


@pytest.mark.parametrize("dt", [1e-3, 4e-3, 0.1])
@pytest.mark.parametrize("v_m_s", [0.5, 30.0])
def test_discrete_process_is_the_continuous_dryden_process_sampled(dt, v_m_s):
    """Output autocovariance of the stepped filters = the 8785C closed form at k dt.

    And, independently of the module's state choice, H_v built from its transfer
    function and discretised exactly (Van Loan) with input PSD pi has variance
    sigma_v^2 for every dt.
    """
    p = dryden_parameters(10.0, 10.0)
    for L in (p.L_v_m, p.L_w_m):
        T = L / v_m_s
        e = dt / T
        g = dryden_step_gains(e)
        phi = g.a * np.array([[1.0, e], [0.0, 1.0]])
        for k in (0, 1, 7, 250):
            r = C_2 @ np.linalg.matrix_power(phi, k) @ P_2 @ C_2
            assert r == pytest.approx(r_second(k * dt, T), abs=1e-12)
            assert g.a ** k == pytest.approx(r_first(k * dt, T), rel=1e-12)
    sigma, L = p.sigma_v_m_s, p.L_v_m
    T = L / v_m_s
    K = sigma * math.sqrt(L / (math.pi * v_m_s))
    A, B, C, D = signal.tf2ss([K * SQ3 * T, K], [T * T, 2 * T, 1.0])
    n = A.shape[0]
    M = np.block([[-A, B @ B.T * math.pi], [np.zeros((n, n)), A.T]]) * dt
    F = linalg.expm(M)
    phi_c = F[n:, n:].T
    Qd = phi_c @ F[:n, n:]
    P = linalg.solve_discrete_lyapunov(phi_c, Qd)
    assert (C @ P @ C.T).item() == pytest.approx(sigma ** 2, rel=1e-6)


# --- turbulence statistics -------------------------------------------------------------------

@pytest.fixture(scope="module")
def long_run_10m():
    """25 000 s at 10 m AGL, W20 = 10 m/s, V = 30 m/s, dt = 0.1 s (exact at any dt).

    No steady wind, so the mean-wind axes are the default: u_g north, v_g east.
    """
    m = WindModel(np.random.default_rng(20140301), 0.1)
    m.set_turbulence(10.0)
    return run(m, 250_000, 10.0, (30.0, 0.0, 0.0))


def test_long_run_sample_sigma_matches_8785c(long_run_10m):
    # sigma_u = sigma_v = 1.888630, sigma_w = 1.0 (see test_dryden_parameters_at_10_m_agl).
    # Standard error of the sample sigma over 25 000 s: u 0.7 %, v 0.5 %, w 0.2 %.
    s = long_run_10m.std(axis=0)
    assert s[0] == pytest.approx(1.888630, rel=0.03)
    assert s[1] == pytest.approx(1.888630, rel=0.03)
    assert s[2] == pytest.approx(1.0, rel=0.02)
    assert np.abs(long_run_10m.mean(axis=0)).max() < 0.1


def test_correlation_follows_L_over_V(long_run_10m):
    dt = 0.1
    T_u = 67.3660 / 30.0          # 2.2455 s
    T_w = 10.0 / 30.0             # 0.3333 s
    u, v, w = long_run_10m.T
    # u_g is first order: the lag-one correlation exp(-dt/T_u) gives T_u back.
    T_fit = -dt / math.log(autocorr(u, 1))
    assert T_fit == pytest.approx(T_u, rel=0.06)
    # Correlation at a lag of about T_u: exp(-2.2/2.2455) = 0.375 for u_g;
    # v_g has the second-order shape, (1 - 2.2/4.491) exp(-0.980) = 0.191.
    assert autocorr(u, 22) == pytest.approx(r_first(2.2, T_u), abs=0.06)
    assert autocorr(v, 22) == pytest.approx(r_second(2.2, T_u), abs=0.06)
    # w_g with L_w = 10 m: (1 - 0.3/0.6667) exp(-0.9) = 0.2236 at 0.3 s, 0 at 2T_w.
    assert autocorr(w, 3) == pytest.approx(0.2236, abs=0.03)
    assert autocorr(w, 7) == pytest.approx(r_second(0.7, T_w), abs=0.03)   # -0.0487
    assert r_second(0.7, T_w) < 0.0


def test_sigma_is_independent_of_dt_1ms_vs_4ms():
    # 500 s each at 10 ft AGL (L_u = 23.05 m, L_w = 3.048 m), W20 = 10 m/s:
    # sigma_u = sigma_v = 1.0/0.509430 = 1.962978, sigma_w = 1.0.  V = 100 m/s
    # shortens T_u to 0.23 s and T_w to 0.03 s so that 500 s hold ~2000 and
    # ~15000 correlation times (standard error of the sample sigma: u 1.5 %,
    # v 1.2 %, w 0.4 %).
    sig = {}
    for dt in (1e-3, 4e-3):
        m = WindModel(np.random.default_rng(7), dt)
        m.set_turbulence(10.0)
        x = run(m, int(round(500.0 / dt)), 3.0, (0.0, 100.0, 0.0))
        sig[dt] = x.std(axis=0)
        assert sig[dt][0] == pytest.approx(1.962978, rel=0.05)
        assert sig[dt][1] == pytest.approx(1.962978, rel=0.05)
        assert sig[dt][2] == pytest.approx(1.0, rel=0.02)
        # Same correlation in time, not in samples: w_g at 0.03 s is
        # (1 - 0.03/0.06096) exp(-0.984) = 0.190.
        lag = int(round(0.03 / dt))
        assert autocorr(x[:, 2], lag) == pytest.approx(r_second(0.03, 3.048 / 100.0), abs=0.03)
    assert sig[1e-3] == pytest.approx(sig[4e-3], rel=0.06)


def test_mean_wind_axes():
    """u_g lies along the steady wind, v_g 90 deg to its right, w_g down.

    With the same seed and the same airspeed, a wind from the east (blowing
    west) rotates the default (north, east) axes: N' = E, E' = -N.
    """
    a = WindModel(np.random.default_rng(11), 4e-3)
    a.set_turbulence(8.0)
    b = WindModel(np.random.default_rng(11), 4e-3)
    b.set_steady(5.0, 90.0)
    b.set_turbulence(8.0)
    for k in range(3000):
        a.update(k * 4e-3, 20.0, (5.0, 0.0, 0.0))           # |v - 0| = 5 m/s
        b.update(k * 4e-3, 20.0, (0.0, -10.0, 0.0))         # |v - (0, -5, 0)| = 5 m/s
        ta, tb = a.turbulence_ned, b.turbulence_ned
        assert tb == (ta[1], -ta[0], ta[2])
    # From 225 deg the air blows toward the north-east: u_g along (r, r), v_g along (-r, r).
    r = math.sqrt(0.5)
    a = WindModel(np.random.default_rng(11), 4e-3)
    a.set_turbulence(8.0)
    c = WindModel(np.random.default_rng(11), 4e-3)
    c.set_steady(5.0, 225.0)
    c.set_turbulence(8.0)
    for k in range(300):
        a.update(k * 4e-3, 20.0, (5.0, 0.0, 0.0))
        c.update(k * 4e-3, 20.0, (10.0 * r, 10.0 * r, 0.0))   # |v - 5 (r, r, 0)| = 5 m/s
        (u, v, w), tc = a.turbulence_ned, c.turbulence_ned
        assert tc == pytest.approx((r * u - r * v, r * u + r * v, w), abs=1e-12)


def test_hover_uses_the_airspeed_floor():
    m = WindModel(np.random.default_rng(1), 1e-3)
    m.set_steady(2.0, 0.0)
    m.set_turbulence(5.0)
    m.update(0.0, 10.0, (-2.0, 0.0, 0.0))                  # moving with the air: V = 0
    assert m.airspeed_m_s == 0.5
    m.update(1e-3, 10.0, (1.0, 0.0, 0.0))                  # 3 m/s through the air
    assert m.airspeed_m_s == pytest.approx(3.0)


def test_same_seed_same_winds_bit_for_bit_and_other_seed_differs():
    def series(seed):
        m = WindModel(np.random.default_rng(seed), 1e-3)
        m.set_steady(4.0, 200.0, 0.1)
        m.set_turbulence(12.0)
        m.add_gust(Gust.from_ned(1.0, -2.0, 0.3, 0.5, 0.5, 1.0))
        # 3000 steps cross two blocks of 1024 steps of random numbers.
        return [m.update(k * 1e-3, 1.0 + 0.01 * k, (3.0, 1.0, -0.5 + 1e-4 * k))
                for k in range(3000)]
    assert series(42) == series(42)
    assert series(42) != series(43)


def test_height_sets_the_intensity():
    # Same seed, same normalised states: sigma scales the output.  At 1000 ft
    # sigma_u = sigma_w = 0.1 W20; at 10 m sigma_u/sigma_w = 1.888630.
    lo = WindModel(np.random.default_rng(5), 1e-3)
    hi = WindModel(np.random.default_rng(5), 1e-3)
    for m in (lo, hi):
        m.set_turbulence(10.0)
    # V = 0.5 m/s (floor) makes both lengths' steps tiny, so the states barely move.
    lo.update(0.0, 10.0, (0.0, 0.0, 0.0))
    hi.update(0.0, 400.0, (0.0, 0.0, 0.0))
    lo_u, _, lo_w = lo.turbulence_ned
    hi_u, _, hi_w = hi.turbulence_ned
    assert lo_u / hi_u == pytest.approx(1.888630, rel=0.01)
    assert lo_w / hi_w == pytest.approx(1.0, rel=0.05)


# --- input validation ---------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, name", [
    (dict(amplitude_m_s=-1.0), "amplitude_m_s"),
    (dict(amplitude_m_s=math.nan), "amplitude_m_s"),
    (dict(from_deg=math.inf), "from_deg"),
    (dict(rise_s=0.0), "rise_s"),
    (dict(rise_s=-1.0), "rise_s"),
    (dict(hold_s=-0.1), "hold_s"),
    (dict(start_s=math.nan), "start_s"),
    (dict(down_m_s="up"), "down_m_s"),
    (dict(release=1), "release"),
])
def test_gust_rejects_bad_values(kwargs, name):
    args = dict(amplitude_m_s=1.0, from_deg=0.0, rise_s=1.0, hold_s=1.0, start_s=0.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        Gust(**args)


def test_gust_accepts_infinite_hold():
    assert Gust(1.0, 0.0, 1.0, math.inf, 0.0).end_s == math.inf


def test_wind_model_rejects_bad_values():
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match="rng"):
        WindModel(np.random.RandomState(0), 1e-3)
    for dt in (0.0, -1e-3, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            WindModel(rng, dt)
    m = WindModel(rng, 1e-3)
    with pytest.raises(ValueError, match="speed_m_s"):
        m.set_steady(-1.0, 0.0)
    with pytest.raises(ValueError, match="from_deg"):
        m.set_steady(1.0, math.nan)
    with pytest.raises(ValueError, match="down_m_s"):
        m.set_steady(1.0, 0.0, math.inf)
    with pytest.raises(ValueError, match="w20_m_s"):
        m.set_turbulence(-0.1)
    with pytest.raises(ValueError, match="w20_m_s"):
        m.set_turbulence(math.nan)
    with pytest.raises(ValueError, match="gust"):
        m.add_gust((1.0, 0.0, 1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="lambda_dt"):
        dryden_step_gains(0.0)
    with pytest.raises(ValueError, match="w20_m_s"):
        dryden_parameters(10.0, -1.0)
