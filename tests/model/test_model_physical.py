"""The plant stays physical everywhere the simulator can reach.

docs/model.md §3.6, §4.5, §5, §9.

Property-based: hypothesis draws states in the regions outside the paper's envelope
(motors off at any speed and attitude, failed motors, tumbling, inverted flight,
rotors stopped or windmilling in fast air) and checks that

- the derivative is finite and its loads stay inside bounds derived from the
  model's own physics (below), independent of the code under test;
- RK4 converges as the step is halved;
- |q| stays 1.

The load bounds are derived in tests/physics_bounds.py.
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
from sitl.model.rotor import w_induced

from physics_bounds import W_MAX, aero_load_norms, load_bounds

OMEGA_MAX = 1500.0     # rad/s: above the 1438.5 rad/s no-load speed at 12.6 V (§7.14)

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
    f_norm, m_norm = aero_load_norms(models["extended"], x, u, env)
    f_bound, m_bound = load_bounds(models["extended"].c, x, env)
    # 1e-9: round-off of the sums, relative (the bounds are sums of positive terms)
    assert f_norm <= f_bound * (1.0 + 1e-9) + 1e-12
    assert m_norm <= m_bound * (1.0 + 1e-9) + 1e-12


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
