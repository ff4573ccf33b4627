"""Where the small-angle flapping theory ends (docs/model.md §4.5, check §7.17).

Motors off, tumbling: a slow rotor in fast in-plane air reaches μ far beyond the
flapping formulas' validity.  With the §4.5 bounds (μ_f = min(μ, 0.5) in terms
(a), (b) and β0; |t| <= 0.35) the trajectory is well defined: it converges with
the step and does not depend on the round-off of the attitude matrix.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model import dynamics as dyn
from sitl.model import make_state
from sitl.model.rotor import MU_FLAP_MAX, TILT_MAX

# docs/model.md §7.17 initial state (extended model, no wind, no ground, u = 0).
V0 = (2.0, -1.0, 1.0)
Q0 = (0.9, 0.2, -0.3, 0.25)
W0 = (1.0, -2.0, 0.5)
OMEGA0 = (45.0, 40.0, 35.0, 30.0)


def _tumble(model, dt, duration=1.0, dcm_form=0):
    c = model.c._replace(dcm_form=dcm_form)
    x = make_state(v_ned=V0, q_ned_b=Q0, w_b=W0, omega=OMEGA0)
    env = dyn.default_env()           # V_bus 12.6 V held, still air, ground at +inf
    warm = np.full(4, 1.0)
    aux = np.zeros(dyn.N_AUX)
    return dyn.run_open_loop(x, np.zeros(4), c, env, warm, aux, dt, int(round(duration / dt)))


def _angle_between(qa, qb) -> float:
    """Rotation angle (rad) of qa⁻¹ ⊗ qb."""
    dot = abs(float(np.dot(qa, qb)))
    return 2.0 * math.acos(min(1.0, dot)) if dot < 1.0 - 1e-15 else \
        2.0 * float(np.linalg.norm(qa[0] * qb[1:] - qb[0] * qa[1:] - np.cross(qa[1:], qb[1:])))


@pytest.fixture(scope="module")
def tumble_runs(model):
    return {"1ms": _tumble(model, 1e-3), "0.25ms": _tumble(model, 2.5e-4),
            "1ms_unit_dcm": _tumble(model, 1e-3, dcm_form=1)}


def test_tumble_converges_with_the_step(tumble_runs):
    a, b = tumble_runs["1ms"], tumble_runs["0.25ms"]
    dp = float(np.linalg.norm(a[dyn.X_P:dyn.X_P + 3] - b[dyn.X_P:dyn.X_P + 3]))
    dq = _angle_between(a[dyn.X_Q:dyn.X_Q + 4], b[dyn.X_Q:dyn.X_Q + 4])
    d_omega = float(np.max(np.abs(a[dyn.X_OMEGA:dyn.X_OMEGA + 4] - b[dyn.X_OMEGA:dyn.X_OMEGA + 4])))
    # docs/model.md §7.17 bounds: 1e-6 m and 1e-6 rad (computed 4.5e-9 m, 1.2e-7 rad,
    # 1.1e-6 rad/s).  RK4's O(h^4) error at 1 ms is the whole difference; the
    # rotor-speed bound is the spec's computed figure with a factor 10 (the rotors
    # cross the Ω_min kink, which costs RK4 its order there).
    assert dp < 1e-6, dp
    assert dq < 1e-6, dq
    assert d_omega < 1.1e-5, d_omega


def test_tumble_does_not_depend_on_the_attitude_matrix_form(tumble_runs):
    a, b = tumble_runs["1ms"], tumble_runs["1ms_unit_dcm"]
    dp = float(np.max(np.abs(a[dyn.X_P:dyn.X_P + 3] - b[dyn.X_P:dyn.X_P + 3])))
    dq = _angle_between(a[dyn.X_Q:dyn.X_Q + 4], b[dyn.X_Q:dyn.X_Q + 4])
    d_omega = float(np.max(np.abs(a[dyn.X_OMEGA:dyn.X_OMEGA + 4] - b[dyn.X_OMEGA:dyn.X_OMEGA + 4])))
    # The two forms differ by round-off (1e-16) in R, which can only change the thrust
    # solve's path: its result is defined to the stopping rule |phi| < 1e-12 N here
    # (T0 < 1 N at these speeds, docs/model.md §3.6).  Propagated without amplification
    # over 1 s, 4 rotors x 1e-12 N gives at most: position ½·4e-12/m·(1 s)² = 2e-12 m;
    # attitude ½·4e-12·l/Jxx·(1 s)² = 3.4e-11 rad; rotor speed through Q = P/Ω,
    # 1e-12 N·|V_c + κ v_i| (<= 10 m/s)/Ω_min/I_w·1 s = 8e-9 rad/s.  A trajectory that
    # amplifies round-off (the unbounded formulas: 1 cm, 0.3 rad, 55 rad/s) fails them.
    assert dp < 2e-12, dp
    assert dq < 3.4e-11, dq
    assert d_omega < 8e-9, d_omega


def test_tumble_final_state(tumble_runs, printed):
    x = tumble_runs["0.25ms"]
    for k, text in enumerate(("1.9971", "-0.7911", "5.5577")):      # docs/model.md §7.17
        printed(float(x[dyn.X_P + k]), text)
    for j, text in enumerate(("9.176", "4.202", "0.968", "0.567")):
        printed(float(x[dyn.X_OMEGA + j]), text)


def test_bounds_are_inactive_inside_the_envelope(model, loads):
    """docs/model.md §4.5: μ = 0.22 at 12 m/s and hover rotor speed, |t| <= 0.15 up to
    15 m/s with 2-3 rad/s body rates, so neither bound changes a §6-§7.16 number."""
    c = model.c
    omega_h = 361.0866
    assert 12.0 / (omega_h * c.R) < MU_FLAP_MAX
    worst = 0.0
    for speed in (0.0, 5.0, 10.0, 15.0):
        for rates in ((3.0, 3.0, 0.0), (-3.0, 2.0, 1.0), (2.0, -3.0, 0.0)):
            for s in (-1.0, 1.0):
                out = loads(c, s, omega_h, v_hub=(speed, 0.0, 0.0), w_b=rates)
                worst = max(worst, float(np.linalg.norm(out.tilt)))
    assert worst < TILT_MAX, worst


def test_slow_rotor_in_fast_air_is_bounded(model, loads):
    """A rotor at Ω_min in 4.24 m/s in-plane air sits on the unbounded formula's pole
    (μ = √2); the bounded hub moment stays at k_β(Ω_min)·t_max."""
    c = model.c
    k_beta_min = c.k_beta_per_omega2 * c.omega_min ** 2
    for speed in (4.0, 4.24264, 5.0, 20.0):
        out = loads(c, -1.0, c.omega_min, v_hub=(speed, 1.0, 0.5), w_b=(3.0, -2.0, 1.0))
        assert np.all(np.isfinite(out.hub_moment_b))
        # 1e-12: round-off of the rescaling t · t_max/|t|
        assert np.linalg.norm(out.hub_moment_b) <= k_beta_min * TILT_MAX * (1 + 1e-12)
