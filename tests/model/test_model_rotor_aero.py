"""Rotor aerodynamics of one rotor: docs/model.md §3, the §6 sweep tables and §7 checks 8, 9, 10, 13.

Single-rotor loads come from the kernel ``rotor_loads`` through the ``loads``
fixture; the hub velocity (v_hub, body axes) sets V_c = −v_hub,z and V_ip.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model.rotor import (BLEND_SA, VRS_LINEAR, vrs_polynomial, w_axial, w_glauert,
                              w_induced)

# docs/model.md §3.3: Leishman's VRS polynomial
KAPPA, C1, C2, C3, C4 = 1.15, -1.125, -1.372, -1.718, -0.655


def _raw_eq20(z):
    return KAPPA + C1 * z + C2 * z ** 2 + C3 * z ** 3 + C4 * z ** 4


def _glauert_residual(w, x, z):
    return w * w * (x * x + (z + w) ** 2) - 1.0


# --- §3.2, §3.3: axial curve ------------------------------------------------------------

def test_raw_eq20_polynomial_is_not_used(printed):
    """§3.3, §7.8: raw P gives 1.150 at 0 and 1.176 at −2.

    The model normalises by κ and closes the gap at −2 with a linear term.
    """
    printed(vrs_polynomial(0.0), "1.150")
    printed(vrs_polynomial(-2.0), "1.176")
    printed(VRS_LINEAR, "0.022609")
    for z in (-0.5, -1.0, -1.5):
        # Horner against powers: terms ≤ 3.3 summed, ~8 roundings: ≤ 8 ε × 10 = 2e−14; ×50
        assert vrs_polynomial(z) == pytest.approx(_raw_eq20(z), abs=1e-12)
        expected = _raw_eq20(z) / KAPPA + 0.5 * z * (_raw_eq20(-2.0) / KAPPA - 1.0)
        assert w_axial(z) == pytest.approx(expected, abs=1e-12)
        assert abs(w_axial(z) - vrs_polynomial(z)) > 0.1       # e.g. 1.698 against 1.966 at −1


@pytest.mark.parametrize("z, w", [(1.0, "0.618"), (0.0, "1.000"), (-0.5, "1.336"),
                                  (-1.0, "1.698"), (-1.5, "1.925"), (-2.0, "1.000"),
                                  (-2.5, "0.500"), (-3.0, "0.382")])
def test_axial_w_table(printed, z, w):
    """§3.3: values of w_ax(z)."""
    printed(w_axial(z), w)


def test_axial_branches_are_momentum_theory():
    """§3.2: climb w = −z/2 + √(z²/4+1), windmill brake w = −z/2 − √(z²/4−1)."""
    for z in (0.3, 1.0, 4.0):
        # the same 4 operations (≤ 4 ε = 9e−16); the residual is a product of size 1: ~5 ε
        assert w_axial(z) == pytest.approx(-z / 2 + math.sqrt(z * z / 4 + 1), rel=1e-15)
        assert _glauert_residual(w_axial(z), 0.0, z) == pytest.approx(0.0, abs=1e-14)
    for z in (-2.2, -3.0, -6.0):
        assert w_axial(z) == pytest.approx(-z / 2 - math.sqrt(z * z / 4 - 1), rel=1e-15)
        assert w_axial(z) * (z + w_axial(z)) == pytest.approx(-1.0, abs=1e-12)  # the other root


def test_axial_curve_is_continuous_at_0_and_minus_2(printed):
    """§7.8: w_ax(0±) = 1 and w_ax(−2±) = 1, |jump| < 1e−6; the slopes differ (C0 only)."""
    eps = 1e-14
    # a continuous curve moves by slope × 1e−14 at 0, and by √(z²/4 − 1) ≈ √eps = 1e−7 at
    # the windmill branch's square-root point −2: 1e−6 is ×10 that; a jump is ≥ 0.15
    assert abs(w_axial(eps) - 1.0) < 1e-6 and abs(w_axial(-eps) - 1.0) < 1e-6
    assert abs(w_axial(-2.0 + eps) - 1.0) < 1e-6 and abs(w_axial(-2.0 - eps) - 1.0) < 1e-6
    h = 1e-6
    printed((w_axial(0.0) - w_axial(-h)) / h, "-0.967")          # slope at 0⁻
    printed((w_axial(h) - w_axial(0.0)) / h, "-0.5")             # slope at 0⁺


# --- §3.4: VRS/forward-flight blend -------------------------------------------------------

def test_blend_limits():
    """§3.4 properties 1, 2, 4: axial at x = 0, pure Glauert for x ≥ |z|, both 1 at (0, 0)."""
    for z in np.linspace(-4.0, -0.05, 80):
        assert w_induced(0.0, z) == w_axial(z)
        for x in (-z, -1.5 * z, 3.0 - z):
            assert w_induced(x, z) == w_glauert(x, z)
    for z in np.linspace(0.0, 3.0, 31):
        for x in (0.0, 0.5, 2.0):
            assert w_induced(x, z) == w_glauert(x, z)
    assert w_induced(0.0, 0.0) == pytest.approx(1.0, abs=1e-15)
    assert w_axial(0.0) == 1.0


def _max_neighbour_jump(h, x_max=2.0, z_lo=-3.0, z_hi=0.5):
    xs = np.arange(0.0, x_max + 1e-12, h)
    zs = np.arange(z_lo, z_hi + 1e-12, h)
    w = np.array([[w_induced(x, z) for z in zs] for x in xs])
    return max(np.max(np.abs(np.diff(w, axis=0))), np.max(np.abs(np.diff(w, axis=1))))


def test_blend_is_continuous_over_the_plane():
    """§3.4 property 4: w is continuous over (x, z).

    Refining the grid 4x shrinks the largest neighbour jump: by 2x at the
    square-root point (0, −2) of the windmill branch, by 4x where w is smooth.
    A jump (the raw Eq. 20 polynomial has 0.15 at z = 0 and 0.176 at −2) would
    not shrink at all.
    """
    coarse, fine = _max_neighbour_jump(0.02), _max_neighbour_jump(0.005)
    assert fine < 0.6 * coarse
    assert fine < 0.08                          # √0.005 ≈ 0.07 at the square-root point, ×1.1
    for x in (0.05, 0.2, 0.6, 1.5):             # across the blend's edges x/|z| = s_a and 1
        z_edges = (-x / BLEND_SA, -x)
        for z in z_edges:
            # continuous: |∂w/∂z| (≤ ~3/|z|) × 2e−12 |z| ≤ 6e−12, ×150; a jump at an edge is
            # |w_ax − w_G| ~ 1e−2
            assert abs(w_induced(x, z * (1 + 1e-12)) - w_induced(x, z * (1 - 1e-12))) < 1e-9


def test_glauert_solver_converges_where_a_first_bracket_failed():
    """§3.6 step 5 pitfall: x → 0 with z = −1e−23 once gave a 35 % thrust error."""
    for x, z in ((1e-30, -1e-23), (1e-12, -1e-23), (1e-8, 0.0), (50.0, -0.1), (0.2, -5.0)):
        w = w_glauert(x, z)
        # the solver stops at |g| < 1e−15 or a bracket < 1e−15 wide (sitl/model/rotor.py
        # w_glauert): |g| ≤ g'(w) × 1e−15 with g' = 2w(x² + s²) + 2w²s ≤ 1e2 here (x = 50)
        assert abs(_glauert_residual(w, x, z)) < 1e-12
    assert w_glauert(1e-30, -1e-23) == pytest.approx(1.0, abs=1e-12)


def _positive_roots(x, z):
    """Distinct simple positive roots of g(w) = w⁴ + 2z w³ + (z²+x²) w² − 1."""
    roots = np.roots([1.0, 2.0 * z, z * z + x * x, 0.0, -1.0])
    real = roots[np.abs(roots.imag) < 1e-6].real
    return [w for w in real if w > 0.0]


def test_glauert_root_is_unique_wherever_the_blend_uses_it():
    """§3.4 property 3 on the 81×121 grid x = 0..4, z = −4..2 (step 0.05): 317 points, none used.

    F(λ̃) is monotonic iff x² > z²/8, i.e. x/|z| > s_a = 1/(2√2), and the blend
    weight β is zero up to s_a.  The 317 points of docs/model.md have two or more
    transversal roots; at (0, −2) the climb-side root w = 1 is a double root
    (the VRS/windmill junction) and is not counted among them.
    """
    xs = np.linspace(0.0, 4.0, 81)
    zs = np.linspace(-4.0, 2.0, 121)
    multiple = []
    for x in xs:
        for z in zs:
            roots = _positive_roots(x, z)
            simple = [w for w in roots
                      if abs(4 * w ** 3 + 6 * z * w ** 2 + 2 * (z * z + x * x) * w) > 1e-6]
            if len(roots) > 1 and len(simple) > 1:
                multiple.append((x, z))
            if z < 0 and x / -z > BLEND_SA:
                assert len(roots) == 1
                assert w_glauert(x, z) == pytest.approx(roots[0], rel=1e-12)
            elif z >= 0:
                assert len(roots) == 1
    assert len(multiple) == 317
    assert all(z < 0 and x / -z <= BLEND_SA for x, z in multiple)
    assert BLEND_SA == pytest.approx(1.0 / (2.0 * math.sqrt(2.0)), rel=1e-15)


def test_induced_velocity_does_not_decrease_with_v_h():
    """§3.4 property 5: v_i = v_h w(X/v_h, Z/v_h) does not decrease with v_h.

    So the outer thrust root of §3.6 is unique.
    """
    v_hs = np.linspace(0.25, 8.0, 63)
    for X in np.arange(0.0, 10.01, 0.5):
        for Z in np.arange(-12.0, 8.01, 0.5):
            v_i = np.array([v * w_induced(X / v, Z / v) for v in v_hs])
            assert np.all(np.diff(v_i) >= -1e-12), (X, Z)


# --- §6 hover, §3.5-§3.8 ------------------------------------------------------------------

def test_hover_rotor(model, loads, omega_h, thrust_h, v_h, printed):
    """§6 hover per rotor: T_h, C_T, v_h, λ_h, Q, P_shaft, figure of merit, tip speed."""
    c = model.c
    hover = loads(c, -1.0, omega_h)
    tip = omega_h * c.R
    c_t = thrust_h / (1.225 * c.disk_area * tip ** 2)
    printed(omega_h, "361.09")
    printed(omega_h * 30.0 / math.pi, "3448")
    printed(tip, "54.2")
    printed(hover.thrust, "2.4525")
    printed(c.sigma, "0.1061")
    printed(c_t, "0.00965")
    printed(c_t / c.sigma, "0.091")
    printed(6.0 * c_t / c.sigma, "0.55")          # mean C_l
    printed(v_h, "3.763")
    printed(v_h / tip, "0.0695")
    printed(hover.v_i, "3.763")
    printed(hover.torque, "0.0395")
    printed(hover.torque * omega_h, "14.26")
    printed(thrust_h * v_h / (hover.torque * omega_h), "0.647")
    # the §3.5 dimensional BET form holds at the solution
    bet = 0.5 * 1.225 * c.disk_area * c.sigma * c.lift_slope
    t_bet = bet * (c.theta0 * tip ** 2 / 3 + c.theta_tw * tip ** 2 / 4 - tip * hover.v_i / 2)
    assert hover.thrust == pytest.approx(t_bet, rel=1e-12)
    assert c.theta0 == pytest.approx(0.35, abs=1e-15)


@pytest.mark.parametrize("z, t_ratio, vi_ratio", [
    (-3.0, "2.659", "2.48"), (-2.5, "2.085", "2.50"), (-2.0, "1.628", "2.42"),
    (-1.5, "1.336", "2.19"), (-1.0, "1.223", "1.79"), (-0.5, "1.115", "1.39"),
    (0.0, "1.000", "1.00"), (0.5, "0.804", "0.68"), (1.0, "0.563", "0.40"),
    (1.5, "0.276", "0.17"), (2.0, "-0.088", "0.00")])       # "0": T < 0, so v_i = 0 (§3.6 step 2)
def test_thrust_vs_climb_rate_at_hover_speed(model, loads, omega_h, thrust_h, v_h, printed,
                                             z, t_ratio, vi_ratio):
    """§6 table (and §7.9): T/T_h and v_i/v_h against V_c/v_h at constant Ω_h, axial flight."""
    out = loads(model.c, -1.0, omega_h, (0.0, 0.0, -z * v_h))
    printed(out.thrust / thrust_h, t_ratio)
    printed(out.v_i / v_h, vi_ratio)


def test_fixed_speed_sweep_is_continuous_and_stays_off_the_windmill_branch(
        model, loads, omega_h, thrust_h, v_h, printed):
    """§6, §7.8, §7.9: ΔV_c = 2.5e−4 v_h over −3..+2: largest step 3.1e−4 T_h (< 1e−3 T_h).

    The local z = V_c/v_h(T) stays above −1.84; thrust decreases monotonically in climb.
    """
    zs = np.arange(-3.0, 2.0 + 1e-9, 2.5e-4)
    outs = [loads(model.c, -1.0, omega_h, (0.0, 0.0, -z * v_h), t_guess=thrust_h) for z in zs]
    thrust = np.array([o.thrust for o in outs])
    step = np.max(np.abs(np.diff(thrust))) / thrust_h
    assert step < 1e-3
    printed(step, "3.1e-4")
    assert np.all(np.diff(thrust[zs > 0]) < 0)
    local_z = [z * v_h / math.sqrt(o.thrust / (2 * 1.225 * model.c.disk_area))
               for z, o in zip(zs, outs) if o.thrust > 0]
    assert -1.84 < min(local_z) < -1.83


def test_climb_lowers_thrust(model, loads, omega_h, thrust_h, v_h, printed):
    """§7.9: T(+v_h) = 0.563 T_h, T(+0.5 v_h) = 0.804 T_h."""
    printed(loads(model.c, -1.0, omega_h, (0.0, 0.0, -v_h)).thrust / thrust_h, "0.563")
    printed(loads(model.c, -1.0, omega_h, (0.0, 0.0, -0.5 * v_h)).thrust / thrust_h, "0.804")


@pytest.mark.parametrize("z, omega_ratio, power_ratio", [
    (-3.0, "0.290", "-1.65"), (-2.5, "0.345", "-1.24"), (-2.0, "0.479", "-0.52"),
    (-1.5, "0.811", "0.60"), (-1.0, "0.897", "0.80"), (-0.5, "0.943", "0.89"),
    (0.0, "1.000", "1.00"),                      # printed "1": the columns' precision
    (1.0, "1.232", "1.59"), (2.0, "1.564", "2.58")])
def test_constant_thrust_sweep(model, loads, omega_for_thrust, omega_h, thrust_h, v_h, printed,
                               z, omega_ratio, power_ratio):
    """§6 table: Ω/Ω_h and P/P_h at T = T_h against z = V_c/v_h (crosses both VRS boundaries)."""
    p_h = loads(model.c, -1.0, omega_h).torque * omega_h
    omega = omega_for_thrust(thrust_h, z * v_h)
    printed(omega / omega_h, omega_ratio)
    printed(loads(model.c, -1.0, omega, (0.0, 0.0, -z * v_h)).torque * omega / p_h, power_ratio)


def test_constant_thrust_windmill_points(model, loads, omega_for_thrust, thrust_h, v_h, printed):
    """§6: at T = T_h, P = 0 at z = −1.839, i = 0 at −1.855, u = 0 at −2.006."""
    from scipy.optimize import brentq

    def working_point(z):
        omega = omega_for_thrust(thrust_h, z * v_h)
        q = loads(model.c, -1.0, omega, (0.0, 0.0, -z * v_h)).torque
        u, i = model.motor_voltage_for(omega, q)
        return omega * q, i, u

    printed(brentq(lambda z: working_point(z)[0], -1.95, -1.7, xtol=1e-9), "-1.839")
    printed(brentq(lambda z: working_point(z)[1], -1.95, -1.7, xtol=1e-9), "-1.855")
    printed(brentq(lambda z: working_point(z)[2], -2.1, -1.95, xtol=1e-9), "-2.006")


def test_required_speed_across_the_vrs_boundaries(omega_for_thrust, omega_h, thrust_h, v_h,
                                                  printed):
    """§3.3, §7.8: at T_h, Ω moves 1.9e−7 Ω_h across z = 0 (must be < 1e−6).

    Across z = −2 ± 1e−6 (the square-root point) it moves 1.7e−4 Ω_h (< 5e−4).
    """
    eps = 1e-6
    jump_0 = abs(omega_for_thrust(thrust_h, eps * v_h)
                 - omega_for_thrust(thrust_h, -eps * v_h)) / omega_h
    jump_2 = abs(omega_for_thrust(thrust_h, (-2.0 + eps) * v_h)
                 - omega_for_thrust(thrust_h, (-2.0 - eps) * v_h)) / omega_h
    assert jump_0 < 1e-6
    assert jump_2 < 5e-4
    printed(jump_0, "1.9e-7")
    printed(jump_2, "1.7e-4")


def test_windmilling_rotor_gives_negative_power(model, loads, omega_h, v_h, printed):
    """§3.7: at V_c = −3 v_h with Ω_h held, P = −0.008 P_h (the air drives the rotor; Q < 0)."""
    p_h = loads(model.c, -1.0, omega_h).torque * omega_h
    out = loads(model.c, -1.0, omega_h, (0.0, 0.0, 3.0 * v_h))
    assert out.torque < 0.0
    printed(out.torque * omega_h / p_h, "-0.008")


def test_translational_lift(model, loads, omega_for_thrust, omega_h, thrust_h, v_h, printed):
    """§6, §7.10: level disk at Ω_h: V_ip = v_h gives 1.158 T_h, 2 v_h gives 1.428 T_h.

    At constant thrust, power falls to 0.93, 0.76 and 0.58 of hover at 2, 4 and 6 m/s.
    """
    printed(loads(model.c, -1.0, omega_h, (v_h, 0.0, 0.0)).thrust / thrust_h, "1.158")
    printed(loads(model.c, -1.0, omega_h, (2.0 * v_h, 0.0, 0.0)).thrust / thrust_h, "1.428")
    p_h = loads(model.c, -1.0, omega_h).torque * omega_h
    for speed, ratio in ((2.0, "0.93"), (4.0, "0.76"), (6.0, "0.58")):
        omega = omega_for_thrust(thrust_h, 0.0, speed)
        printed(loads(model.c, -1.0, omega, (speed, 0.0, 0.0)).torque * omega / p_h, ratio)


def test_h_force(model, loads, omega_h, printed):
    """§3.8: H = −ρA ΩR σ [C_d0/4 + (a/4) λ (θ0 + θtw/2)] v_ip.

    Near hover that is 0.0148 N per m/s per rotor.
    """
    c = model.c
    printed(-loads(c, -1.0, omega_h, (0.01, 0.0, 0.0)).h_force_b[0] / 0.01, "0.0148")
    tip = omega_h * c.R
    for v_hub in ((0.0, -3.0, 0.0), (4.0, 2.0, -1.0), (6.0, 0.0, 2.0)):
        out = loads(c, +1.0, omega_h, v_hub)
        lam = (-v_hub[2] + out.v_i) / tip
        coef = -1.225 * c.disk_area * tip * c.sigma * (
            c.cd0 / 4 + c.lift_slope / 4 * lam * (c.theta0 + c.theta_tw / 2))
        assert np.allclose(out.h_force_b, coef * np.array(v_hub[0:2]), rtol=1e-12, atol=1e-15)


# --- §7.13 and §3.7: closed forms against numerical blade-element integration --------------

def _numerical_bet(c, omega, v_ip, u_p, n_r=400, n_psi=720, rho=1.225):
    """Midpoint-rule BET over radius and azimuth: uniform inflow u_p, linear twist, no flapping.

    Small-angle strip theory: dL = ½ρc a (θ U_T² − U_P U_T) and the in-plane
    force dF = dL U_P/U_T + ½ρc C_d0 U_T².
    Returns (T, H, P_shaft).
    """
    R = c.R
    n_b = 2                                                   # docs/model.md §6
    chord = c.sigma * math.pi * R / n_b
    r = (np.arange(n_r) + 0.5) / n_r * R
    psi = (np.arange(n_psi) + 0.5) / n_psi * 2.0 * math.pi
    rr, pp = np.meshgrid(r, psi, indexing="ij")
    theta = c.theta0 + c.theta_tw * rr / R
    u_t = omega * rr + v_ip * np.sin(pp)
    lift = 0.5 * rho * chord * c.lift_slope * (theta * u_t ** 2 - u_p * u_t)
    inplane = lift * u_p / u_t + 0.5 * rho * chord * c.cd0 * u_t ** 2
    dr = R / n_r
    thrust = n_b * np.sum(np.mean(lift, axis=1)) * dr
    h_force = n_b * np.sum(np.mean(inplane * np.sin(pp), axis=1)) * dr
    torque = n_b * np.sum(np.mean(inplane * rr, axis=1)) * dr
    return thrust, h_force, torque * omega


@pytest.fixture(scope="module")
def bet_point(model, loads, omega_h):
    """§7.13: Ω_h, V_ip = 6 m/s, V_c + v_i = 4 m/s (V_c found so that the joint solve gives it)."""
    from scipy.optimize import brentq
    c = model.c
    v_climb = brentq(lambda vc: vc + loads(c, -1.0, omega_h, (6.0, 0.0, -vc)).v_i - 4.0,
                     -10.0, 10.0, xtol=1e-14)
    return v_climb, _numerical_bet(c, omega_h, 6.0, 4.0)


def test_bet_closed_forms_match_numerical_integration(model, loads, omega_h, bet_point, printed):
    """§7.13: T = 2.402399 N and H = 0.093482 N, closed forms within 1e−6 of the quadrature."""
    v_climb, (t_num, h_num, _) = bet_point
    out = loads(model.c, -1.0, omega_h, (6.0, 0.0, -v_climb))
    printed(out.thrust, "2.402399")
    printed(-out.h_force_b[0], "0.093482")
    # Quadrature error of _numerical_bet: the azimuth midpoint rule is exact for these trig
    # polynomials; in radius it errs by (h²/24)[f'(R) − f'(0)] (Euler–Maclaurin), relative
    # 1/(4 n_r²) for an r² integrand and 1/(2 n_r²) for r³: ≤ 3.1e−6 at n_r = 400.  Those
    # parts partly cancel in T and H (the closed forms agree to ~1e−7); the bound is the
    # worst case 1/(2 n_r²) ×2.  A wrong closed-form term (e.g. the μ² one) is ≥ 1e−2.
    quad_rel = 2.0 / (2.0 * 400 ** 2)
    assert abs(out.thrust - t_num) < quad_rel * t_num
    assert abs(-out.h_force_b[0] - h_num) < quad_rel * h_num
    assert abs(out.h_force_b[1]) < 1e-15       # V_ip along x: the lateral part is ε-sized


def test_energy_torque_reduces_to_bet_shaft_power(model, loads, omega_h, bet_point, printed):
    """§3.7: with κ = 1, K_μ = 3 the energy form equals BET shaft power (2e−5 W quadrature error).

    Without the H·v_ip term it would exceed it by |H| V_ip = 0.5609 W.
    """
    v_climb, (_, h_num, p_num) = bet_point
    c_bet = model.c._replace(kappa=1.0, k_mu=3.0)
    out = loads(c_bet, -1.0, omega_h, (6.0, 0.0, -v_climb))
    p_model = out.torque * omega_h
    # the quadrature's relative 1/(2 n_r²) = 3.1e−6 (above) of P ≈ 16 W: 5e−5 W; the
    # double count it guards against is 0.56 W
    assert abs(p_model - p_num) < 5e-5
    h_work = out.h_force_b[0] * 6.0                       # H·v_ip < 0
    printed(-h_work, "0.5609")
    printed((p_model - h_work) - p_num, "0.5609")          # the double count it removes
