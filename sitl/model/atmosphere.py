"""ISA troposphere (docs/model.md §9).

    T = 288.15 − 0.0065 h            K
    p = 101325 (T / 288.15)^5.2559   Pa    (5.2559 = g₀ / (287.05 · 0.0065))
    ρ = p / (287.05 T)               kg/m³

``h`` is the altitude above mean sea level in metres, ``h = h_home − p_z``
(home altitude MSL minus the NED down position relative to home).  It is not
the height above ground that the Dryden turbulence model uses.

The formulas are the troposphere layer of the ISA, good to 11 km.  They are
evaluated as written above that (no tropopause), and rejected only where they
stop meaning anything: at and above h = 288.15/0.0065 = 44 330.77 m, where T
would reach 0 K.  Plain floats and :mod:`math`, so a call costs well under a
microsecond.
"""

from __future__ import annotations

import math

T0_K = 288.15                 # sea-level temperature
P0_PA = 101325.0              # sea-level pressure
LAPSE_K_M = 0.0065            # temperature lapse rate
R_AIR_J_KG_K = 287.05         # specific gas constant of dry air
EXPONENT = 5.2559             # g₀ / (R_air · lapse), as docs/model.md §9 rounds it
H_ZERO_KELVIN_M = T0_K / LAPSE_K_M   # 44 330.77 m: T = 0 K, p = 0 Pa

_INV_EXPONENT = 1.0 / EXPONENT


def isa(h_msl_m: float) -> tuple[float, float, float]:
    """Temperature, pressure and density of the ISA troposphere.

    Parameters
    ----------
    h_msl_m : float
        Altitude above mean sea level, m.

    Returns
    -------
    (T_K, p_Pa, rho_kg_m3) : tuple of float
        Static temperature (K), static pressure (Pa), density (kg/m³).

    Raises
    ------
    ValueError
        If ``h_msl_m`` is not finite or at/above 44 330.77 m (T ≤ 0 K).
    """
    T = T0_K - LAPSE_K_M * h_msl_m
    if not (T > 0.0 and math.isfinite(T)):
        raise ValueError(f"isa: altitude {h_msl_m!r} m is outside the model "
                         f"(finite and below {H_ZERO_KELVIN_M:.2f} m)")
    p = P0_PA * (T / T0_K) ** EXPONENT
    return T, p, p / (R_AIR_J_KG_K * T)


def pressure_altitude_m(p_Pa: float) -> float:
    """Altitude MSL (m) at which the ISA troposphere has static pressure ``p_Pa``.

    The exact inverse of :func:`isa`'s pressure:
    h = (288.15/0.0065) (1 − (p/101325)^(1/5.2559)).  ``p_Pa = 0`` gives
    44 330.77 m.

    Raises
    ------
    ValueError
        If ``p_Pa`` is negative or not finite.
    """
    if not (p_Pa >= 0.0 and math.isfinite(p_Pa)):
        raise ValueError(f"pressure_altitude_m: pressure {p_Pa!r} Pa must be finite and >= 0")
    return H_ZERO_KELVIN_M * (1.0 - (p_Pa / P0_PA) ** _INV_EXPONENT)
