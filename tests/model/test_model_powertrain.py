"""Motor, ESC and battery: docs/model.md §5, the §6 motor and vehicle figures, §7 checks 14 and 16."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from sitl.model import dynamics as dyn
from sitl.model.powertrain import bus_voltage, motor, open_circuit_voltage

V_FULL = 12.6     # V, 3S at 4.20 V per cell (§5), the §7 constant bus


def _still_air_torque(model, loads, omega):
    return loads(model.c, -1.0, omega).torque


def _steady_speed(model, loads, u, v_bus, lo, hi):
    """Ω where G_m(u, Ω) = Q(Ω) for one rotor in still air."""
    return brentq(lambda om: motor(model.c, u, om, v_bus)[0] - _still_air_torque(model, loads, om),
                  lo, hi, xtol=1e-12)


# --- §7.14 --------------------------------------------------------------------------------

def test_no_load_speed(model, printed):
    """§7.14: Ω_0 = K_V (V − i0 R_m) = 1438.5 rad/s at 12.6 V, where G_m = 0."""
    c = model.c
    omega_0 = brentq(lambda om: motor(c, V_FULL, om, V_FULL)[0], 100.0, 3000.0, xtol=1e-12)
    printed(omega_0, "1438.5")
    # brentq stops within xtol + 4 ε |Ω| = 1e−12 + 1.3e−12 rad/s: 1.6e−15 relative; rel 1e−12
    # is ×600 that and 7e10 below leaving i0 out (i0 R_m/V = 7 %)
    assert omega_0 == pytest.approx(c.K_V * (V_FULL - c.i0 * c.R_m), rel=1e-12)


def test_motor_step_response(model, loads, omega_h, u_h, printed):
    """§7.14: shaft fixed (I_w Ω̇ = G_m − Q), 0.1 V step from hover: 63 % rise in 120 ± 2 ms.

    Explicit Euler at 1e−4 s as docs/model.md (computed 119.9 ms); 63 % is 1 − 1/e.
    """
    c = model.c
    u = u_h + 0.1
    omega_end = _steady_speed(model, loads, u, V_FULL, omega_h, omega_h + 50.0)
    target = omega_h + (1.0 - math.exp(-1.0)) * (omega_end - omega_h)
    dt, t, omega = 1e-4, 0.0, omega_h
    while omega < target:
        previous = omega
        g_m = motor(c, u, omega, V_FULL)[0]
        omega += dt * (g_m - _still_air_torque(model, loads, omega)) / c.I_w
        t += dt
        assert t < 1.0
    t63 = t - dt + dt * (target - previous) / (omega - previous)
    # docs/model.md §7.14's own acceptance band, 120 ± 2 ms (the model's τ, not numerics):
    # Euler at dt = 1e−4 s ≪ τ moves t63 by ~ dt/2 = 0.05 ms, 40× inside it
    assert abs(t63 - 0.120) <= 0.002
    printed(t63 * 1e3, "119.9")


def test_time_constant_and_gains(model, loads, omega_h, printed):
    """§6: τ = I_w/(∂Q/∂Ω + 1/(K_V K_Q R_m)) = 6e−5/(2.188e−4 + 2.787e−4) = 120.6 ms.

    Static gain 64.4 rad/s per V; ∂T/∂Ω = 0.01358 N s at hover.
    """
    c = model.c
    h = 1e-3
    dq = (loads(c, -1.0, omega_h + h).torque - loads(c, -1.0, omega_h - h).torque) / (2 * h)
    dt = (loads(c, -1.0, omega_h + h).thrust - loads(c, -1.0, omega_h - h).thrust) / (2 * h)
    back_emf = 1.0 / (c.K_V * c.K_Q * c.R_m)
    printed(dq, "2.188e-4")
    printed(back_emf, "2.787e-4")
    printed(c.I_w / (dq + back_emf) * 1e3, "120.6")
    printed((1.0 / (c.K_Q * c.R_m)) / (dq + back_emf), "64.4")    # ∂Ω/∂u at G_m = Q
    printed(dt, "0.01358")


# --- §6 hover and maximum thrust ------------------------------------------------------------

def test_hover_motor_point(model, hover, omega_h, printed):
    """§6: 4.463 V, 5.09 A, 22.7 W per motor (efficiency 0.63); 90.9 W for the vehicle."""
    c = model.c
    g_m, i, v_m = motor(c, hover.voltage_V[0], omega_h, V_FULL)
    printed(v_m, "4.463")
    printed(i, "5.09")
    printed(v_m * i, "22.7")
    printed(g_m * omega_h / (v_m * i), "0.63")
    printed(hover.power_el_W, "90.9")
    # battery current at 11.1 V: 8.6 A, about 28 min on 80 % of 5 Ah
    i_bat = hover.power_el_W / c.eta_esc / 11.1
    printed(i_bat, "8.6")
    printed(0.8 * c.capacity_Ah / i_bat * 60.0, "28")


@pytest.mark.parametrize("v_bus, omega_txt, thrust_txt, current_txt, tw_txt", [
    (12.6, "779", "11.41", "22.4", "4.65"), (11.1, None, None, None, "3.90")])
def test_maximum_thrust(model, loads, omega_h, printed, v_bus, omega_txt, thrust_txt,
                        current_txt, tw_txt):
    """§6: full duty without sag: 12.6 V → Ω = 779, T = 11.41 N, 22.4 A, T/W = 4.65.

    At 11.1 V, T/W = 3.90.
    """
    c = model.c
    omega = _steady_speed(model, loads, v_bus, v_bus, omega_h, 3000.0)
    thrust = loads(c, -1.0, omega).thrust
    if omega_txt:
        printed(omega, omega_txt)
        printed(thrust, thrust_txt)
        printed(motor(c, v_bus, omega, v_bus)[1], current_txt)
    printed(4.0 * thrust / (c.mass * c.g), tw_txt)


def test_maximum_thrust_with_sag(model, loads, omega_h, printed):
    """§6: fixed point of the §5 sag equation at SoC = 1, full duty: 11.16 V, T/W = 3.93, 80 A."""
    c = model.c
    p_bat = 0.0
    for _ in range(60):
        v_bus = bus_voltage(c, 1.0, p_bat)
        omega = _steady_speed(model, loads, v_bus, v_bus, omega_h, 3000.0)
        _, i, v_m = motor(c, v_bus, omega, v_bus)
        p_bat = 4.0 * v_m * i / c.eta_esc
    # converged: 1e−9 V is 2e−7 of the 0.005 V that §6's "11.16" resolves, and 1e5 above
    # the round-off of V_oc ± √(V_oc² − 4 R p) (≈ ε V_oc² / √disc ≈ 1e−14 V)
    assert abs(bus_voltage(c, 1.0, p_bat) - v_bus) < 1e-9
    printed(v_bus, "11.16")
    printed(4.0 * loads(c, -1.0, omega).thrust / (c.mass * c.g), "3.93")
    printed(p_bat / v_bus, "80")


# --- §7.16 --------------------------------------------------------------------------------

def test_open_circuit_voltage_table(model, printed):
    """§5: V_oc = 3 × the linear interpolation of the cell table; 11.34 V at SoC = 0.35."""
    c = model.c
    printed(open_circuit_voltage(c, 0.35), "11.34")
    # at table points and beyond it the interpolation is 3 × an entry: one rounding,
    # ≤ ε × 12.6 V = 2.8e−15 V; 1e−12 V is ×350
    assert open_circuit_voltage(c, 1.0) == pytest.approx(3 * 4.20, abs=1e-12)
    assert open_circuit_voltage(c, 0.0) == pytest.approx(3 * 3.27, abs=1e-12)
    assert open_circuit_voltage(c, 0.05) == pytest.approx(3 * 3.61, abs=1e-12)
    assert open_circuit_voltage(c, 1.5) == open_circuit_voltage(c, 1.0)


def test_battery_sag(model, hover, env, printed):
    """§7.16: SoC = 0.35, P_bat = 4 u_h i_h/η = 95.657 W from the previous step.

    V_bus = 11.18607 V, I_bat = 8.5515 A, SȮC = −4.7508e−4 1/s, through the
    kernel's step (battery on) and derivative.
    """
    p_bat = 4.0 * hover.voltage_V[0] * hover.current_A[0] / model.c.eta_esc
    printed(p_bat, "95.657")
    printed(bus_voltage(model.c, 0.35, p_bat), "11.18607")
    env[dyn.ENV_BATTERY_ON] = 1.0
    x = hover.state.copy()
    x[dyn.X_SOC] = 0.35
    model.aux[dyn.AUX_PBAT] = p_bat                     # the previous step's value
    x1 = model.step(x, hover.voltage_V, env, 1e-3)
    v_bus = env[dyn.ENV_VBUS]
    printed(v_bus, "11.18607")
    printed(model.aux[dyn.AUX_PBAT], "95.657")
    printed(model.aux[dyn.AUX_PBAT] / v_bus, "8.5515")
    printed(model.derivative(x, hover.voltage_V, env)[dyn.X_SOC], "-4.7508e-4")
    printed((x1[dyn.X_SOC] - 0.35) / 1e-3, "-4.7508e-4")


def test_battery_power_limit(model, printed):
    """§7.16: V_oc²/(4 R_bat) = 1786.0 W at SoC = 0.35; any larger P_bat gives V_oc/2 = 5.670 V."""
    c = model.c
    limit = open_circuit_voltage(c, 0.35) ** 2 / (4 * c.R_bat)
    printed(limit, "1786.0")
    printed(bus_voltage(c, 0.35, limit * (1 + 1e-9)), "5.670")
    printed(bus_voltage(c, 0.35, 5000.0), "5.670")
    assert bus_voltage(c, 0.35, limit * (1 - 1e-6)) > 5.67       # continuous below the limit


def test_esc_current_clamp(model, omega_h, printed):
    """§7.16: u = 12.6 V at Ω_h demands 36.385 A, clamped to 30 A.

    v_m = 10.9399 V, P_el = 328.20 W (not u·i = 378.0 W), G_m = 0.24708 N m.
    """
    c = model.c
    printed((V_FULL - omega_h / c.K_V) / c.R_m, "36.385")
    g_m, i, v_m = motor(c, V_FULL, omega_h, V_FULL)
    assert i == 30.0
    printed(v_m, "10.9399")
    printed(v_m * i, "328.20")
    printed(g_m, "0.24708")
    # i == 30 exactly (above): 12.6 × 30 is 378 up to one rounding (6e−14); 0.05 W is the
    # precision §7.16 quotes, and v_m i = 328.2 W is 50 W away
    assert abs(V_FULL * i - 378.0) < 0.05 and v_m * i < V_FULL * i    # not u·i


def test_esc_non_regenerative_clamp(model, omega_h, printed):
    """§7.16: u = 2 V at Ω_h gives i = 0, v_m = Ω/K_V = 3.1399 V, P_el = 0.

    G_m = −i0/K_Q = −0.00292 N m (friction only).
    """
    c = model.c
    g_m, i, v_m = motor(c, 2.0, omega_h, V_FULL)
    assert i == 0.0
    printed(v_m, "3.1399")
    printed(g_m, "-0.00292")
    regen = c._replace(regenerative=True)                    # an ESC with active braking
    assert motor(regen, 2.0, omega_h, V_FULL)[1] < -4.0


def test_voltage_clamp_and_friction_fade(model, printed):
    """§5: v_m = clamp(u, 0, V_bus); i0 fades linearly below 10 rad/s.

    So G_m(Ω = 0) has no friction term.
    """
    c = model.c
    assert motor(c, 20.0, 1000.0, 11.0)[2] == 11.0          # 8.9 A: below the current limit
    assert motor(c, -3.0, 0.0, 11.0)[1] == 0.0
    g0 = motor(c, 5.0, 0.0, V_FULL)[0]
    printed(g0, "0.1603")                                     # §7.5: 5 V/(R_m K_Q), no i0
    g5 = motor(c, 5.0, 5.0, V_FULL)[0]
    i5 = (5.0 - 5.0 / c.K_V) / c.R_m
    # the same 5 operations in the kernel's order: ≤ 5 ε = 1.1e−15 relative, ×9
    assert g5 == pytest.approx((i5 - 0.5 * c.i0) / c.K_Q, rel=1e-14)
