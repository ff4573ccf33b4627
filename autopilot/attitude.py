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
