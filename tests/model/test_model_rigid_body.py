"""Rigid body with rotor momentum: docs/model.md §7 checks 1-6 and the §1 sign tables.

"Aero off" (§7 common setup) is the kernel option ``Constants.aero_off``: no
rotor loads and no body drag, the motors still act.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitl.model import Model, load_vehicle, make_state
from sitl.model import dynamics as dyn
from sitl.model.frames import dcm_from_quat

# docs/model.md §7, common setup: the hover trim of check 1.
OMEGA_H = 361.0866      # rad/s
U_H = 4.46331           # V

W = slice(dyn.X_W, dyn.X_W + 3)
OMEGA = slice(dyn.X_OMEGA, dyn.X_OMEGA + 4)


def _energy(c, x, J):
    """§7 check 2: E = ½m|v|² − m g p_z + ½ωᵀJω + Σ(I_w s_j Ω_j ω_z + ½ I_w Ω_j²)."""
    v, w, om = x[dyn.X_V:dyn.X_V + 3], x[W], x[OMEGA]
    return (0.5 * c.mass * v @ v - c.mass * c.g * x[dyn.X_P + 2] + 0.5 * w @ J @ w
            + np.sum(c.I_w * c.spin * om * w[2] + 0.5 * c.I_w * om ** 2))


def _momentum_ned(c, x, J):
    """§7 check 2: H_i = R_ib (J ω + I_w Σ s_j Ω_j k3)."""
    R_ib = dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    h_b = J @ x[W] + np.array([0.0, 0.0, c.I_w * np.sum(c.spin * x[OMEGA])])
    return R_ib @ h_b


def _rk4_run(deriv, x, h, n):
    """Classic RK4 with the §7 renormalisation of q_ib (used for the paper's spin equation)."""
    for _ in range(n):
        k1 = deriv(x)
        k2 = deriv(x + 0.5 * h * k1)
        k3 = deriv(x + 0.5 * h * k2)
        k4 = deriv(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x[dyn.X_Q:dyn.X_Q + 4] /= np.linalg.norm(x[dyn.X_Q:dyn.X_Q + 4])
    return x


# --- check 1 ------------------------------------------------------------------------------

def test_hover_trim_is_an_equilibrium(model, hover, env, printed, trim_residual_bound):
    """§7.1: Ω_h = 361.0866 rad/s, u_h = 4.46331 V, max|ẋ| at round-off (< 1e−11)."""
    printed(hover.omega_rad_s[0], "361.0866")
    printed(hover.voltage_V[0], "4.46331")
    assert np.all(hover.omega_rad_s == hover.omega_rad_s[0])
    xdot = model.derivative(hover.state, hover.voltage_V, env)
    bound = trim_residual_bound(model.c, hover)        # 16 ε × max term of Ω̇ (conftest.py)
    assert np.max(np.abs(xdot)) < bound
    assert hover.residual < bound


def test_rounded_hover_values_are_only_near_equilibrium(model, hover, env):
    """The printed Ω_h, u_h are rounded: they leave a residual set by ∂T/∂Ω (≈ 1e−6 m/s²).

    Guards the previous test against passing on a state that ignores Ω.
    """
    x = make_state(omega=np.full(4, OMEGA_H))
    xdot = model.derivative(x, np.full(4, U_H), env)
    # |Ω_h − 361.0866| = 4.4e−5 rad/s (½ unit of the 4th decimal at most: 5e−5) times
    # ∂v̇_z/∂Ω = 4·2T_h/(m Ω_h) = 0.054 s⁻¹ gives 2.4e−6 (≤ 2.7e−6) m/s²; the bounds are that
    # figure ÷24 and ×4, far from both round-off (1e−14) and a state that ignores Ω (0)
    assert 1e-7 < abs(xdot[dyn.X_V + 2]) < 1e-5


# --- check 2 ------------------------------------------------------------------------------

def test_free_body_conserves_energy_and_momentum(model, inertia, env):
    """§7.2: aero off, i0 = 0, u = 0, gravity on; 2 s of RK4 at 1e−4 s.

    Relative drift of E and H_i below 1e−9 (computed 2.5e−12 and 2.4e−14).
    """
    c = model.c._replace(aero_off=True, i0=0.0)
    x = make_state(v_ned=(1.0, 2.0, -3.0), w_b=(1.0, -2.0, 0.5),
                   omega=(300.0, 400.0, 350.0, 250.0))
    u = np.zeros(4)
    e0, h0 = _energy(c, x, inertia), _momentum_ned(c, x, inertia)
    drift_e = drift_h = 0.0
    for _ in range(20):                        # 20 x 1000 steps = 2 s, checked every 0.1 s
        x = dyn.run_open_loop(x, u, c, env, model.warm, model.aux, 1e-4, 1000)
        drift_e = max(drift_e, abs(_energy(c, x, inertia) - e0) / abs(e0))
        drift_h = max(drift_h, np.linalg.norm(_momentum_ned(c, x, inertia) - h0)
                      / np.linalg.norm(h0))
    # RK4 truncation: relative (h ω)⁴ ω T with ω ≤ 2.3 rad/s (body rates and the gyroscopic
    # I_w Ω/J = 1.4 rad/s), h = 1e−4 s, T = 2 s: 1e−14.  Round-off grows by ≤ ε per step:
    # 2e4 steps × ε = 4.4e−12.  1e−9 is ×200 that sum; the paper's spin equation (one
    # dropped s_j ω̇_z term) drifts H by 2.4e−2 (test below)
    assert drift_e < 1e-9
    assert drift_h < 1e-9
    # The body really tumbled and fell: the invariants were exercised.
    assert x[dyn.X_P + 2] > 5.0
    assert np.allclose(x[OMEGA], (300.0, 400.0, 350.0, 250.0), atol=1e-9)  # i = 0: free spin


# --- check 3 ------------------------------------------------------------------------------

def _check3_setup(model):
    c = model.c._replace(aero_off=True, i0=0.0, g=0.0)
    x0 = make_state(w_b=(0.3, -0.2, 0.1), omega=(300.0, 300.0, 300.0, 300.0))
    u = np.array([6.0, 0.0, 0.0, 0.0])
    return c, x0, u


def test_internal_motor_torque_conserves_angular_momentum(model, inertia, env):
    """§7.3: u = (6, 0, 0, 0) V for 0.5 s, RK4 at 1e−4 s: |ΔH_i|/|H_i| < 1e−9 (computed 5e−14)."""
    c, x0, u = _check3_setup(model)
    h0 = _momentum_ned(c, x0, inertia)
    x = dyn.run_open_loop(x0.copy(), u, c, env, model.warm, model.aux, 1e-4, 5000)
    # as §7.2: 5e3 RK4 steps × ε round-off (1.1e−12) plus (h ω)⁴ truncation; ×900 margin
    assert np.linalg.norm(_momentum_ned(c, x, inertia) - h0) / np.linalg.norm(h0) < 1e-9
    assert x[dyn.X_OMEGA] > 600.0              # rotor 1 did spin up (internal torque acted)
    assert abs(x[dyn.X_W + 2] - 0.1) > 0.5     # and the body reacted in yaw


def test_paper_spin_equation_breaks_angular_momentum(model, inertia, env, printed):
    """§2 and §7.3: the paper's I_w Ω̇_j = G_m,j − Q_j drifts 2.4e−2 and must fail check 3.

    The paper's model differs from the kernel's only in the rotor equation:
    E2 is I_w(Ω̇_j + s_j ω̇_z) = G_m,j − Q_j, the paper drops s_j ω̇_z.  So the
    paper's derivative is the kernel's with s_j ω̇_z added back to Ω̇_j (the
    body equation, with J_B and the reaction torque, is unchanged).  The
    no_gyro variant is not this model: it also removes h_rot and the reaction
    torque, and would drift by ~300 %.
    """
    c, x0, u = _check3_setup(model)
    warm, aux = model.warm, model.aux

    def paper(x):
        xdot = dyn.derivative(x, u, c, env, warm, aux, False)
        xdot[OMEGA] += c.spin * xdot[dyn.X_W + 2]
        return xdot

    h0 = _momentum_ned(c, x0, inertia)
    x = _rk4_run(paper, x0.copy(), 1e-4, 5000)
    drift = np.linalg.norm(_momentum_ned(c, x, inertia) - h0) / np.linalg.norm(h0)
    printed(drift, "2.4e-2")
    assert drift > 1e-9                        # fails check 3, as docs/model.md says it must


# --- check 4 ------------------------------------------------------------------------------

@pytest.mark.parametrize("rotor, rate, axis", [(2, (1.0, 0.0, 0.0), 1), (1, (0.0, 1.0, 0.0), 0)])
def test_gyroscopic_torque(model, env, omega_h, printed, rotor, rate, axis):
    """§7.4: one rotor at Ω_h, imposed rate 1 rad/s: +1.238 rad/s² on the other axis, nothing else.

    Rotor 2 (s = +1), p = 1: q̇ = +I_w Ω p/J_B,yy.  Rotor 1 (s = −1), q = 1:
    ṗ = −s I_w Ω q/J_B,xx.  Aero off, gravity off, i0 = 0, u = 0.
    """
    c = model.c._replace(aero_off=True, i0=0.0, g=0.0)
    omega = np.zeros(4)
    omega[rotor - 1] = omega_h
    xdot = dyn.derivative(make_state(w_b=rate, omega=omega), np.zeros(4), c, env,
                          model.warm, model.aux, True)
    wdot = xdot[W]
    printed(wdot[axis], "1.238")
    others = [k for k in range(3) if k != axis]
    # exact zeros times the rates, and (J_xx − J_yy) = 0 products: round-off of terms
    # ≤ J ω² / J = 1 rad/s², i.e. a few ε (≤ 1e−15); a cross-axis leak is ≥ 1e−3
    assert np.all(np.abs(wdot[others]) < 1e-15)
    assert np.all(xdot[OMEGA] == 0.0)


def test_gyroscopic_check_needs_i0_zero(model, env, omega_h, printed):
    """§7.4 note: with the default i0 the friction torque gives ṙ = +0.098 rad/s²."""
    c = model.c._replace(aero_off=True, g=0.0)
    xdot = dyn.derivative(make_state(w_b=(1.0, 0.0, 0.0), omega=(0.0, omega_h, 0.0, 0.0)),
                          np.zeros(4), c, env, model.warm, model.aux, True)
    printed(xdot[dyn.X_W + 2], "0.098")


# --- check 5 ------------------------------------------------------------------------------

def test_reaction_torque(model, env, printed):
    """§7.5: Ω = 0, u1 = 5 V: G_m = 0.1603 N m, ṙ = +5.385 rad/s², Ω̇_1 = 2676.3 rad/s²."""
    c = model.c._replace(aero_off=True, g=0.0)
    xdot = dyn.derivative(make_state(), np.array([5.0, 0.0, 0.0, 0.0]), c, env,
                          model.warm, model.aux, True)
    printed(model.aux[dyn.AUX_GMOTOR], "0.1603")
    printed(xdot[dyn.X_W + 2], "5.385")
    printed(xdot[dyn.X_OMEGA], "2676.3")
    assert xdot[dyn.X_W] == 0.0 and xdot[dyn.X_W + 1] == 0.0
    # E2 drags the idle rotors with the body: +5.385 for rotor 3 (s = −1); rotors 2, 4
    # would turn backwards and are held at Ω = 0 (§5, no reverse spin).
    printed(xdot[dyn.X_OMEGA + 2], "5.385")
    assert xdot[dyn.X_OMEGA + 1] == 0.0 and xdot[dyn.X_OMEGA + 3] == 0.0


# --- check 6 and the §1 sign tables ---------------------------------------------------------

def _moments_after_speedup(model, hover, env, rotor, d_omega=10.0):
    """Σ(r_j × F_j + M_hub,j) with one rotor sped up at fixed u = u_h, ω = 0 (so J ω̇ = M)."""
    c = model.c
    x = hover.state.copy()
    x[dyn.X_OMEGA + rotor - 1] += d_omega
    xdot = model.derivative(x, hover.voltage_V, env)
    return xdot[W] * np.array([c.Jxx, c.Jyy, c.Jzz - 4.0 * c.I_w])


@pytest.mark.parametrize("rotor, axis, sign", [(1, 1, +1), (2, 0, -1), (3, 1, -1), (4, 0, +1)])
def test_moment_sign_table_plus(model, hover, env, printed, rotor, axis, sign):
    """§1 sign table, '+': +10 rad/s on rotor 1 → +M_y = +0.041 N m (nose up).

    Rotor 2 → −M_x, 3 → −M_y, 4 → +M_x, each 0.041 N m.
    """
    m = _moments_after_speedup(model, hover, env, rotor)
    printed(sign * m[axis], "0.041")
    # the other axis sees exact 0 × arm: at most ε × 0.041 N m from the ±l sums
    assert abs(m[1 - axis]) < 1e-15


@pytest.mark.parametrize("rotor, signs", [(1, (-1, +1)), (2, (-1, -1)), (3, (+1, -1)),
                                          (4, (+1, +1))])
def test_moment_signs_x_layout(model, hover, env, rotor, signs):
    """§1 'x' option: rotor 1 front-right gives (−M_x, +M_y); the rest follow from χ_j.

    With v = ω = 0 only the thrust change acts, so each component is the '+'
    moment scaled by cos 45°.
    """
    base = load_vehicle()
    vehicle_x = dataclasses.replace(base, model=dataclasses.replace(base.model,
                                                                    configuration="x"))
    model_x = Model(vehicle_x)
    # both bisect Ω to 1e−13 relative (sitl/model/model.py _hover_rotor): ×10 margin
    assert model_x.trim_hover().omega_rad_s[0] == pytest.approx(hover.omega_rad_s[0], rel=1e-12)
    m_x = _moments_after_speedup(model_x, hover, env, rotor)
    m_plus = abs(_moments_after_speedup(model, hover, env, 1)[1])
    assert np.sign(m_x[0]) == signs[0] and np.sign(m_x[1]) == signs[1]
    # cos/sin 45° of the hub positions carry ~ε; the hover trims differ by ≤ 1e−12 relative,
    # which changes the +10 rad/s moment by ≤ 2e−12 relative (T ∝ Ω²); rtol 1e−9 is ×500
    assert np.allclose(np.abs(m_x[0:2]), m_plus * math.sqrt(0.5), rtol=1e-9)


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_yaw_at_steady_state(model, hover, env, printed, rotor):
    """§1 yaw, §7.6: at G_m = Q, +10 rad/s on rotor 1 or 3 gives +yaw (net +0.0022 N m).

    That rotor's reaction −s_j Q_j is +0.0417 N m against 0.0395 at Ω_h;
    rotors 2 and 4 give −yaw.
    """
    c = model.c
    s = c.spin[rotor - 1]
    model.derivative(hover.state, hover.voltage_V, env)
    printed(model.aux[dyn.AUX_TORQUE + rotor - 1], "0.0395")          # Q at Ω_h
    x = hover.state.copy()
    x[dyn.X_OMEGA + rotor - 1] += 10.0
    model.derivative(x, hover.voltage_V, env)
    q_j = model.aux[dyn.AUX_TORQUE + rotor - 1]
    printed(q_j, "0.0417")                     # reaction −s_j Q_j = −s_j · 0.0417 N m
    u = hover.voltage_V.copy()
    u[rotor - 1] = model.motor_voltage_for(x[dyn.X_OMEGA + rotor - 1], q_j)[0]
    xdot = model.derivative(x, u, env)
    # G_m = Q: u from motor_voltage_for and back, round-off 16 ε × u/(R_m K_Q I_w) ≈ 1e−11
    # (conftest.py trim_residual_bound); 1e−9 is ×100, and 1e−3 V of u error gives 0.5
    assert abs(xdot[dyn.X_OMEGA + rotor - 1] + s * xdot[dyn.X_W + 2]) < 1e-9   # G_m = Q
    net_yaw = xdot[dyn.X_W + 2] * (c.Jzz - 4.0 * c.I_w)
    printed(-s * net_yaw, "0.0022")
    assert np.sign(net_yaw) == -s              # rotors 1, 3 (s = −1): +yaw (nose right)


def test_yaw_at_fixed_voltage(model, hover, env, printed):
    """§1, §7.6: at u = u_h, +10 rad/s on rotor 1 gives ṙ = −0.0937 rad/s²; ∂ṙ/∂Ω_j = ∓0.00937.

    ∂ṙ/∂u_j = +1.077 rad/s²/V for rotors 1, 3 and −1.077 for rotors 2, 4.
    """
    x = hover.state.copy()
    x[dyn.X_OMEGA] += 10.0
    printed(model.derivative(x, hover.voltage_V, env)[dyn.X_W + 2], "-0.0937")
    for j in range(4):
        s = model.c.spin[j]
        xp, xm = hover.state.copy(), hover.state.copy()
        xp[dyn.X_OMEGA + j] += 1e-3
        xm[dyn.X_OMEGA + j] -= 1e-3
        d_omega = (model.derivative(xp, hover.voltage_V, env)[dyn.X_W + 2]
                   - model.derivative(xm, hover.voltage_V, env)[dyn.X_W + 2]) / 2e-3
        printed(s * d_omega, "0.00937")
        up, um = hover.voltage_V.copy(), hover.voltage_V.copy()
        up[j] += 1e-3
        um[j] -= 1e-3
        d_u = (model.derivative(hover.state, up, env)[dyn.X_W + 2]
               - model.derivative(hover.state, um, env)[dyn.X_W + 2]) / 2e-3
        printed(-s * d_u, "1.077")


# --- §2 variants and §5 no reverse spin -----------------------------------------------------

def test_no_gyro_variant_drops_rotor_momentum(env, omega_h, printed):
    """§2 no_gyro: h_rot = 0, so no gyroscopic torque; the yaw torque is the aerodynamic −Σ s_j Q_j.

    Same imposed rate as check 4 (q̇ = 1.238 rad/s² in the extended model) and the
    same 5 V step as check 5 (ṙ = 5.385 rad/s² there).
    """
    no_gyro = Model(variant="no_gyro")
    c = no_gyro.c._replace(aero_off=True, i0=0.0, g=0.0)
    xdot = dyn.derivative(make_state(w_b=(1.0, 0.0, 0.0), omega=(0.0, omega_h, 0.0, 0.0)),
                          np.zeros(4), c, env, no_gyro.warm, no_gyro.aux, True)
    assert np.all(xdot[W] == 0.0)
    xdot = dyn.derivative(make_state(), np.array([5.0, 0.0, 0.0, 0.0]), c, env,
                          no_gyro.warm, no_gyro.aux, True)
    assert xdot[dyn.X_W + 2] == 0.0                   # Q = 0 with aero off: no yaw torque
    printed(xdot[dyn.X_OMEGA], "2670.9")              # I_w Ω̇ = G_m − Q, without −s_j ω̇_z
    # with aero on, a hovering no_gyro vehicle yaws with −Σ s_j Q_j: +Q on rotor 1 → +yaw
    model = Model(variant="no_gyro")
    hover = model.trim_hover()
    assert hover.omega_rad_s[0] == pytest.approx(omega_h, rel=1e-12)
    x = hover.state.copy()
    x[dyn.X_OMEGA] += 10.0
    xdot = model.derivative(x, hover.voltage_V, env)
    printed(xdot[dyn.X_W + 2] * model.c.Jzz, "0.0022")


def test_rotor_never_spins_backwards(model, env):
    """§5: with Ω = 0 and Ω̇ < 0, Ω̇ = 0; after every step Ω_j ← max(Ω_j, 0).

    Rotor 1 spun up from rest yaws the body; through E2 (Ω̇_j = ... − s_j ω̇_z) that
    drags rotor 3 (s = −1) forward and would drive rotors 2 and 4 backwards.
    """
    x = make_state()
    u = np.array([5.0, 0.0, 0.0, 0.0])
    xdot = model.derivative(x, u, env)
    assert xdot[dyn.X_W + 2] > 0.0 and xdot[dyn.X_OMEGA + 2] > 0.0
    assert xdot[dyn.X_OMEGA + 1] == 0.0 and xdot[dyn.X_OMEGA + 3] == 0.0
    for _ in range(100):
        x = model.step(x, u, env, 1e-3)
    assert x[dyn.X_OMEGA] > 100.0 and x[dyn.X_OMEGA + 2] > 0.0
    assert x[dyn.X_OMEGA + 1] == 0.0 and x[dyn.X_OMEGA + 3] == 0.0


def test_frame_kernel_is_n_steps_then_the_recorded_derivative(model, env):
    """dyn.advance (one plant frame in one call) is n_steps of dyn.step followed by a
    recorded derivative, to the bit: state, warm starts and every aux output."""
    c = model.c
    x0 = make_state(p_ned=(0.0, 0.0, -10.0), omega=[350.0, 370.0, 355.0, 365.0])
    x0[dyn.X_W:dyn.X_W + 3] = (0.3, -0.2, 0.1)
    u = np.array([4.2, 4.7, 4.4, 4.5])
    runs = []
    for one_call in (True, False):
        warm, aux = model.warm.copy(), np.zeros(dyn.N_AUX)
        e = env.copy()
        if one_call:
            x = dyn.advance(x0.copy(), u, c, e, warm, aux, 1e-3, 4)
        else:
            x = x0.copy()
            for _ in range(4):
                x = dyn.step(x, u, c, e, warm, aux, 1e-3)
            dyn.derivative(x, u, c, e, warm, aux, True)
        runs.append((x, warm, aux, e))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(runs[0][0], x0)          # it did move
