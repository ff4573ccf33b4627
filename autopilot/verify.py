"""In-process closed-loop check of a design on the nonlinear model (docs/model.md §8, closed-loop checks).

No MAVLink, no estimator: the controller sees the true state.  Each step::

    x_sim ──▶ controller_state_from_sim(R_ir(t)) ──▶ mode_state(+ integrators)
                                                          │
    u = clip(u0 − K (x − x0), 0, V_bus)  ◀────────────────┘
       │  held over the step (zero-order hold)
       ▼
    model.step(x_sim, u, env, dt)   (RK4; the battery as the env says)

This is a design verification tool, not the flight control loop.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sitl.model import Model, default_env
from sitl.model import dynamics as dyn

from .linearize import C_ANG, C_P, C_V, N_CTRL, controller_state_from_sim
from .lqr import layout, mode_state
from .schedule import ModeGains


class ExitStatus(enum.Enum):
    COMPLETED = "completed"
    NON_FINITE = "non-finite state"
    ATTITUDE_LIMIT = "E123 pitch_r beyond 85 deg (the angles are singular at 90 deg)"


@dataclass(frozen=True)
class ClosedLoopRun:
    """Signals of a run: sample k is at t[k]; u[k] is held over [t[k], t[k+1])."""
    t: np.ndarray            # (N+1,) s
    x: np.ndarray            # (N+1, 18) simulator states
    xc: np.ndarray           # (N+1, 16) controller states (relative to r at t[k])
    integrators: np.ndarray  # (N+1, n_I)
    u: np.ndarray            # (N, 4) applied commands after the clip, V
    u_raw: np.ndarray        # (N, 4) commands before the clip, V
    exit: ExitStatus


def simulate_closed_loop(model: Model, gains: ModeGains, x_init: np.ndarray, duration_s: float,
                         dt_s: float = 0.002, *,
                         reference_attitude: Callable[[float], np.ndarray] | None = None,
                         reference_rate: Callable[[float], np.ndarray] | None = None,
                         p_ref_h: np.ndarray | None = None, v_ref_h: np.ndarray | None = None,
                         env: np.ndarray | None = None,
                         v_bus: float | None = None) -> ClosedLoopRun:
    """Fly ``gains`` on ``model`` from ``x_init`` for ``duration_s``.

    Parameters
    ----------
    model : sitl.model.Model
        The plant (it may differ from the design model).
    gains : ModeGains
        One mode's law at one working point (``Schedule.gains(...)``).
    x_init : (18,) array
        Initial simulator state.
    duration_s, dt_s : float
        Run length and step; the control is recomputed every step and held.
    reference_attitude : callable t -> R_ir (3x3), optional
        The reference frame's orientation (identity by default).
    reference_rate : callable t -> ω_{r/i} (3,) in r components, optional
        Zero by default (a piecewise-constant reference).
    p_ref_h : (3,) array, optional
        Held position in h (hover mode) or, via its z entry, z_ref (operator
        mode); zero by default.
    v_ref_h : (3,) array, optional
        Velocity reference of the integrators in automatic mode; default the
        working point's velocity.
    env : array, optional
        Plant environment; default ``default_env(v_bus=12.6)`` (battery off,
        no ground).
    v_bus : float, optional
        Clip limit of the commands; default ``env``'s bus voltage.

    Notes
    -----
    The integrators are advanced by forward Euler with the control step.
    """
    lay = layout(gains.mode)
    env = default_env(v_bus=12.6) if env is None else env.copy()
    R_of_t = reference_attitude or (lambda t: np.eye(3))
    w_of_t = reference_rate or (lambda t: None)
    p_ref = np.zeros(3) if p_ref_h is None else np.asarray(p_ref_h, float)
    v_ref = (np.array([gains.speed_m_s, 0.0, -gains.climb_m_s]) if v_ref_h is None
             else np.asarray(v_ref_h, float))
    ref16 = np.zeros(N_CTRL)
    ref16[C_P:C_P + 3] = p_ref
    ref16[C_V:C_V + 3] = v_ref

    n = int(round(duration_s / dt_s))
    t = np.arange(n + 1) * dt_s
    xs = np.zeros((n + 1, dyn.N_STATE))
    xcs = np.zeros((n + 1, N_CTRL))
    ints = np.zeros((n + 1, len(lay.integrated)))
    us = np.zeros((n, 4))
    raw = np.zeros((n, 4))
    x = np.asarray(x_init, float).copy()
    integ = np.zeros(len(lay.integrated))
    status = ExitStatus.COMPLETED
    last = n
    for k in range(n + 1):
        R_ir = R_of_t(t[k])
        xc = controller_state_from_sim(x, R_ir, w_of_t(t[k]))
        xs[k], xcs[k], ints[k] = x, xc, integ
        if not np.all(np.isfinite(x)):
            status, last = ExitStatus.NON_FINITE, k
            break
        if abs(xc[C_ANG + 1]) > math.radians(85.0):
            status, last = ExitStatus.ATTITUDE_LIMIT, k
            break
        if k == n:
            break
        # positions enter as errors to the reference (x0's position entries are zero)
        xerr = xc.copy()
        xerr[C_P:C_P + 3] -= p_ref
        u_cmd = gains.u0 - gains.K @ (mode_state(gains.mode, xerr, integ) - gains.x0)
        lim = env[dyn.ENV_VBUS] if v_bus is None else v_bus
        u = np.clip(u_cmd, 0.0, lim)
        raw[k], us[k] = u_cmd, u
        integ = integ + dt_s * (xc[list(lay.integrated)] - ref16[list(lay.integrated)])
        x = model.step(x, u, env, dt_s)
    m = last + 1
    return ClosedLoopRun(t[:m], xs[:m], xcs[:m], ints[:m], us[:min(last, n)],
                         raw[:min(last, n)], status)
