"""Working points: docs/model.md §6 steady-flight trims, §2 simple_thrust, §7 check 10, §8 trim rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model import Model, TrimError, make_state
from sitl.model import dynamics as dyn
from sitl.model.frames import dcm_br_from_e123, quat_from_dcm

# docs/model.md §6 "Steady-flight trims": (V, V_z) → extended (pitch deg, mean Ω, P_el W),
# simplified (pitch deg, mean Ω).
TRIMS = [
    ((0.0, 0.0), ("0.00", "361.09", "90.9"), ("0.00", "361.09")),   # "0°": column precision
    ((2.0, 0.0), ("-2.17", "353.35", "85.0"), ("-0.43", "361.10")),
    ((3.0, 0.0), ("-3.54", "345.73", "79.3"), ("-0.97", "361.16")),
    ((5.0, 0.0), ("-6.84", "333.88", "70.2"), ("-2.68", "361.68")),
    ((8.0, 0.0), ("-13.22", "347.42", "77.9"), ("-6.84", "364.93")),
    ((2.0, 1.0), ("-2.15", "375.47", "98.8"), ("-0.48", "362.61")),
]

# The §6 table quotes residuals max|ẋ| < 4e−13 for the reference.  In double precision that
# is the round-off floor, not a property of the model, and it moves with the machine: the
# bound is conftest.py's trim_residual_bound (16 ε S, S = the largest term of Ω̇, ≈ 8.5e−12).
# least_squares stops on gtol/xtol 1e−14 (sitl/model/model.py trim_flight): either the
# gradient is at its round-off floor, or the last step was < 1e−14 |z| ≈ 7e−12 rad/s in Ω,
# which moves ω̇ by ≤ 4 l 2T/(J_xx Ω) × 7e−12 = 6.5e−12 rad/s², inside the same bound.  Both
# stay far inside §8's acceptance bound of 1e−9 and below the 5e−10 of the warm-start bug.


def _level_state(roll, pitch, v_ned, omega):
    return make_state(v_ned=v_ned, q_ned_b=quat_from_dcm(dcm_br_from_e123(roll, pitch, 0.0).T),
                      omega=omega)


@pytest.fixture(scope="module")
def trims(model, simple_model):
    return {vv: (model.trim_flight(*vv), simple_model.trim_flight(*vv)) for vv, _, _ in TRIMS}


@pytest.mark.parametrize("point, extended, simple", TRIMS)
def test_steady_flight_trims(trims, printed, trim_residual_bound, model, point, extended,
                             simple):
    """§6 table: pitch, mean Ω and P_el (Σ u_j i_j) of both models."""
    trim_e, trim_s = trims[point]
    printed(math.degrees(trim_e.pitch_rad), extended[0])
    printed(float(np.mean(trim_e.omega_rad_s)), extended[1])
    printed(trim_e.power_el_W, extended[2])
    printed(math.degrees(trim_s.pitch_rad), simple[0])
    printed(float(np.mean(trim_s.omega_rad_s)), simple[1])
    for trim in (trim_e, trim_s):
        assert trim.residual < trim_residual_bound(model.c, trim)   # the motor is the same
        # P_el is Σ u_j i_j summed by np.dot: 4 products and 3 sums, ≤ 4 ε relative; ×~10
        assert trim.power_el_W == pytest.approx(float(np.dot(trim.voltage_V, trim.current_A)),
                                                rel=1e-14)


@pytest.mark.parametrize("variant", ["extended", "simple_thrust"])
@pytest.mark.parametrize("point", [vv for vv, _, _ in TRIMS])
def test_trim_state_is_an_equilibrium(model, simple_model, trims, env, trim_residual_bound,
                                      variant, point):
    """§8: re-evaluating ẋ at the trim stays at round-off, whatever the warm start.

    Regression: a warm start on the root used to cost 5e−10 rad/s² in Ω̇ (§3.6 step 4).
    """
    m, trim = (model, trims[point][0]) if variant == "extended" else (simple_model,
                                                                       trims[point][1])
    first = m.derivative(trim.state, trim.voltage_V, env)
    m.warm[:] = (0.5, 1.0, 3.0, 9.0)
    cold = m.derivative(trim.state, trim.voltage_V, env)
    again = m.derivative(trim.state, trim.voltage_V, env)   # warm start on the root
    for xdot in (first, cold, again):
        assert np.max(np.abs(xdot[dyn.X_V:dyn.X_SOC])) < trim_residual_bound(m.c, trim)
    # The position and attitude-rate rows are exactly the state's velocity and zero rates.
    assert np.array_equal(first[dyn.X_P:dyn.X_P + 3], trim.state[dyn.X_V:dyn.X_V + 3])


def test_five_metre_trim_details(trims, printed):
    """§6: at 5 m/s Ω = (327.9, 332.2, 343.3, 332.1) rad/s, u = (3.94, 4.01, 4.18, 4.01) V.

    The rear rotor 3 is faster: it balances the nose-up flapping moment.
    """
    trim = trims[(5.0, 0.0)][0]
    for value, text in zip(trim.omega_rad_s, ("327.9", "332.2", "343.3", "332.1")):
        printed(value, text)
    for value, text in zip(trim.voltage_V, ("3.94", "4.01", "4.18", "4.01")):
        printed(value, text)
    assert np.argmax(trim.omega_rad_s) == 2


def test_rotor_inflow_at_five_metre_trim(model, trims, loads, printed):
    """§3.1: in level trim at 5 m/s, V_c = +0.595 m/s on every rotor (the disk tilts forward)."""
    trim = trims[(5.0, 0.0)][0]
    R_ib = dcm_br_from_e123(trim.roll_rad, trim.pitch_rad, 0.0).T
    v_b = R_ib.T @ trim.state[dyn.X_V:dyn.X_V + 3]
    printed(-v_b[2], "0.595")


def test_simple_thrust_coefficients(simple_model, model, omega_h, thrust_h, printed):
    """§2: k_T = 1.881e−5 N s², k_Q = 3.030e−7 N m s², matched to the extended model at hover."""
    printed(simple_model.k_T, "1.881e-5")
    printed(simple_model.k_Q, "3.030e-7")
    assert simple_model.k_T * omega_h ** 2 == pytest.approx(thrust_h, rel=1e-12)
    assert simple_model.trim_hover().omega_rad_s[0] == pytest.approx(omega_h, rel=1e-12)


def test_simple_thrust_has_no_flapping_or_h_force(simple_model, omega_h, u_h, env):
    """§2: F_j = −k_T Ω² k3, Q_j = k_Q Ω², no H force and no flapping; body drag kept."""
    x = make_state(v_ned=(5.0, 0.0, 0.0), omega=np.full(4, omega_h))
    xdot = simple_model.derivative(x, np.full(4, u_h), env)
    assert np.all(xdot[dyn.X_W:dyn.X_W + 3] == 0.0)             # no flapping moments
    drag = -0.5 * 1.225 * 0.03 * 5.0 * 5.0                       # §6 C_dA_x = 0.03 m²
    assert xdot[dyn.X_V] == pytest.approx(drag, rel=1e-12)       # body drag only


def test_excess_power_climb(model, simple_model, trims, omega_h, u_h, env, printed):
    """§7.10: v = (3, 0, 0), own 3 m/s trim attitude, Ω_h and u_h: v̇_z = −0.82 (extended), +0.004.

    Trim pitch −3.538° (extended) and −0.966° (simple_thrust); trim Ω at 5 m/s
    is lower than hover for the extended model (333.9) and higher for simple_thrust (361.7).
    """
    for m, trim, pitch_txt, vzdot_txt in ((model, trims[(3.0, 0.0)][0], "-3.538", "-0.82"),
                                          (simple_model, trims[(3.0, 0.0)][1], "-0.966",
                                           "0.004")):
        printed(math.degrees(trim.pitch_rad), pitch_txt)
        x = _level_state(trim.roll_rad, trim.pitch_rad, (3.0, 0.0, 0.0), np.full(4, omega_h))
        printed(m.derivative(x, np.full(4, u_h), env)[dyn.X_V + 2], vzdot_txt)
    printed(float(np.mean(trims[(5.0, 0.0)][0].omega_rad_s)), "333.9")
    printed(float(np.mean(trims[(5.0, 0.0)][1].omega_rad_s)), "361.7")
    assert np.mean(trims[(5.0, 0.0)][0].omega_rad_s) < omega_h < np.mean(
        trims[(5.0, 0.0)][1].omega_rad_s)


def test_exact_zero_rotor_positions_do_not_change_trims(model, trim_residual_bound):
    """§1: hub positions with cos 270°-sized residues (1e−17) give the same trims.

    The '+' layout is stored with exact zeros; the residues of a cos/sin layout must not
    put the inner Glauert solve on a degenerate branch (§3.6 step 5), which would move the
    induced velocity by O(v_h) and Ω by O(1 rad/s).
    """
    c = model.c
    assert np.count_nonzero(c.rotor_pos[:, 0:2]) == 4             # exact 0 and ±l
    chi = np.radians([0.0, 90.0, 180.0, 270.0])
    l, h = 0.30, 0.03                                             # docs/model.md §1
    residues = np.column_stack([l * np.cos(chi), l * np.sin(chi), np.full(4, -h)])
    assert 0 < np.max(np.abs(residues - c.rotor_pos)) < 1e-16
    other = Model()
    other.c = other.c._replace(rotor_pos=residues)
    for speed, climb in ((5.0, 0.0), (2.0, 1.0)):
        a, b = model.trim_flight(speed, climb), other.trim_flight(speed, climb)
        # The residues move the loads by ~1e−17 m × T/l, far below round-off, so a and b are
        # the same equilibrium, each found to its residual r ≤ trim_residual_bound.  The
        # weakest direction in Ω is the yaw pattern (±Ω_j): it changes ω̇_z by
        # Σ_j 2Q_j/Ω_j / J_zz per rad/s (Q ∝ Ω²), so each trim's Ω is within
        # r J_zz / Σ_j (2Q_j/Ω_j) ≈ 3e−10 rad/s of the root; the two differ by at most twice
        # that (docs/model.md's 4.1e−12 was one machine's figure, not a bound).
        q_j = (a.current_A - c.i0) / c.K_Q                        # G_m = Q, friction full
        weakest = float(np.sum(2.0 * q_j / a.omega_rad_s)) / c.Jzz
        r = max(trim_residual_bound(c, a), trim_residual_bound(c, b))
        assert np.max(np.abs(a.omega_rad_s - b.omega_rad_s)) < 2.0 * r / weakest


# --- trims that do not exist --------------------------------------------------------------

def test_impossible_speed_raises_trim_error(model):
    """At 40 m/s the tilted disks climb through their own thrust: no steady flight exists."""
    with pytest.raises(TrimError, match=r"no steady flight found at speed 40 m/s") as info:
        model.trim_flight(40.0, 0.0)
    message = str(info.value)
    assert "residual" in message and "1e-9" in message and "extended" in message


@pytest.mark.parametrize("speed, climb", [(0.0, 20.0), (float("nan"), 0.0), (0.0, float("inf"))])
def test_other_impossible_trims(model, speed, climb):
    """A 20 m/s vertical climb is beyond the rotors; non-finite requests are refused outright."""
    with pytest.raises(TrimError, match=r"speed|climb"):
        model.trim_flight(speed, climb)


def test_trim_that_needs_more_than_the_battery(model):
    """A working point that needs more than 12.6 V on a motor is refused with the voltage."""
    heavy = Model()
    heavy.c = heavy.c._replace(mass=5.0)     # T/W of the 1 kg vehicle is 4.65 at 12.6 V (§6)
    with pytest.raises(TrimError, match=r"more than the full battery's 12.60 V"):
        heavy.trim_flight(0.0, 0.0)
