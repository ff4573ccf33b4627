"""The controller's state, its map to the plant's state, and numerical linearization.

Controller state (16, docs/model.md §8, the paper's Eq. 29)::

    x = [roll_r, pitch_r, yaw_r,      E123 angles of b relative to r (rad)
         w_x, w_y, w_z,               w = ω_{b/r}, body components (rad/s)
         Omega_1 .. Omega_4,          rotor speeds (rad/s)
         p_x, p_y, p_z,               position in the heading frame h (m)
         v_x, v_y, v_z]               velocity in h (m/s)
    u = [u_1 .. u_4]                  commanded motor voltages (V)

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

from .attitude import dcm_from_quat

# --- controller state layout ------------------------------------------------------------
C_ANG, C_W, C_OMEGA, C_P, C_V = 0, 3, 6, 10, 13
N_CTRL = 16
N_INPUT = 4

STATE_NAMES = ("roll_r", "pitch_r", "yaw_r", "w_x", "w_y", "w_z",
               "Omega_1", "Omega_2", "Omega_3", "Omega_4",
               "p_x", "p_y", "p_z", "v_x", "v_y", "v_z")
STATE_UNITS = ("rad",) * 3 + ("rad/s",) * 3 + ("rad/s",) * 4 + ("m",) * 3 + ("m/s",) * 3
INPUT_NAMES = ("u_1", "u_2", "u_3", "u_4")

# --- simulator state layout (18) ---------------------------------------------------------
# sitl.model.dynamics' layout, read once at import: the per-frame map
# (controller_state_from_sim) indexes the estimate's vector by these names, not the model
# module, and flight.VehicleState.sim_vector builds that vector in this order
# (p, v, q, w, Omega, state of charge), which is checked here.
S_P, S_V, S_Q, S_W, S_OMEGA, S_SOC = dyn.X_P, dyn.X_V, dyn.X_Q, dyn.X_W, dyn.X_OMEGA, dyn.X_SOC
N_SIM = dyn.N_STATE
if (S_P, S_V, S_Q, S_W, S_OMEGA, S_SOC, N_SIM) != (0, 3, 6, 10, 13, 17, 18):
    raise ImportError("sitl.model.dynamics changed its state layout; update "
                      "autopilot.linearize and VehicleState.sim_vector together")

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


def controller_state_from_sim(x: np.ndarray, R_ir: np.ndarray | None = None,
                              w_ri_r: np.ndarray | None = None) -> np.ndarray:
    """Controller state (16) of a simulator state (18): the inverse of the map above.

    The angles are E123 of b relative to r, extracted exactly as the
    linearization perturbs them (docs/model.md §1: linearise and feed back with the
    same extraction).  Written in plain floats (it runs every control frame):
    R_ib is ``attitude.dcm_from_quat`` (the matrix of ``frames.dcm_from_quat``),
    R_br = R_ibᵀ R_ir, the angles are ``frames.e123_from_dcm_br``, and p, v are
    rotated by R_hi = R3(ψ_ri).
    """
    return np.array(controller_state_list(np.asarray(x, dtype=float).tolist(), R_ir, w_ri_r))


def controller_state_list(xs: list, R_ir=None, w_ri_r=None) -> list:
    """:func:`controller_state_from_sim` of a simulator state given as a list of floats,
    as a list (the LQR's feedback builds on it every frame without a numpy round trip)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = dcm_from_quat(*xs[S_Q:S_Q + 4])
    if R_ir is None:
        b = ((a00, a10, a20), (a01, a11, a21), (a02, a12, a22))       # R_ibᵀ
        c, s = 1.0, 0.0
    else:
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R_ir, float).tolist()
        b = ((a00 * r00 + a10 * r10 + a20 * r20, a00 * r01 + a10 * r11 + a20 * r21,
              a00 * r02 + a10 * r12 + a20 * r22),
             (a01 * r00 + a11 * r10 + a21 * r20, a01 * r01 + a11 * r11 + a21 * r21,
              a01 * r02 + a11 * r12 + a21 * r22),
             (a02 * r00 + a12 * r10 + a22 * r20, a02 * r01 + a12 * r11 + a22 * r21,
              a02 * r02 + a12 * r12 + a22 * r22))
        psi = math.atan2(r10, r00)                    # attitude.heading_of_dcm(R_ir)
        c, s = math.cos(psi), math.sin(psi)
    pitch = math.asin(max(-1.0, min(1.0, b[2][0])))
    roll = math.atan2(-b[2][1], b[2][2])
    yaw = math.atan2(-b[1][0], b[0][0])
    wx, wy, wz = xs[S_W:S_W + 3]
    if w_ri_r is not None:                            # ω_{b/r} = ω_{b/i} − R_br ω_{r/i}
        rx, ry, rz = np.asarray(w_ri_r, dtype=float).tolist()
        wx -= b[0][0] * rx + b[0][1] * ry + b[0][2] * rz
        wy -= b[1][0] * rx + b[1][1] * ry + b[1][2] * rz
        wz -= b[2][0] * rx + b[2][1] * ry + b[2][2] * rz
    px, py, pz, vx, vy, vz = xs[S_P:S_P + 3] + xs[S_V:S_V + 3]
    return [roll, pitch, yaw, wx, wy, wz, *xs[S_OMEGA:S_OMEGA + 4],
            c * px + s * py, -s * px + c * py, pz,
            c * vx + s * vy, -s * vx + c * vy, vz]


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
