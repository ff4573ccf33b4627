"""Frames and attitude (docs/model.md §1).

NED inertial frame i, FRD body frame b, the paper's reference frame r.
``R_ab`` maps b-components to a-components.  Quaternions are scalar first
(Hamilton), ``q_ned_b`` rotates body vectors into NED, as in MAVLink.

Euler angles exist only for the controller: the paper's sequence E123
(about x, then y', then z''), built from frame-rotation matrices R1, R2, R3,
with ``R_br = R3(yaw_r) R2(pitch_r) R1(roll_r)``.  E123 is not the aerospace
3-2-1 sequence; linearize and feed back with the same extraction.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def dcm_from_quat(q0, q1, q2, q3):
    """R_ib (body to NED) of the unit quaternion q_ib, as a 3x3 array."""
    R = np.empty((3, 3))
    R[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    R[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    R[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    R[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    R[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    R[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    R[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    R[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    R[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    return R


@njit(cache=True)
def dcm_from_quat_unit(q0, q1, q2, q3):
    """R_ib in the 1 - 2(y² + z²) form, which assumes |q| = 1.

    The same matrix as :func:`dcm_from_quat` for a unit quaternion, different
    round-off; the plant uses it only to show that a trajectory does not depend
    on that round-off (docs/model.md §7.17).
    """
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    R[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    R[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    R[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    R[1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    R[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    R[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    R[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    R[2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    return R


def body_from_ned(q0: float, q1: float, q2: float, q3: float, x: float, y: float,
                  z: float) -> tuple[float, float, float]:
    """R_ibᵀ v for v = (x, y, z) in NED, in plain floats (the per-frame sensor and
    message paths): the columns of :func:`dcm_from_quat` dotted with v."""
    return ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * x + 2.0 * (q1 * q2 + q0 * q3) * y
            + 2.0 * (q1 * q3 - q0 * q2) * z,
            2.0 * (q1 * q2 - q0 * q3) * x + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * y
            + 2.0 * (q2 * q3 + q0 * q1) * z,
            2.0 * (q1 * q3 + q0 * q2) * x + 2.0 * (q2 * q3 - q0 * q1) * y
            + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * z)


def quat_from_dcm(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (scalar first, q0 >= 0) of the rotation matrix R_ib."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s,
                      (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s,
                      (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s,
                      (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    if q[0] < 0.0:
        q = -q
    return q / np.linalg.norm(q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b, scalar first."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                     a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0])


def rot1(a: float) -> np.ndarray:
    """Frame rotation about x by a."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def rot2(a: float) -> np.ndarray:
    """Frame rotation about y by a."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def rot3(a: float) -> np.ndarray:
    """Frame rotation about z by a."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def dcm_br_from_e123(roll_r: float, pitch_r: float, yaw_r: float) -> np.ndarray:
    """R_br = R3(yaw_r) R2(pitch_r) R1(roll_r): r-components to b-components."""
    return rot3(yaw_r) @ rot2(pitch_r) @ rot1(roll_r)


def e123_from_dcm_br(R_br: np.ndarray) -> tuple[float, float, float]:
    """(roll_r, pitch_r, yaw_r) of b relative to r, docs/model.md §1."""
    pitch = math.asin(max(-1.0, min(1.0, R_br[2, 0])))
    roll = math.atan2(-R_br[2, 1], R_br[2, 2])
    yaw = math.atan2(-R_br[1, 0], R_br[0, 0])
    return roll, pitch, yaw


def e123_rates(roll_r: float, pitch_r: float, yaw_r: float, w_b: np.ndarray):
    """Eq. (3) cleaned: E123 angle rates from w = ω_{b/r} in body components."""
    a = w_b[0] * math.cos(yaw_r) - w_b[1] * math.sin(yaw_r)
    roll_dot = a / math.cos(pitch_r)
    pitch_dot = w_b[0] * math.sin(yaw_r) + w_b[1] * math.cos(yaw_r)
    yaw_dot = w_b[2] - a * math.tan(pitch_r)
    return roll_dot, pitch_dot, yaw_dot


def heading_of(R_ir: np.ndarray) -> float:
    """ψ_ri: heading of r's x-axis projected on the horizontal (docs/model.md §1, frame h)."""
    return math.atan2(R_ir[1, 0], R_ir[0, 0])
