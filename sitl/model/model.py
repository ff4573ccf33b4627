"""The plant model as a Python object: state helpers, derivative, step, trims (docs/model.md §8).

The compiled kernels live in :mod:`.dynamics`; this module wraps them for
the plant process, the controller design and the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import dynamics as dyn
from .frames import dcm_br_from_e123, quat_from_dcm
from .rotor import rotor_loads, rotor_loads_simple
from .vehicle import ModelTerms, Vehicle, load_vehicle, resolve_terms
from ..errors import TrimError


@dataclass(frozen=True)
class Trim:
    """A steady working point: level-heading flight at ``speed`` along x, climbing ``climb``."""
    variant: str
    speed_m_s: float
    climb_m_s: float
    roll_rad: float
    pitch_rad: float
    omega_rad_s: np.ndarray = field(repr=False)
    voltage_V: np.ndarray = field(repr=False)
    current_A: np.ndarray = field(repr=False)
    thrust_N: np.ndarray = field(repr=False)
    power_el_W: float = 0.0          # Σ u_j i_j, before the ESC efficiency
    residual: float = 0.0            # max |ẋ| over v, q, ω, Ω
    state: np.ndarray = field(default=None, repr=False)
    terms: dict = field(default_factory=dict, repr=False)   # the model terms in force

    def as_dict(self) -> dict:
        return {
            "variant": self.variant,
            "speed_m_s": self.speed_m_s,
            "climb_m_s": self.climb_m_s,
            "roll_deg": math.degrees(self.roll_rad),
            "pitch_deg": math.degrees(self.pitch_rad),
            "omega_rad_s": [float(v) for v in self.omega_rad_s],
            "omega_mean_rad_s": float(np.mean(self.omega_rad_s)),
            "voltage_V": [float(v) for v in self.voltage_V],
            "current_A": [float(v) for v in self.current_A],
            "thrust_N": [float(v) for v in self.thrust_N],
            "power_el_W": self.power_el_W,
            "residual": self.residual,
            "terms": dict(self.terms),
        }


def make_state(p_ned=(0.0, 0.0, 0.0), v_ned=(0.0, 0.0, 0.0), q_ned_b=(1.0, 0.0, 0.0, 0.0),
               w_b=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0, 0.0), soc: float = 1.0) -> np.ndarray:
    """Pack a simulator state vector (see :mod:`.dynamics` for the layout)."""
    x = np.zeros(dyn.N_STATE)
    x[dyn.X_P:dyn.X_P + 3] = p_ned
    x[dyn.X_V:dyn.X_V + 3] = v_ned
    q = np.asarray(q_ned_b, dtype=float)
    x[dyn.X_Q:dyn.X_Q + 4] = q / np.linalg.norm(q)
    x[dyn.X_W:dyn.X_W + 3] = w_b
    x[dyn.X_OMEGA:dyn.X_OMEGA + 4] = omega
    x[dyn.X_SOC] = soc
    return x


class Model:
    """The extended quadrotor of a vehicle file, in one of its variants.

    Parameters
    ----------
    vehicle : Vehicle or path or None
        ``None`` loads the paper's vehicle.
    variant : str, optional
        Overrides the vehicle file's ``model.variant``.
    """

    def __init__(self, vehicle: Vehicle | str | None = None, variant: str | None = None,
                 terms: ModelTerms | None = None):
        if not isinstance(vehicle, Vehicle):
            vehicle = load_vehicle(vehicle)
        self.vehicle = vehicle
        self.variant = variant or vehicle.model.variant
        if self.variant not in dyn.VARIANT_CODES:
            raise ValueError(f"unknown model variant {self.variant!r}; "
                             f"choose one of {', '.join(dyn.VARIANT_CODES)}")
        # The terms in force: the preset, then the vehicle file's switches (or ``terms``).
        self.terms = terms or resolve_terms(vehicle.model, self.variant, vehicle.source)
        # The quadratic model's k_T and k_Q, unless given, are matched to the BET rotor
        # at hover (§2).
        bet = dyn.build_constants(vehicle, "extended", terms=ModelTerms())
        omega_h, thrust_h, torque_h = _hover_rotor(bet)
        self.k_T = self.terms.k_T_N_s2 or thrust_h / omega_h ** 2
        self.k_Q = self.terms.k_Q_N_m_s2 or torque_h / omega_h ** 2
        self.c = dyn.build_constants(vehicle, self.variant, self.k_T, self.k_Q, self.terms)
        self.warm = np.full(4, thrust_h)
        self.aux = np.zeros(dyn.N_AUX)

    # --- kernels ---------------------------------------------------------------------
    def derivative(self, x: np.ndarray, u, env: np.ndarray | None = None,
                   record: bool = True) -> np.ndarray:
        """ẋ at (x, u); fills :attr:`aux` with the loads when ``record``."""
        env = dyn.default_env() if env is None else env
        return dyn.derivative(np.asarray(x, dtype=float), np.asarray(u, dtype=float), self.c,
                              env, self.warm, self.aux, record)

    def step(self, x: np.ndarray, u, env: np.ndarray, dt: float) -> np.ndarray:
        """One fixed step (RK4, substeps near the ground)."""
        return dyn.step(x, np.asarray(u, dtype=float), self.c, env, self.warm, self.aux, dt)

    # --- working points ----------------------------------------------------------------
    def motor_voltage_for(self, omega: float, torque: float) -> tuple[float, float]:
        """Steady-state (u, i) that holds ``omega`` against aerodynamic ``torque`` (G_m = Q)."""
        fade = min(1.0, omega / self.c.friction_fade)
        i = self.c.K_Q * torque + self.c.i0 * fade
        return omega / self.c.K_V + i * self.c.R_m, i

    def trim_hover(self) -> Trim:
        """Hover trim (docs/model.md §8): bisection on T(Ω; v = 0) = m g / 4."""
        if self.c.quadratic_thrust:
            omega = math.sqrt(self.c.mass * self.c.g / 4.0 / self.c.k_T)
        else:
            omega = _hover_rotor(self.c)[0]
        return self._finish_trim(0.0, 0.0, 0.0, 0.0, np.full(4, omega))

    def trim_flight(self, speed: float, climb: float = 0.0) -> Trim:
        """Steady flight at ``speed`` (m/s) along x and climb rate ``climb`` (m/s, up).

        Solves for (roll_r, pitch_r, Ω_1..4) with yaw_r = 0 and R_ir = I so that
        the forces and moments balance with G_m = Q (docs/model.md §8).  Raises
        :class:`TrimError` when no such point exists within the motors' reach.
        """
        if not (math.isfinite(speed) and math.isfinite(climb)):
            raise TrimError(f"speed and climb must be finite, got {speed!r}, {climb!r}")
        if speed == 0.0 and climb == 0.0:
            return self.trim_hover()
        hover = self.trim_hover()
        weight = self.c.mass * self.c.g
        v_ned = (speed, 0.0, -climb)

        def residual(z):
            roll, pitch = z[0], z[1]
            omega = z[2:6]
            x = _level_state(roll, pitch, v_ned, omega)
            u = self._steady_voltages(x)
            xd = self.derivative(x, u, record=False)
            return np.concatenate([xd[dyn.X_V:dyn.X_V + 3] * self.c.mass / weight,
                                   xd[dyn.X_W:dyn.X_W + 3]
                                   * np.array([self.c.Jxx, self.c.Jyy, self._jzz_b()]) / 0.05])

        z0 = np.concatenate([[0.0, -0.05], hover.omega_rad_s])
        from scipy.optimize import least_squares    # ~0.45 s to import: trims only
        with np.errstate(all="ignore"):
            sol = least_squares(residual, z0, method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14,
                                x_scale=np.array([0.1, 0.1, 100.0, 100.0, 100.0, 100.0]),
                                max_nfev=400)
        roll, pitch = float(sol.x[0]), float(sol.x[1])
        trim = self._finish_trim(speed, climb, roll, pitch, sol.x[2:6])
        if not np.all(np.isfinite(sol.x)) or trim.residual > 1e-9:
            raise TrimError(
                f"no steady flight found at speed {speed:g} m/s, climb {climb:g} m/s "
                f"({self.variant}): best residual max|xdot| = {trim.residual:.3g} "
                f"(needs < 1e-9) at pitch {math.degrees(pitch):.1f} deg, "
                f"mean rotor speed {np.mean(sol.x[2:6]):.0f} rad/s")
        return trim

    def terms_in_force(self) -> dict:
        """The model terms as a dict; for the quadratic rotor, the k_T and k_Q in use
        (given, or matched at hover)."""
        out = self.terms.as_dict()
        if self.terms.thrust_model == "quadratic":
            out["k_T_N_s2"], out["k_Q_N_m_s2"] = float(self.k_T), float(self.k_Q)
        return out

    def _jzz_b(self) -> float:
        return self.c.Jzz - 4.0 * self.c.I_w if self.c.rotor_momentum else self.c.Jzz

    def _steady_voltages(self, x: np.ndarray) -> np.ndarray:
        self.derivative(x, np.zeros(4), record=True)
        torques = self.aux[dyn.AUX_TORQUE:dyn.AUX_TORQUE + 4].copy()
        omega = x[dyn.X_OMEGA:dyn.X_OMEGA + 4]
        return np.array([self.motor_voltage_for(o, t)[0] for o, t in zip(omega, torques)])

    def _finish_trim(self, speed, climb, roll, pitch, omega) -> Trim:
        omega = np.asarray(omega, dtype=float)
        x = _level_state(roll, pitch, (speed, 0.0, -climb), omega)
        self.derivative(x, np.zeros(4), record=True)
        torques = self.aux[dyn.AUX_TORQUE:dyn.AUX_TORQUE + 4].copy()
        thrust = self.aux[dyn.AUX_THRUST:dyn.AUX_THRUST + 4].copy()
        ui = [self.motor_voltage_for(o, t) for o, t in zip(omega, torques)]
        u = np.array([a for a, _ in ui])
        i = np.array([b for _, b in ui])
        v_full = self.c.cells * self.c.ocv_table[-1]
        env = dyn.default_env(v_bus=max(v_full, float(np.max(u)) + 1.0))
        xd = self.derivative(x, u, env, record=False)
        residual = float(np.max(np.abs(xd[dyn.X_V:dyn.X_SOC])))
        if np.all(np.isfinite(u)) and np.max(u) > v_full:
            raise TrimError(
                f"steady flight at speed {speed:g} m/s, climb {climb:g} m/s needs "
                f"{np.max(u):.2f} V on a motor, more than the full battery's {v_full:.2f} V")
        return Trim(self.variant, float(speed), float(climb), float(roll), float(pitch),
                    omega, u, i, thrust, float(np.dot(u, i)), residual, x,
                    self.terms_in_force())


def _level_state(roll: float, pitch: float, v_ned, omega) -> np.ndarray:
    """State with R_ir = I, yaw_r = 0: R_ib = R_brᵀ."""
    R_ib = dcm_br_from_e123(roll, pitch, 0.0).T
    return make_state(v_ned=v_ned, q_ned_b=quat_from_dcm(R_ib), omega=omega)


def _hover_rotor(c) -> tuple[float, float, float]:
    """(Ω_h, T_h, Q_h) of one rotor carrying a quarter of the weight in still air."""
    target = c.mass * c.g / 4.0

    def loads(omega):
        if c.quadratic_thrust:
            return rotor_loads_simple(c, omega)
        return rotor_loads(c, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, omega, 1.225, target)

    lo, hi = c.omega_min, 100.0
    while -loads(hi)[2] < target:
        hi *= 2.0
        if hi > 1e6:
            raise TrimError("the rotor cannot carry the vehicle's weight at any speed")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if -loads(mid)[2] < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13 * hi:
            break
    omega = 0.5 * (lo + hi)
    out = loads(omega)
    return omega, -out[2], out[6]
