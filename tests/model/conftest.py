"""Shared fixtures of the plant-model tests (docs/model.md).

Every expected number in these tests is copied from docs/model.md as a constant,
with the section it comes from; nothing here reads the design brief.

The tolerance of a check that quotes a *computed* number is derived from the
digits docs/model.md prints: ``printed(value, "0.041")`` accepts anything that
rounds to 0.041, i.e. half a unit of the last printed digit.
"""

from __future__ import annotations

import math
from decimal import Decimal
from typing import NamedTuple

import numpy as np
import pytest
from scipy.optimize import brentq

from sitl.model import Model
from sitl.model import dynamics as dyn
from sitl.model.rotor import rotor_loads

RHO = 1.225   # docs/model.md §6, sea-level density used by every check


def _printed(value: float, text: str) -> None:
    """Assert that ``value`` rounds to the number docs/model.md prints as ``text``."""
    expected = Decimal(text.replace("\u2212", "-"))
    half_unit = 0.5 * 10.0 ** expected.as_tuple().exponent
    tol = half_unit * (1.0 + 1e-9)
    assert abs(value - float(expected)) <= tol, (
        f"{value!r} does not round to docs/model.md's {text} (tolerance ±{half_unit:g})")


@pytest.fixture(scope="session")
def printed():
    return _printed


EPS = float(np.finfo(float).eps)      # 2.2e-16, one ulp of 1.0
# Round-off floor of max|ẋ| at a working point.  The largest single term of any row of ẋ
# there is the motor-voltage term of Ω̇, S = u/(R_m K_Q I_w) (docs/model.md §5:
# i = (u − Ω/K_V)/R_m, G_m = (i − i0)/K_Q, I_w Ω̇ = G_m − Q): 535 rad/s²/V × 4.46 V =
# 2.4e3 rad/s² at hover.  A trim evaluates u from (Ω, Q) and then Ω̇ from u: about ten
# roundings of intermediates whose sizes add up to ≈ 4.3 S, each ≤ ½ ulp, so ≲ 2.2 ε S in
# the worst case (the 1.16e−12 seen at 8 m/s on another machine is 2.2 ε S).  C = 16 leaves
# a factor 7 for the loads themselves (Q enters twice, through the warm-started thrust
# solve).  At hover, 16 ε S = 8.5e−12: still 60× below the 5e−10 rad/s² that a thrust
# solve stopping at its tolerance instead of round-off produced (docs/model.md §3.6 step 4).
TRIM_ROUNDING_C = 16
# trim_hover bisects Ω to hi − lo < 1e−13 hi (sitl/model/model.py _hover_rotor): the midpoint
# is within ½·1e−13·Ω_h of the root, which moves v̇_z by Σ_j ∂T_j/∂Ω / m ≤ 4·2T_h/(m Ω_h)
# (T ∝ Ω² at fixed inflow; inflow only lowers the slope) = 0.054 s⁻¹: ≤ 9.8e−13 m/s².
HOVER_BISECTION_REL = 1e-13


def _trim_residual_bound(c, trim) -> float:
    """Largest max|ẋ| (rows v..Ω) that a correct trim can leave, from its round-off.

    ``trim`` is a :class:`sitl.model.Trim` or the dict of ``quadsitl trim --json``.
    """
    get = trim.get if isinstance(trim, dict) else lambda key: getattr(trim, key)
    scale = float(np.max(get("voltage_V"))) / (c.R_m * c.K_Q * c.I_w)
    bound = TRIM_ROUNDING_C * EPS * scale
    if get("speed_m_s") == 0.0 and get("climb_m_s") == 0.0:
        omega = float(np.max(get("omega_rad_s")))
        slope = 4.0 * 2.0 * float(np.max(get("thrust_N"))) / (c.mass * omega)
        bound = max(bound, 2.0 * slope * 0.5 * HOVER_BISECTION_REL * omega)   # ×2 safety
    return bound


