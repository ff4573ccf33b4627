"""BLDC motor, ESC and battery (docs/model.md §5; the paper's Eqs. (27)-(28)).

Drela's first-order DC motor: i = (v_m - Ω/K_V)/R_m, G_m = (i - i0)/K_Q.
The ESC clamps the applied voltage to [0, V_bus], is non-regenerative by
default and limits the current; when a current clamp acts it has lowered the
duty, so v_m is recomputed from the clamped current.  The battery is an
open-circuit voltage table against state of charge behind a resistance.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def motor(c, u, omega, v_bus):
    """One motor behind its ESC: returns (G_m, i, v_m).

    u is the commanded voltage (V), omega the rotor speed (rad/s), v_bus the
    bus voltage (V).  G_m is the motor torque on the rotor (N m), i the motor
    current (A) and v_m the voltage the ESC actually applies (V).
    """
    v_m = min(max(u, 0.0), v_bus)
    back_emf = omega / c.K_V
    i = (v_m - back_emf) / c.R_m
    clamped = False
    if not c.regenerative and i < 0.0:
        i = 0.0
        clamped = True
    if i > c.I_max:
        i = c.I_max
        clamped = True
    if clamped:                                    # the ESC lowered the duty
        v_m = back_emf + i * c.R_m
    fade = min(1.0, omega / c.friction_fade)       # friction cannot drive the rotor back
    G_m = (i - c.i0 * fade) / c.K_Q
    return G_m, i, v_m


@njit(cache=True)
def open_circuit_voltage(c, soc):
    """Pack open-circuit voltage: cells × linear interpolation of the OCV table."""
    tab = c.soc_table
    ocv = c.ocv_table
    n = tab.shape[0]
    if soc <= tab[0]:
        return c.cells * ocv[0]
    if soc >= tab[n - 1]:
        return c.cells * ocv[n - 1]
    k = 0
    while tab[k + 1] < soc:
        k += 1
    f = (soc - tab[k]) / (tab[k + 1] - tab[k])
    return c.cells * (ocv[k] + f * (ocv[k + 1] - ocv[k]))


@njit(cache=True)
def bus_voltage(c, soc, p_bat):
    """Terminal voltage for a battery power draw p_bat (W), docs/model.md §5.

    Past the pack's power limit V_oc^2/(4 R_bat) the voltage is held at
    V_oc/2 and the ESC clamp limits the duty [N].
    """
    v_oc = open_circuit_voltage(c, soc)
    disc = v_oc * v_oc - 4.0 * c.R_bat * p_bat
    if disc < 0.0:
        return 0.5 * v_oc
    return 0.5 * (v_oc + math.sqrt(disc))
