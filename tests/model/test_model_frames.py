"""Attitude conventions: docs/model.md §1 (E123 angles, Eq. 3) and §7 check 7."""

from __future__ import annotations

import math

import numpy as np

from sitl.model import make_state
from sitl.model import dynamics as dyn
from sitl.model.frames import (dcm_br_from_e123, dcm_from_quat, e123_from_dcm_br, e123_rates,
                               quat_from_dcm, quat_multiply, rot1, rot2, rot3)

# docs/model.md §7 check 7
ANGLES = (0.3, -0.2, 0.5)            # (roll_r, pitch_r, yaw_r), rad
W_BR = np.array([0.4, -0.7, 1.1])    # ω_{b/r}, body, rad/s


def test_e123_round_trip_and_definition():
    """§1: R_br = R3(yaw) R2(pitch) R1(roll), and the extraction formulas invert it."""
    R_br = dcm_br_from_e123(*ANGLES)
    assert np.array_equal(R_br, rot3(0.5) @ rot2(-0.2) @ rot1(0.3))
    assert np.allclose(rot1(0.3), [[1, 0, 0], [0, math.cos(0.3), math.sin(0.3)],
                                   [0, -math.sin(0.3), math.cos(0.3)]])
    # atan2/asin of products of sines and cosines: a few ε of angles < 1 rad (ε = 2.2e−16), ×~2
    assert np.allclose(e123_from_dcm_br(R_br), ANGLES, atol=1e-15)
    # pitch_r = asin(R_br[3,1]) (1-based): a frame rotation, not the aerospace 3-2-1 angles
    assert math.asin(R_br[2, 0]) == e123_from_dcm_br(R_br)[1]


def test_quaternion_dcm_round_trip():
    R_ib = dcm_br_from_e123(*ANGLES).T
    q = quat_from_dcm(R_ib)
    assert q[0] > 0 and abs(np.linalg.norm(q) - 1.0) < 1e-15       # 4 squares + sqrt: ≤ 4 ε
    assert np.allclose(dcm_from_quat(*q), R_ib, atol=1e-15)           # 2 q_i q_j sums: ≤ 4 ε


def test_kernel_quaternion_rate_is_half_q_times_omega(model, env):
    """§1: q̇ = ½ q ⊗ (0, ω), as integrated by the kernel."""
    q = quat_from_dcm(dcm_br_from_e123(*ANGLES).T)
    xdot = model.derivative(make_state(q_ned_b=q, w_b=W_BR), np.zeros(4), env)
    # the same 3 products and 2 sums in another order: ≤ 3 ε × |q||ω|/2 (0.7) = 5e−16 at
    # worst; atol 1e−16 + the default rtol 1e−5 × |q̇| ~ 1e−5 is what actually binds: a sign
    # or index error changes q̇ by O(0.1)
    assert np.allclose(xdot[dyn.X_Q:dyn.X_Q + 4], 0.5 * quat_multiply(q, np.r_[0.0, W_BR]),
                       atol=1e-16)


def test_eq3_matches_quaternion_propagation(model, env):
    """§7.7: one 1e−6 s forward step of the quaternion; Eq. 3 matches to the step's truncation (computed 4.3e−7).

    R_ir = I, so ω_{b/i} = ω_{b/r} and R_ib = R_brᵀ.  The step uses the
    kernel's q̇ (checked against ½ q ⊗ (0, ω) above).
    """
    dt = 1e-6
    q = quat_from_dcm(dcm_br_from_e123(*ANGLES).T)
    qdot = model.derivative(make_state(q_ned_b=q, w_b=W_BR), np.zeros(4), env)[dyn.X_Q:dyn.X_Q + 4]
    q1 = q + dt * qdot
    q1 /= np.linalg.norm(q1)
    angles1 = e123_from_dcm_br(dcm_from_quat(*q1).T)
    quotient = (np.array(angles1) - np.array(ANGLES)) / dt
    error = np.max(np.abs(quotient - np.array(e123_rates(*ANGLES, W_BR))))
    # forward difference: truncation ½ dt max|θ̈| with |θ̈| ≲ |ω|² sec²(pitch) = 1.94 rad/s²
    # → 9.7e−7, plus round-off ε |θ| / dt = 1e−10; ×2 → 2e−6.  A wrong Eq. 3 term is O(0.1).
    assert error < 2e-6
