"""Numerical linearization of the model about a trim, in the controller's state.

The controller state and its map from the plant's state are
:mod:`autopilot.control_state` (re-exported here); this module adds the map back
to the plant's state and the derivative the design differentiates.

Wiring of one evaluation of the controller-state derivative::

    x (16) ──▶ R_ib = R_ir R_brᵀ, ω = w + R_br ω_{r/i}, p = R_ih p^h, v = R_ih v^h
                         │ simulator state (18)
                         ▼
    u (4) ──▶  sitl.model derivative (battery off: V_bus held)
                         │ ẋ_sim
                         ▼
    ẋ (16) ◀── Eq. (3) angle rates from w, ẇ = ω̇, Ω̇, ṗ^h = v^h, v̇^h = R_ihᵀ v̇

At design time R_ir = I and r does not rotate, so h = i, ω = w and ẇ = ω̇.
The derivative is differentiated by central differences about a trim
(:func:`linearize`), giving ẋ = A δx + B δu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.model import Model, default_env
from sitl.model import dynamics as dyn
from sitl.model.frames import dcm_br_from_e123, e123_rates, heading_of, quat_from_dcm, rot3

# (INPUT_NAMES, STATE_NAMES and controller_state_from_sim are re-exported for the design
# layer: autopilot.design, autopilot.verify)
from .control_state import (C_ANG, C_OMEGA, C_P, C_V, C_W, INPUT_NAMES, N_CTRL,  # noqa: F401
                            N_INPUT, N_SIM, S_OMEGA, S_P, S_Q, S_SOC, S_V, S_W, STATE_NAMES,
                            controller_state_from_sim)

# --- the layouts (autopilot.control_state), checked against the model's --------------------
if (S_P, S_V, S_Q, S_W, S_OMEGA, S_SOC, N_SIM) != (dyn.X_P, dyn.X_V, dyn.X_Q, dyn.X_W,
                                                     dyn.X_OMEGA, dyn.X_SOC, dyn.N_STATE):
    raise ImportError("sitl.model.dynamics changed its state layout; update "
                      "autopilot.control_state and VehicleState.sim_vector together")

# Design steps are 1e-6 relative (docs/model.md §8); the rotor solves converge to
# round-off (exact_constants), so the difference-quotient noise is ~1e-16/1e-6 = 1e-10
# relative to the largest term of a row.
REL_STEP = 1e-6


class LinearizationError(RuntimeError):
    """The working point is not a trim, or the Jacobian came out non-finite."""


def _heading_dcm(R_ir: np.ndarray) -> np.ndarray:
    """R_ih = R3(ψ_ri)ᵀ: the yaw-only part of r (docs/model.md §1, frame h)."""
    return rot3(heading_of(R_ir)).T


def sim_state_from_controller(xc: np.ndarray, R_ir: np.ndarray | None = None,
                              w_ri_r: np.ndarray | None = None, soc: float = 1.0) -> np.ndarray:
    """Simulator state (18) of a controller state (16) for the reference frame R_ir.

    Parameters
    ----------
    xc : (16,) array
        Controller state, layout of this module.
    R_ir : (3, 3) array, optional
        Orientation of r (r-components to NED); identity by default (design).
    w_ri_r : (3,) array, optional
        ω_{r/i} in r components, rad/s; zero by default.
    soc : float
        State of charge written to the simulator state.
    """
    xc = np.asarray(xc, dtype=float)
    R_ir = np.eye(3) if R_ir is None else np.asarray(R_ir, dtype=float)
    R_br = dcm_br_from_e123(xc[C_ANG], xc[C_ANG + 1], xc[C_ANG + 2])
    R_ib = R_ir @ R_br.T
    w_b = xc[C_W:C_W + 3].copy()
    if w_ri_r is not None:
        # Eq. (2): ω_{b/i} = ω_{b/r} + R_br ω_{r/i}
        w_b = w_b + R_br @ np.asarray(w_ri_r, dtype=float)
    R_ih = _heading_dcm(R_ir)
    x = np.zeros(dyn.N_STATE)
    x[dyn.X_P:dyn.X_P + 3] = R_ih @ xc[C_P:C_P + 3]
    x[dyn.X_V:dyn.X_V + 3] = R_ih @ xc[C_V:C_V + 3]
    x[dyn.X_Q:dyn.X_Q + 4] = quat_from_dcm(R_ib)
    x[dyn.X_W:dyn.X_W + 3] = w_b
    x[dyn.X_OMEGA:dyn.X_OMEGA + 4] = xc[C_OMEGA:C_OMEGA + 4]
    x[dyn.X_SOC] = soc
    return x


def design_env(v_bus: float = 12.6) -> np.ndarray:
    """The environment of the design: still air, no ground, battery off (constant V_bus, §5)."""
    return default_env(v_bus=v_bus, battery_on=False, ground_z=math.inf)


def exact_constants(model: Model):
    """The model's kernel constants with the rotor solves converged to round-off.

    The simulator stops each thrust solve at |φ| < 1e-12 max(1, T0) and may return
    its warm start unchanged (docs/model.md §3.6); a difference quotient of such
    evaluations carries the warm state.  With ``exact_solve`` every solve starts
    from the same point and runs to round-off, so ẋ is a function of (x, u) alone.
    """
    return model.c._replace(exact_solve=True)


def controller_derivative(model: Model, xc: np.ndarray, u: np.ndarray,
                          env: np.ndarray | None = None, constants=None) -> np.ndarray:
    """ẋ of the controller state at R_ir = I (so h = i and ω = w), battery off.

    Evaluated with converged rotor solves (:func:`exact_constants`, or ``constants``
    when given), independent of the model's warm starts.
    """
    env = design_env() if env is None else env
    c = exact_constants(model) if constants is None else constants
    x = sim_state_from_controller(xc)
    xd = dyn.derivative(x, np.asarray(u, dtype=float), c, env, np.zeros(4),
                        np.zeros(dyn.N_AUX), False)
    out = np.empty(N_CTRL)
    out[C_ANG:C_ANG + 3] = e123_rates(xc[C_ANG], xc[C_ANG + 1], xc[C_ANG + 2],
                                      xc[C_W:C_W + 3])                     # Eq. (3)
    out[C_W:C_W + 3] = xd[dyn.X_W:dyn.X_W + 3]        # r fixed: ẇ = ω̇
    out[C_OMEGA:C_OMEGA + 4] = xd[dyn.X_OMEGA:dyn.X_OMEGA + 4]
    out[C_P:C_P + 3] = xc[C_V:C_V + 3]
    out[C_V:C_V + 3] = xd[dyn.X_V:dyn.X_V + 3]
    return out


def working_point(trim) -> tuple[np.ndarray, np.ndarray]:
    """(x_0, u_0) of a :class:`sitl.model.Trim`: the paper's Eq. (30) generalised.

    x_0 = [roll_r, pitch_r, 0; 0, 0, 0; Ω_1..4; 0, 0, 0; V, 0, −V_z] with the
    position entries zero (they hold the error to the held/reference position).
    """
    x0 = np.zeros(N_CTRL)
    x0[C_ANG] = trim.roll_rad
    x0[C_ANG + 1] = trim.pitch_rad
    x0[C_OMEGA:C_OMEGA + 4] = trim.omega_rad_s
    x0[C_V:C_V + 3] = (trim.speed_m_s, 0.0, -trim.climb_m_s)
    return x0, np.asarray(trim.voltage_V, dtype=float).copy()


@dataclass(frozen=True)
class Linearization:
    """ẋ = A δx + B δu about (x0, u0); ``residual``: max|ẋ| there, ṗ rows excluded."""
    A: np.ndarray
    B: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    residual: float


def linearize(model: Model, trim, env: np.ndarray | None = None,
              rel_step: float = REL_STEP, residual_limit: float = 1e-9) -> Linearization:
    """Central-difference Jacobians of :func:`controller_derivative` about a trim.

    Every evaluation uses converged rotor solves (:func:`exact_constants`), so the
    Jacobians do not depend on the model's warm starts.

    Each state and input k is stepped by ``rel_step * max(1, |x_k|)``
    (docs/model.md §8), so Ω (≈ 361 rad/s) gets a step of 3.6e−4 rad/s and a
    voltage one of 4.5e−6 V.

    Raises
    ------
    LinearizationError
        The point is not a trim (max|ẋ| over all rows but ṗ above
        ``residual_limit``) or a Jacobian entry is not finite.
    """
    env = design_env() if env is None else env
    c = exact_constants(model)
    x0, u0 = working_point(trim)
    f0 = controller_derivative(model, x0, u0, env, c)
    residual = float(np.max(np.abs(np.delete(f0, np.s_[C_P:C_P + 3]))))
    if not residual <= residual_limit:
        raise LinearizationError(
            f"working point at V = {trim.speed_m_s:g} m/s, Vz = {trim.climb_m_s:g} m/s is not "
            f"a trim: max|xdot| = {residual:.3g} (limit {residual_limit:g})")
    A = np.empty((N_CTRL, N_CTRL))
    B = np.empty((N_CTRL, N_INPUT))
    for k in range(N_CTRL):
        h = rel_step * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        A[:, k] = (controller_derivative(model, xp, u0, env, c)
                   - controller_derivative(model, xm, u0, env, c)) / (2.0 * h)
    for k in range(N_INPUT):
        h = rel_step * max(1.0, abs(u0[k]))
        up, um = u0.copy(), u0.copy()
        up[k] += h
        um[k] -= h
        B[:, k] = (controller_derivative(model, x0, up, env, c)
                   - controller_derivative(model, x0, um, env, c)) / (2.0 * h)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise LinearizationError(
            f"non-finite Jacobian at V = {trim.speed_m_s:g} m/s, Vz = {trim.climb_m_s:g} m/s")
    return Linearization(A, B, x0, u0, residual)
