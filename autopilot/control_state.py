"""The controller's state and its map from the plant's state, for every control frame.

Controller state (16, docs/model.md §8, the paper's Eq. 29)::

    x = [roll_r, pitch_r, yaw_r,      E123 angles of b relative to r (rad)
         w_x, w_y, w_z,               w = ω_{b/r}, body components (rad/s)
         Omega_1 .. Omega_4,          rotor speeds (rad/s)
         p_x, p_y, p_z,               position in the heading frame h (m)
         v_x, v_y, v_z]               velocity in h (m/s)
    u = [u_1 .. u_4]                  commanded motor voltages (V)

Plain Python and numpy: it is on the autopilot's per-frame path, and the
autopilot process does not load the model's numba kernels unless it designs
(:mod:`autopilot.linearize`, which builds on this module, checks the simulator
layout below against ``sitl.model.dynamics``).
"""

from __future__ import annotations

import math

import numpy as np

from .attitude import dcm_from_quat

# --- controller state layout ------------------------------------------------------------
C_ANG, C_W, C_OMEGA, C_P, C_V = 0, 3, 6, 10, 13
N_CTRL = 16
N_INPUT = 4

STATE_NAMES = ("roll_r", "pitch_r", "yaw_r", "w_x", "w_y", "w_z",
               "Omega_1", "Omega_2", "Omega_3", "Omega_4",
               "p_x", "p_y", "p_z", "v_x", "v_y", "v_z")
INPUT_NAMES = ("u_1", "u_2", "u_3", "u_4")

# --- simulator state layout (18) ---------------------------------------------------------
# sitl.model.dynamics' layout (p, v, q, w, Omega, state of charge): the per-frame map
# indexes the estimate's vector by these names, and flight.VehicleState.sim_vector builds
# that vector in this order. autopilot.linearize checks them against the model's.
S_P, S_V, S_Q, S_W, S_OMEGA, S_SOC = 0, 3, 6, 10, 13, 17
N_SIM = 18


def controller_state_from_sim(x: np.ndarray, R_ir: np.ndarray | None = None,
                              w_ri_r: np.ndarray | None = None) -> np.ndarray:
    """Controller state (16) of a simulator state (18): the inverse of
    :func:`autopilot.linearize.sim_state_from_controller`.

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
