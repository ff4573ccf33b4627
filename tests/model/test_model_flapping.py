"""Blade flapping: docs/model.md §4 and §7 checks 11-12.

The tilt vector t_j of a rotor is read back from its hub moment,
M_hub = k_β (t × k3) (§4.4), by the ``loads`` fixture.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitl.model import load_vehicle, make_state
from sitl.model import dynamics as dyn


def _total_moment(model, x, u, env):
    """Σ_j (r_j × F_j + M_hub,j), x and y body components, from J ω̇ at ω = 0."""
    xdot = model.derivative(x, u, env)
    return xdot[dyn.X_W:dyn.X_W + 2] * np.array([model.c.Jxx, model.c.Jyy]), xdot


# --- §7.11, §4.4 --------------------------------------------------------------------------

def test_forward_flight_flapping_direction(model, loads, omega_h, u_h, env, printed):
    """§7.11: level, v = (5, 0, 0), Ω_h, u_h: every a1s = 2.66° > 0 (t_x < 0).

    Total M_y = +0.070 N m, M_x = 0.
    """
    c = model.c
    for j in range(4):
        out = loads(c, c.spin[j], omega_h, (5.0, 0.0, 0.0))
        assert out.tilt[0] < 0.0                       # tilted back, away from the wind
        printed(math.degrees(-out.tilt[0]), "2.66")
        # lateral tilt toward the advancing side −s_j (k3 × ê_w): +y for s = −1
        assert np.sign(out.tilt[1]) == -c.spin[j]
    x = make_state(v_ned=(5.0, 0.0, 0.0), omega=np.full(4, omega_h))
    (m_x, m_y), xdot = _total_moment(model, x, np.full(4, u_h), env)
    printed(m_y, "0.070")
    # lateral flapping cancels in pairs: four terms of ~k_β × 0.5° ≈ 1e−2 N m summed, exact
    # up to ~4 ε × 1e−2 = 1e−17; 1e−12 is far above that and 1e10 below one rotor's term
    assert abs(m_x) < 1e-12
    printed(xdot[dyn.X_V] * c.mass, "-1.27")           # §4.4: rotor + body drag F_x


def test_pitch_rate_damping(model, omega_h, u_h, env, printed):
    """§7.11, §4.4: q = 1 rad/s gives M_y = −0.045 N m at hover (−0.026 without flapping).

    At 5 m/s it changes M_y by −0.084 N m (total −0.014 N m).
    """
    u = np.full(4, u_h)
    (_, m_y), _ = _total_moment(model, make_state(w_b=(0.0, 1.0, 0.0),
                                                  omega=np.full(4, omega_h)), u, env)
    # −ω × h_rot is zero here (Ω_Σ = 0), so J ω̇ is the rotor moment alone.
    printed(m_y, "-0.045")
    thrust = model.aux[dyn.AUX_THRUST:dyn.AUX_THRUST + 4]
    # differential inflow only: thrust along −k3, M_y = Σ r_j,x T_j = l (T_1 − T_3)
    printed(np.sum(model.c.rotor_pos[:, 0] * thrust), "-0.026")
    (_, m_y0), _ = _total_moment(model, make_state(v_ned=(5.0, 0.0, 0.0),
                                                   omega=np.full(4, omega_h)), u, env)
    (_, m_y1), _ = _total_moment(model, make_state(v_ned=(5.0, 0.0, 0.0), w_b=(0.0, 1.0, 0.0),
                                                   omega=np.full(4, omega_h)), u, env)
    printed(m_y1 - m_y0, "-0.084")
    printed(m_y1, "-0.014")


def test_hub_spring(model, omega_h, thrust_h, printed):
    """§4.4: k_β = (3/4) N_b (e/R) I_b Ω² = 0.244 N m/rad at hover, against h·T = 0.074 N m/rad."""
    c = model.c
    printed(c.k_beta_per_omega2 * omega_h ** 2, "0.244")
    printed(-c.rotor_pos[0, 2] * thrust_h, "0.074")


def test_flapping_constants(model, printed):
    """§6: γ = 3.53, ν² = 1.079, δ_e = 0.198 for e/R = 0.05."""
    c = model.c
    printed(c.gamma, "3.53")
    printed(c.nu2, "1.079")
    printed(c.delta_e, "0.198")
    assert c.rate_flap == pytest.approx(16.0 / (c.gamma * 0.95 ** 2), rel=1e-15)   # 3 ops: ≤ 4.5 ε


# --- §7.12, §4.3: against the 3-D blade simulation -----------------------------------------

OMEGA_SIM = 361.0        # rad/s, docs/model.md §4.3 setup
LAMBDA_FWD = 0.05        # uniform inflow for the V = 6 m/s case

# docs/model.md §4.3 table: simulated tilt vector t = (t_x, t_y)
SIMULATED = {
    ("q", -1.0): (+0.01256, -0.00277),
    ("q", +1.0): (+0.01256, +0.00277),
    ("p", -1.0): (-0.00277, -0.01256),
}
FORMULA = {
    ("q", -1.0): ("0.01254", "-0.00277"),
    ("q", +1.0): ("0.01254", "0.00277"),
    ("p", -1.0): ("-0.00277", "-0.01254"),
}


@pytest.fixture(scope="module")
def c_hinge0(model):
    """The §4.3 formula setup: e = 0 (ν² = 1, δ_e = 0), γ of the default blade (3.535).

    With e = 0 the hub spring vanishes; k_β of the default vehicle is put back
    as a probe so that t can be read from M_hub (it scales M_hub, not t).
    """
    base = load_vehicle()
    vehicle = dataclasses.replace(base, rotor=dataclasses.replace(base.rotor,
                                                                  hinge_offset_ratio=0.0))
    c0 = dyn.build_constants(vehicle, "extended")
    assert c0.delta_e == 0.0 and c0.nu2 == 1.0 and c0.k_beta_per_omega2 == 0.0
    assert round(c0.gamma, 3) == 3.535
    return c0._replace(k_beta_per_omega2=model.c.k_beta_per_omega2)


@pytest.mark.parametrize("case", list(SIMULATED))
def test_rate_flapping_matches_blade_simulation(c_hinge0, loads, printed, case):
    """§7.12: rate terms within 0.3 % of the blade simulation, both spin directions.

    At μ = 0 the inflow does not enter the rate terms (§4.2 c).
    """
    rate, s = case
    w_b = (1.0, 0.0, 0.0) if rate == "p" else (0.0, 1.0, 0.0)
    tilt = loads(c_hinge0, s, OMEGA_SIM, w_b=w_b).tilt
    for k in range(2):
        printed(tilt[k], FORMULA[case][k])
        # docs/model.md §7.12's acceptance against the blade simulation (a physics bound:
        # the closed form's e/R and μ truncation), not numerics
        assert abs(tilt[k] - SIMULATED[case][k]) <= 0.003 * abs(SIMULATED[case][k])


@pytest.mark.parametrize("s", [-1.0, +1.0])
def test_forward_flapping_matches_blade_simulation(c_hinge0, loads, printed, s):
    """§7.12: V = 6 m/s (μ = 0.111), λ = λ_i = 0.05: a1s within 0.3 %, b1s within 2.2 %.

    The §4.3 formula column uses uniform inflow without the k_x λ_i term.  To
    impose that inflow, the rotor is evaluated at ρ = 0: momentum theory then
    gives T = 0 and v_i = 0, while the flapping coefficients keep the blade's
    Lock number, so λ = V_c/(ΩR) = 0.05 is the inflow and k_x λ_i = 0.
    Simulated t = (−0.04833, ±0.00835), formula (−0.04831, ±0.00817); coning 0.0557.
    """
    tip = OMEGA_SIM * c_hinge0.R
    printed(6.0 / tip, "0.111")
    out = loads(c_hinge0, s, OMEGA_SIM, (6.0, 0.0, -LAMBDA_FWD * tip), rho=0.0)
    assert out.thrust == 0.0 and out.v_i == 0.0
    printed(out.tilt[0], "-0.04831")
    printed(-s * out.tilt[1], "0.00817")             # toward the advancing side −s (k3 × ê_w)
    # §7.12's stated bands, 0.3 % (a1s) and 2.2 % (b1s, the uniform-inflow formula)
    assert abs(out.tilt[0] + 0.04833) <= 0.003 * 0.04833
    assert abs(-s * out.tilt[1] - 0.00835) <= 0.022 * 0.00835 * (1 + 1e-3)
    # coning β0 of §4.2(b), as the formula's b1s/(4/3 μ) (1 + μ²/2)
    mu = 6.0 / tip
    printed(-s * out.tilt[1] * (1 + mu * mu / 2) / (4.0 / 3.0 * mu), "0.0557")


def test_hinge_offset_phase_advance(model, loads, omega_h):
    """§4.2(d): t = t0 − s δ_e (k3 × t0); with lateral_flapping = false, b enters only via δ_e."""
    c = model.c
    for s in (-1.0, 1.0):
        args = (s, omega_h, (4.0, 0.0, 0.0))
        t0 = loads(c._replace(delta_e=0.0), *args, w_b=(0.0, 0.5, 0.0)).tilt
        t = loads(c, *args, w_b=(0.0, 0.5, 0.0)).tilt
        k3_cross_t0 = np.array([-t0[1], t0[0]])
        # the same rotation written out: a few ε relative (rtol 1e−12 is ×1e3 for the inner
        # solves' warm starts); atol 1e−15 ≈ 4 ε × |t| for a component that is ~0
        assert np.allclose(t, t0 - s * c.delta_e * k3_cross_t0, rtol=1e-12, atol=1e-15)
        # Paper-literal option: the difference to the default is the direct b term
        # alone, which is lateral (along ê_adv = ±y) in flight along x.
        literal = loads(c._replace(lateral_flapping=False), *args).tilt
        direct = loads(c, *args).tilt
        b_term = loads(c._replace(delta_e=0.0), *args).tilt - loads(
            c._replace(delta_e=0.0, lateral_flapping=False), *args).tilt
        # b_term is a difference of two tilts ≈ 1e−2: its x part is round-off, ≤ 2 ε × 1e−2;
        # the two differences cancel the same large parts, so they agree to ε |t| / |b| ≈ 1e−13
        # relative: rtol 1e−9 leaves ×1e4 for the inner solves' warm starts
        assert abs(b_term[0]) < 1e-15 and np.sign(b_term[1]) == -s
        assert np.allclose(direct - literal, b_term, rtol=1e-9, atol=1e-15)
