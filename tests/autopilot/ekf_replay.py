"""The estimator fed by the plant's own sensor models along a scripted flight (no processes).

A kinematic path of minimum-jerk segments between waypoints (NED, about the
start point on the ground), the multirotor attitude that path needs (thrust
along the specific force, nose north), and ``sitl.sensors.SensorSuite`` turning
that truth into the HIL_SENSOR / HIL_GPS values the autopilot would receive,
with every docs/model.md §9 figure of the vehicle file (GPS wander, baro drift,
accelerometer and gyro biases included).  The estimator sees them in arrival
order, as the autopilot's ``EkfSource`` passes them.

Used by the height tests of tests/autopilot/test_estimator.py and by
benchmarks/ekf_height_replay.py.  Open loop: it tests the estimator, not the
controller; the closed-loop figures come from tests/autopilot/test_closed_loop_ekf.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from autopilot.estimator import Estimator, EstimatorParams
from sitl.model.vehicle import load_vehicle
from sitl.sensors import BARO_BITS, MAG_BITS, SensorSuite

G = 9.81
DT = 0.004                         # the plant's sensor frame, s
HOME = (47.397742, 8.545594, 488.0)

# (duration_s, target NED about the start point) from rest on the ground: ground,
# takeoff to 5 m, climb to 8 m, a box at 2 m/s, down to 3 m, back to 5 m, land.
CLIMB_FLIGHT = ((60.0, (0.0, 0.0, 0.0)), (6.0, (0.0, 0.0, -5.0)), (15.0, (0.0, 0.0, -5.0)),
                (5.0, (0.0, 0.0, -8.0)), (15.0, (0.0, 0.0, -8.0)), (14.0, (20.0, 0.0, -8.0)),
                (5.0, (20.0, 0.0, -8.0)), (14.0, (20.0, 20.0, -8.0)), (8.0, (0.0, 20.0, -3.0)),
                (15.0, (0.0, 20.0, -3.0)), (14.0, (0.0, 0.0, -3.0)), (4.0, (0.0, 0.0, -5.0)),
                (125.0, (0.0, 0.0, -5.0)), (8.0, (0.0, 0.0, 0.0)), (30.0, (0.0, 0.0, 0.0)))


def min_jerk(t: np.ndarray, segments) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration (N, 3) of minimum-jerk moves through ``segments``."""
    p = np.zeros((len(t), 3))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    t0, p0 = 0.0, np.zeros(3)
    for dur, target in segments:
        p1 = np.asarray(target, dtype=float)
        m = (t >= t0) & (t < t0 + dur)
        x = (t[m] - t0) / dur
        s = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
        ds = (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / dur
        dds = (60 * x - 180 * x ** 2 + 120 * x ** 3) / dur ** 2
        d = p1 - p0
        p[m] = p0 + s[:, None] * d
        v[m] = ds[:, None] * d
        a[m] = dds[:, None] * d
        t0, p0 = t0 + dur, p1
    p[t >= t0] = p0
    return p, v, a


def attitude(a_ned: np.ndarray) -> np.ndarray:
    """R_ned_b with body z along −(a − g e3), nose north."""
    f = a_ned - np.array([0.0, 0.0, G])
    zb = -f / np.linalg.norm(f, axis=1)[:, None]
    yb = np.cross(zb, np.array([1.0, 0.0, 0.0]))
    yb /= np.linalg.norm(yb, axis=1)[:, None]
    xb = np.cross(yb, zb)
    return np.stack([xb, yb, zb], axis=2)


@dataclass
class Replay:
    t: np.ndarray          # (N,) frame times, s
    p_true: np.ndarray     # (N, 3) NED about the start point
    p_est: np.ndarray      # (N, 3)
    v_true: np.ndarray
    v_est: np.ndarray
    est: Estimator
    t_converged: float | None   # first frame at which health().converged
    baro_drift_Pa: np.ndarray   # (N,) the barometer's drift (the plant's, for diagnosis)
    gps_wander_d: np.ndarray    # (N,) the GPS altitude wander, unit variance


def replay(seed: int, segments=CLIMB_FLIGHT, params: EstimatorParams = EstimatorParams(),
           gps_off_after_s: float | None = None, health_every: int = 25) -> Replay:
    """Fly ``segments`` through the vehicle file's sensors (seeded) into the estimator."""
    duration = sum(d for d, _ in segments)
    h = DT / 2.0
    tf = np.arange(int(round(duration / h)) + 1) * h
    p_f, v_f, a_f = min_jerk(tf, segments)
    R_f = attitude(a_f)
    t, p, v, R = tf[::2], p_f[::2], v_f[::2], R_f[::2]
    n = len(t)
    w = np.zeros((n, 3))               # mean body rate over the previous frame
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    w[1:] = Rotation.from_matrix(rel).as_rotvec() / DT
    f_mid = np.einsum("nji,nj->ni", R_f, a_f - np.array([0.0, 0.0, G]))
    f_b = np.empty((n, 3))
    f_b[1:] = f_mid[1::2][: n - 1]
    f_b[0] = f_mid[0]
    q = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]

    sensors = SensorSuite(load_vehicle().sensors, np.random.default_rng(seed), *HOME, DT)
    est = Estimator(params)
    p_est = np.zeros((n, 3))
    v_est = np.zeros((n, 3))
    t_conv = None
    drift = np.zeros(n)
    wander = np.zeros(n)
    for k in range(n):
        tk = float(t[k])
        s = sensors.imu(tk, f_b[k], w[k], q[k], p[k])
        f = s.fields_updated
        mag = tuple(s.mag_b_G.tolist()) if f & MAG_BITS else None
        baro = s.pressure_alt_m if f & BARO_BITS else None
        est.update_imu(tk, tuple(s.accel_b.tolist()), tuple(s.gyro_b.tolist()), mag, baro)
        sensors.push_truth(tk, p[k], v[k])
        g = sensors.gps(tk)
        if g is not None and not (gps_off_after_s is not None and tk >= gps_off_after_s):
            # as the wire carries it (autopilot.app.EkfSource.on_gps)
            est.update_gps(tk, g.lat_degE7 * 1e-7, g.lon_degE7 * 1e-7, g.alt_mm * 1e-3,
                           (g.vn_cm_s * 0.01, g.ve_cm_s * 0.01, g.vd_cm_s * 0.01), g.fix_type,
                           g.satellites, eph_m=g.eph_cm * 0.01, epv_m=g.epv_cm * 0.01)
        drift[k] = sensors._baro_drift
        wander[k] = sensors._wander[2]
        st = est.state()
        p_est[k] = st.p_ned
        v_est[k] = st.v_ned
        if t_conv is None and k % health_every == 0 and est.health().converged:
            t_conv = tk
    return Replay(t=t, p_true=p, p_est=p_est, v_true=v, v_est=v_est, est=est,
                  t_converged=t_conv, baro_drift_Pa=drift, gps_wander_d=wander)


def airborne(r: Replay, min_height_m: float = 0.5) -> np.ndarray:
    return r.p_true[:, 2] < -min_height_m