@pytest.fixture(scope="session")
def trim_residual_bound():
    """``trim_residual_bound(c, trim)``: the round-off bound on ``trim.residual``."""
    return _trim_residual_bound


@pytest.fixture(scope="session")
def model() -> Model:
    """The paper's vehicle, extended variant, '+' layout."""
    return Model()


@pytest.fixture(scope="session")
def simple_model() -> Model:
    return Model(variant="simple_thrust")


@pytest.fixture(scope="session")
def hover(model):
    return model.trim_hover()


@pytest.fixture(scope="session")
def omega_h(hover) -> float:
    return float(hover.omega_rad_s[0])


@pytest.fixture(scope="session")
def u_h(hover) -> float:
    return float(hover.voltage_V[0])


@pytest.fixture(scope="session")
def thrust_h(hover) -> float:
    return float(hover.thrust_N[0])


@pytest.fixture(scope="session")
def v_h(model, thrust_h) -> float:
    """Hover induced velocity sqrt(T_h/(2 rho A)) (docs/model.md §3.2)."""
    return math.sqrt(thrust_h / (2.0 * RHO * model.c.disk_area))


class RotorLoads(NamedTuple):
    force_b: np.ndarray     # F_j, body axes, N
    hub_moment_b: np.ndarray
    torque: float           # Q_j, N m
    thrust: float           # T_j, N
    v_i: float              # induced velocity, m/s
    tilt: np.ndarray        # tip-path-plane tilt vector t_j (x, y), from M_hub = k_β t × k3
    h_force_b: np.ndarray   # in-plane H force (x, y), F_j - T_j n_j


def _loads(c, s, omega, v_hub=(0.0, 0.0, 0.0), w_b=(0.0, 0.0, 0.0), rho=RHO,
           t_guess=2.45) -> RotorLoads:
    out = rotor_loads(c, float(s), float(v_hub[0]), float(v_hub[1]), float(v_hub[2]),
                      float(w_b[0]), float(w_b[1]), float(w_b[2]), float(omega), float(rho),
                      float(t_guess))
    force = np.array(out[0:3])
    moment = np.array(out[3:6])
    k_beta = c.k_beta_per_omega2 * max(omega, c.omega_min) ** 2
    scale = min(1.0, (omega / c.omega_min) ** 2)
    # M_hub = k_β (t × k3) = k_β (t_y, -t_x, 0)  (docs/model.md §4.4)
    tilt = np.array([-moment[1], moment[0]]) / (k_beta * scale) if k_beta > 0 else np.zeros(2)
    inv_n = 1.0 / math.sqrt(1.0 + tilt @ tilt)
    h_force = force[0:2] - out[7] * tilt * inv_n
    return RotorLoads(force, moment, out[6], out[7], out[8], tilt, h_force)


@pytest.fixture(scope="session")
def loads():
    """One rotor's loads: ``loads(c, s, omega, v_hub=..., w_b=..., rho=...)``."""
    return _loads


@pytest.fixture(scope="session")
def omega_for_thrust(model, omega_h):
    """Rotor speed at which one rotor gives ``thrust`` at climb V_c and in-plane V_ip."""
    c = model.c

    def solve(thrust, v_climb, v_inplane=0.0):
        def f(omega):
            return _loads(c, -1.0, omega, (v_inplane, 0.0, -v_climb)).thrust - thrust
        # T(Ω) increases monotonically at fixed V_c; near z = -2 it touches the
        # target with a vanishing slope (the windmill branch's vertical tangent,
        # docs/model.md §3.3), hence the generous iteration limit.
        return brentq(f, c.omega_min, 10.0 * omega_h, xtol=1e-12, maxiter=500)

    return solve


@pytest.fixture(scope="session")
def inertia(model) -> np.ndarray:
    c = model.c
    return np.diag([c.Jxx, c.Jyy, c.Jzz])


@pytest.fixture
def env():
    """docs/model.md §7 common setup: V_bus = 12.6 V constant, still air, no ground."""
    return dyn.default_env()
