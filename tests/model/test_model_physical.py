"""The plant stays physical everywhere the simulator can reach (docs/model.md §3.6, §4.5, §5, §9).

Property-based: hypothesis draws states in the regions outside the paper's envelope
(motors off at any speed and attitude, failed motors, tumbling, inverted flight,
rotors stopped or windmilling in fast air) and checks that

- the derivative is finite and its loads stay inside bounds derived from the
  model's own physics (below), independent of the code under test;
- RK4 converges as the step is halved;
- |q| stays 1.

Load bounds, per rotor j (hub speed V_j = |v_hub,j| relative to the air, evaluation
speed Ω'_j = max(Ω_j, Ω_min), low-speed scale s_j = min(1, (Ω_j/Ω_min)^2), docs/model.md §3.6):

- thrust: 0 <= T <= T0 when T0 > 0 and T = T0 otherwise, and by the triangle inequality on
  the §3.5 BET form |T0| <= T_b = ½ρAσa [|θ0|((Ω'R)²/3 + V²/2) + |θ_tw|((Ω'R)²/4 + V²/4)
  + ½ Ω'R V];
- induced velocity v_i = v_h w with w <= W_MAX = 2 (the §3.3/§3.4 curve peaks at 1.93 in
  the vortex ring state; checked below) and v_h = sqrt(T_b/(2ρA));
- H force (§3.8): |H| <= ρAΩ'Rσ [C_d0/4 + (a/4)|λ|·|θ0 + θ_tw/2|] V with
  |λ| <= (V + v_i)/(Ω'R);
- hub moment (§4.4, §4.5): |M_hub| <= k_β(Ω') t_max;
- motor reaction: |G_m| <= (I_max + i0)/K_Q (the ESC clamps 0 <= i <= I_max, §5);
- body drag: |D| <= ½ρ max(C_dA) |v_a|².

So |m v̇ − m g e3| <= Σ_j s_j (T_b + H_b) + |D| and |J_B ω̇ + ω × H| <= Σ_j s_j(|r_j|(T_b +
H_b) + k_β(Ω') t_max) + 4 (I_max + i0)/K_Q, with H = Jω + I_w Σ s_j Ω_j k3 (docs/model.md §2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sitl.model import Model
from sitl.model import dynamics as dyn
from sitl.model import make_state
from sitl.model.rotor import TILT_MAX, w_induced

W_MAX = 2.0
OMEGA_MAX = 1500.0     # rad/s: above the 1438.5 rad/s no-load speed at 12.6 V (§7.14)
RHO = 1.225

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

_speed = st.floats(-30.0, 30.0)
_unit = st.floats(-1.0, 1.0)
_rotor_speed = st.one_of(st.just(0.0), st.floats(0.0, 30.0), st.floats(0.0, OMEGA_MAX))
_voltage = st.one_of(st.just(0.0), st.floats(0.0, 12.6))


@st.composite
def plant_states(draw):
    """(x, u, env): a state anywhere the simulator can reach, away from the ground."""
    q = np.array([draw(_unit) for _ in range(4)])
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 1.0, 0.0, 0.0])           # inverted
    x = make_state(v_ned=[draw(_speed) for _ in range(3)], q_ned_b=q,
                   w_b=[draw(st.floats(-20.0, 20.0)) for _ in range(3)],
                   omega=[draw(_rotor_speed) for _ in range(4)])
    u = np.array([draw(_voltage) for _ in range(4)])
    env = dyn.default_env()
    env[dyn.ENV_WIND:dyn.ENV_WIND + 3] = [draw(st.floats(-10.0, 10.0)) for _ in range(3)]
    env[dyn.ENV_MOTOR_SCALE:dyn.ENV_MOTOR_SCALE + 4] = [draw(st.sampled_from([0.0, 1.0]))
                                                        for _ in range(4)]
    return x, u, env


@pytest.fixture(scope="module")
def models():
    return {v: Model(variant=v) for v in ("extended", "no_gyro", "simple_thrust")}


def load_bounds(c, x, env):
    """(force bound N, moment bound N m) of the module docstring at state x."""
    R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    v_air_b = R.T @ (x[dyn.X_V:dyn.X_V + 3] - env[dyn.ENV_WIND:dyn.ENV_WIND + 3])
    w = x[dyn.X_W:dyn.X_W + 3]
    A = c.disk_area
    bet = 0.5 * RHO * A * c.sigma * c.lift_slope
    force = 0.5 * RHO * max(c.cdA_x, c.cdA_y, c.cdA_z) * float(v_air_b @ v_air_b)
    moment = 4.0 * (c.I_max + c.i0) / c.K_Q
    for j in range(4):
        V = float(np.linalg.norm(v_air_b + np.cross(w, c.rotor_pos[j])))
        om = max(x[dyn.X_OMEGA + j], c.omega_min)
        scale = min(1.0, (x[dyn.X_OMEGA + j] / c.omega_min) ** 2)
        OR = om * c.R
        t_b = bet * (abs(c.theta0) * (OR * OR / 3.0 + 0.5 * V * V)
                     + abs(c.theta_tw) * 0.25 * (OR * OR + V * V) + 0.5 * OR * V)
        v_i = W_MAX * math.sqrt(t_b / (2.0 * RHO * A))
        lam = (V + v_i) / OR
        h_b = RHO * A * OR * c.sigma * (0.25 * c.cd0 + 0.25 * c.lift_slope * lam
                                        * abs(c.theta0 + 0.5 * c.theta_tw)) * V
        k_beta = c.k_beta_per_omega2 * om * om
        force += scale * (t_b + h_b)
        moment += scale * (float(np.linalg.norm(c.rotor_pos[j])) * (t_b + h_b)
                           + k_beta * TILT_MAX)
    return force, moment


@given(st.floats(0.0, 50.0), st.floats(-50.0, 50.0))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_induced_velocity_is_bounded(x, z):
    w = w_induced(x, z)
    assert math.isfinite(w) and 0.0 <= w <= W_MAX


@given(plant_states())
@SETTINGS
def test_derivative_is_finite_and_bounded_by_physics(models, state):
    x, u, env = state
    for variant, model in models.items():
        xd = model.derivative(x, u, env, record=True)
        assert np.all(np.isfinite(xd)), (variant, xd)
        assert np.all(np.isfinite(model.aux)), variant
    c = models["extended"].c
    xd = models["extended"].derivative(x, u, env, record=False)
    f_bound, m_bound = load_bounds(c, x, env)
    R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    f_aero = c.mass * (xd[dyn.X_V:dyn.X_V + 3] - np.array([0.0, 0.0, c.g]))
    w = x[dyn.X_W:dyn.X_W + 3]
    omega_sum = float(c.spin @ x[dyn.X_OMEGA:dyn.X_OMEGA + 4])
    H = np.array([c.Jxx * w[0], c.Jyy * w[1], c.Jzz * w[2] + c.I_w * omega_sum])
    J_B = np.array([c.Jxx, c.Jyy, c.Jzz - 4.0 * c.I_w])
    m_total = J_B * xd[dyn.X_W:dyn.X_W + 3] + np.cross(w, H)
    # 1e-9: round-off of the sums, relative (the bounds are sums of positive terms)
    assert np.linalg.norm(R.T @ f_aero) <= f_bound * (1.0 + 1e-9) + 1e-12
    assert np.linalg.norm(m_total) <= m_bound * (1.0 + 1e-9) + 1e-12


def _run(model, x, u, env, dt, duration):
    warm = np.full(4, 1.0)
    aux = np.zeros(dyn.N_AUX)
    return dyn.run_open_loop(x.copy(), u, model.c, env.copy(), warm, aux, dt,
                             int(round(duration / dt)))


# Scale of each state group for the convergence measure: m, m/s, -, rad/s, 100 rad/s.
_SCALE = np.concatenate([np.ones(13), np.full(4, 100.0), [1.0]])


@given(plant_states())
@SETTINGS
def test_integration_converges_as_the_step_is_halved(models, state):
    x, u, env = state
    model = models["extended"]
    steps = [1e-3 / 2 ** k for k in range(7)]            # 1 ms down to 15.6 µs
    runs = [_run(model, x, u, env, dt, 0.02) for dt in steps]
    for xn in runs:
        assert np.all(np.isfinite(xn))
        # renormalised after every step: |q| = 1 to round-off (a few ulp)
        assert abs(np.linalg.norm(xn[dyn.X_Q:dyn.X_Q + 4]) - 1.0) < 1e-14
    e = [float(np.max(np.abs(a - b) / _SCALE)) for a, b in zip(runs, runs[1:])]
    # e[k]: change of the 0.02-s result when the step is halved the k-th time.  Smooth
    # RK4 shrinks it 16x per halving; the model's kinks (Ω_min, the VRS boundaries,
    # §4.5's bounds) make it 4x, and the no-reverse-spin clamp (a jump in Ω̇ when a
    # stopped rotor is pushed by the body's yaw acceleration, docs/model.md §5) makes it
    # 2x, with a constant that depends on where the jump falls inside a step (the
    # sequence is not monotonic).  Over four halvings first order gives 1/16; the
    # assertion asks for 1/4, a factor 4 for that phase.  The floor is the thrust
    # solve's stopping rule (|φ| < 1e-12 max(1, T0), T0 <= 300 N in this region)
    # carried through Q = P/Ω (|V_c + κ v_i| <= 40 m/s, Ω' >= 20 rad/s) into Ω̇ = Q/I_w
    # over 0.02 s: 2e-7 rad/s, 2e-9 in units of 100 rad/s; factor 5.
    assert max(e[4], e[5]) <= 0.25 * max(e[0], e[1]) + 1e-8, e


@st.composite
def touchdowns(draw):
    """A vehicle just above the ground in any attitude, falling and tumbling, motors off."""
    q = np.array([draw(_unit) for _ in range(4)])
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 1.0, 0.0, 0.0])
    v = [draw(st.floats(-5.0, 5.0)), draw(st.floats(-5.0, 5.0)), draw(st.floats(0.0, 15.0))]
    w = [draw(st.floats(-10.0, 10.0)) for _ in range(3)]
    x = make_state(v_ned=v, q_ned_b=q, w_b=w)
    return x


def _contact_points(c):
    return np.vstack([c.gear, c.hull])


@given(touchdowns())
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
def test_landing_in_any_attitude_stays_on_the_ground(models, x):
    """Gear and hull (hubs, top) carry the vehicle in every attitude; no point sinks deeper
    than the impact's energy allows, and the CoM never goes below the ground."""
    model = models["extended"]
    c = model.c
    pts = _contact_points(c)
    R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    x[dyn.X_P + 2] = -float(np.max((R @ pts.T)[2])) - 0.005      # lowest point 5 mm up
    env = dyn.default_env(ground_z=0.0)
    warm = np.full(4, 1.0)
    aux = np.zeros(dyn.N_AUX)
    w = x[dyn.X_W:dyn.X_W + 3]
    J = np.array([c.Jxx, c.Jyy, c.Jzz])
    # Energy available to the springs: kinetic energy plus the potential of the CoM's
    # height h0 above the ground (it may tip over onto other points and sink at most
    # that far) and of sinking by d (the motors are off and the rotors still, so the
    # air only takes energy out).  One spring storing all of it: ½ k d² = E + m g d.
    # 1 % for RK4's energy error with 10 substeps (contact eigenvalue × h ≈ -0.11).
    h0 = -float(x[dyn.X_P + 2])
    energy = 0.5 * c.mass * float(x[dyn.X_V:dyn.X_V + 3] @ x[dyn.X_V:dyn.X_V + 3]) \
        + 0.5 * float(J @ (w * w)) + c.mass * c.g * h0
    mg = c.mass * c.g
    d_max = 1.01 * (mg + math.sqrt(mg * mg + 2.0 * c.k_ground * energy)) / c.k_ground
    deepest = 0.0
    for _ in range(300):                                            # 0.3 s
        x = dyn.step(x, np.zeros(4), c, env, warm, aux, 1e-3)
        assert np.all(np.isfinite(x))
        R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
        deepest = max(deepest, float(np.max(x[dyn.X_P + 2] + (R @ pts.T)[2])))
        assert x[dyn.X_P + 2] < 0.0                                  # CoM above the ground
    assert deepest <= d_max, (deepest, d_max)
