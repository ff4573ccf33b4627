"""Attitude in plain floats, for the per-frame paths (estimator, truth source, controller)."""

from __future__ import annotations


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
