"""Attitude in plain floats, for the per-frame paths (estimator, truth source, controller)."""

from __future__ import annotations

import math


def dcm_from_quat(q0: float, q1: float, q2: float, q3: float) -> tuple:
    """R_ned_b of the unit quaternion q_ned_b (scalar first), row-major 9-tuple.

    The same matrix as ``sitl.model.frames.dcm_from_quat``, without numpy: a call from
    Python costs a fraction of a microsecond.
    """
    return (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2.0 * (q1 * q2 - q0 * q3),
            2.0 * (q1 * q3 + q0 * q2),
            2.0 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
            2.0 * (q2 * q3 - q0 * q1),
            2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1),
            q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)


def euler_from_quat(q0: float, q1: float, q2: float, q3: float) -> tuple:
    """Roll, pitch, yaw (rad) of q_ned_b: the aerospace 3-2-1 sequence MAVLink ATTITUDE uses."""
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q0 * q2 - q3 * q1))))
    return roll, pitch, yaw_from_quat(q0, q1, q2, q3)


def yaw_from_quat(q0: float, q1: float, q2: float, q3: float) -> float:
    """Yaw ψ (rad) of q_ned_b: the heading of the body x axis, atan2(R[1,0], R[0,0])."""
    return math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))


def heading_of_dcm(R_ir) -> float:
    """ψ (rad) of a rotation matrix R_ir (any indexable 3×3): atan2(R[1,0], R[0,0])."""
    return math.atan2(R_ir[1][0], R_ir[0][0])


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple:
    """q_ned_b of roll, pitch, yaw (rad) in the 3-2-1 sequence: the inverse of euler_from_quat."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quat_from_rotvec(rx: float, ry: float, rz: float) -> tuple:
    """Exp of the rotation vector r (rad): the unit quaternion of angle ‖r‖ about r/‖r‖.

    Below 1e-6 rad the half-angle terms are their series, cos ≈ 1 − ‖r‖²/8 and
    sin(‖r‖/2)/‖r‖ ≈ 1/2 (the error is below a double's rounding).
    """
    ang2 = rx * rx + ry * ry + rz * rz
    if ang2 < 1e-12:
        c, s = 1.0 - ang2 / 8.0, 0.5
    else:
        ang = math.sqrt(ang2)
        c, s = math.cos(0.5 * ang), math.sin(0.5 * ang) / ang
    return c, rx * s, ry * s, rz * s


def quat_multiply_unit(a0: float, a1: float, a2: float, a3: float,
                       b0: float, b1: float, b2: float, b3: float) -> tuple:
    """The Hamilton product a ⊗ b of two unit quaternions, renormalised against rounding."""
    q0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    q1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    q2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    q3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 * n, q1 * n, q2 * n, q3 * n
