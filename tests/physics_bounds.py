"""Bounds on the plant's loads derived from the model's physics, for the tests.

Load bounds, per rotor j (hub speed V_j = |v_hub,j| relative to the air, evaluation
speed Ω'_j = max(Ω_j, Ω_min), low-speed scale s_j = min(1, (Ω_j/Ω_min)^2),
docs/model.md §3.6):

- thrust: 0 <= T <= T0 when T0 > 0 and T = T0 otherwise, and by the triangle inequality on
  the §3.5 BET form |T0| <= T_b = ½ρAσa [|θ0|((Ω'R)²/3 + V²/2) + |θ_tw|((Ω'R)²/4 + V²/4)
  + ½ Ω'R V];
- induced velocity v_i = v_h w with w <= W_MAX = 2 (the §3.3/§3.4 curve peaks at 1.93 in
  the vortex ring state; checked in tests/model/test_model_physical.py) and v_h = sqrt(T_b/(2ρA));
- H force (§3.8): |H| <= ρAΩ'Rσ [C_d0/4 + (a/4)|λ|·|θ0 + θ_tw/2|] V with
  |λ| <= (V + v_i)/(Ω'R);
- hub moment (§4.4, §4.5): |M_hub| <= k_β(Ω') t_max;
- motor reaction: |G_m| <= (I_max + i0)/K_Q (the ESC clamps 0 <= i <= I_max, §5);
- body drag: |D| <= ½ρ max(C_dA) |v_a|².

So |m v̇ − m g e3| <= Σ_j s_j (T_b + H_b) + |D| and |J_B ω̇ + ω × H| <= Σ_j s_j(|r_j|(T_b +
H_b) + k_β(Ω') t_max) + 4 (I_max + i0)/K_Q, with H = Jω + I_w Σ s_j Ω_j k3 (docs/model.md §2).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.model import dynamics as dyn
from sitl.model.rotor import TILT_MAX

W_MAX = 2.0
RHO = 1.225


def load_bounds(c, x, env):
    """(force bound N, moment bound N m) of the module docstring at state x."""
    R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    v_air_b = R.T @ (x[dyn.X_V:dyn.X_V + 3] - env[dyn.ENV_WIND:dyn.ENV_WIND + 3])
    w = x[dyn.X_W:dyn.X_W + 3]
    A = c.disk_area
    bet = 0.5 * RHO * A * c.sigma * c.lift_slope
    force = 0.5 * RHO * max(c.cdA_x, c.cdA_y, c.cdA_z) * float(v_air_b @ v_air_b)
    moment = 4.0 * (c.I_max + c.i0) / c.K_Q
    for j in range(4):
        V = float(np.linalg.norm(v_air_b + np.cross(w, c.rotor_pos[j])))
        om = max(x[dyn.X_OMEGA + j], c.omega_min)
        scale = min(1.0, (x[dyn.X_OMEGA + j] / c.omega_min) ** 2)
        OR = om * c.R
        t_b = bet * (abs(c.theta0) * (OR * OR / 3.0 + 0.5 * V * V)
                     + abs(c.theta_tw) * 0.25 * (OR * OR + V * V) + 0.5 * OR * V)
        v_i = W_MAX * math.sqrt(t_b / (2.0 * RHO * A))
        lam = (V + v_i) / OR
        h_b = RHO * A * OR * c.sigma * (0.25 * c.cd0 + 0.25 * c.lift_slope * lam
                                        * abs(c.theta0 + 0.5 * c.theta_tw)) * V
        k_beta = c.k_beta_per_omega2 * om * om
        force += scale * (t_b + h_b)
        moment += scale * (float(np.linalg.norm(c.rotor_pos[j])) * (t_b + h_b)
                           + k_beta * TILT_MAX)
    return force, moment


def aero_load_norms(model, x, u, env):
    """(|F|, |M|) of the air and the motors on the body at (x, u), the ground left out.

    F = m v̇ − m g e3 rotated to body axes, M = J_B ω̇ + ω × H (docs/model.md §2, extended
    model), both from the plant's own derivative; compare them with :func:`load_bounds`.
    """
    c = model.c
    env = env.copy()
    env[dyn.ENV_GROUND_Z] = math.inf
    xd = model.derivative(x, u, env, record=False)
    R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    f = R.T @ (c.mass * (xd[dyn.X_V:dyn.X_V + 3] - np.array([0.0, 0.0, c.g])))
    w = x[dyn.X_W:dyn.X_W + 3]
    omega_sum = float(c.spin @ x[dyn.X_OMEGA:dyn.X_OMEGA + 4])
    H = np.array([c.Jxx * w[0], c.Jyy * w[1], c.Jzz * w[2] + c.I_w * omega_sum])
    J_B = np.array([c.Jxx, c.Jyy, c.Jzz - 4.0 * c.I_w])
    m = J_B * xd[dyn.X_W:dyn.X_W + 3] + np.cross(w, H)
    return float(np.linalg.norm(f)), float(np.linalg.norm(m))
