"""Estimator against synthetic truth: alignment, bias, hover, flight, turns, health, robustness.

Truth trajectories are built here from a kinematic path (position, velocity,
acceleration, heading); the attitude is the multirotor's (thrust along the
required specific force, nose along the given heading).  Sensors follow the
docs/model.md §9 figures from a seeded ``numpy.random.Generator``:

* IMU 250 Hz: gyro white 1e-4 rad/s/√Hz (σ = N/√Δt), bias ±0.003 rad/s per
  axis (full magnitude, random sign) with a 4e-5 rad/s²/√Hz walk; accel white
  2e-3 m/s²/√Hz, bias uniform ±0.05 m/s² with a 3e-3 m/s³/√Hz walk;
* magnetometer 50 Hz: 0.5 G, inclination 60°, declination 0°, 0.005 G;
* barometer 50 Hz: 0.12 m white and a 0.1 Pa/√s (≈ 0.0083 m/√s) drift;
* GPS 10 Hz: 0.3 m / 0.5 m / 0.05 m/s white, delivered 100 ms late
  (the GPS wander of MODEL §9 is left out: no filter can see it, it would
  only move the truth the position error is measured against).

The gyro sample k is the mean rate over (t_{k−1}, t_k] and the accel sample the
specific force at mid-interval, so the truth is consistent with the estimator's
integration to far below the tolerances asserted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autopilot.estimator import EARTH_RADIUS_M, Estimator, EstimatorParams
from ekf_replay import airborne, replay

G = 9.81
DT = 0.004                 # IMU period, s
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
K_DEG = math.pi / 180.0 * EARTH_RADIUS_M
B_NED = 0.5 * np.array([math.cos(math.radians(60.0)), 0.0, math.sin(math.radians(60.0))])


# ---------------------------------------------------------------------------- truth
@dataclass
class Truth:
    t: np.ndarray          # (N,) IMU times
    p: np.ndarray          # (N, 3) NED about the true origin
    v: np.ndarray
    R: np.ndarray          # (N, 3, 3) R_ned_b
    gyro: np.ndarray       # (N, 3) exact mean body rate over the previous interval
    f_b: np.ndarray        # (N, 3) exact specific force at mid-interval
    bias_g: np.ndarray     # (N, 3) gyro bias actually added
    bias_a: np.ndarray     # (N, 3) accelerometer bias actually added


def attitude(a_ned: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R_ned_b with body z along −(a − g e3) and the nose toward ``yaw``."""
    f = a_ned - np.array([0.0, 0.0, G])
    zb = -f / np.linalg.norm(f, axis=1)[:, None]
    xc = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1)[:, None]
    xb = np.cross(yb, zb)
    return np.stack([xb, yb, zb], axis=2)


def cumtrapz(y: np.ndarray, h: float, y0) -> np.ndarray:
    out = np.empty_like(y)
    out[0] = y0
    out[1:] = y0 + np.cumsum(0.5 * (y[1:] + y[:-1]) * h, axis=0)
    return out


def speed_profile(t: np.ndarray, events: list[tuple[float, float]], ramp_s: float = 4.0):
    """Along-track acceleration with sin² ramps: each event (t_start, Δv) over ramp_s."""
    acc = np.zeros_like(t)
    for t0, dv in events:
        x = (t - t0) / ramp_s
        m = (x >= 0.0) & (x <= 1.0)
        acc[m] += (2.0 * dv / ramp_s) * np.sin(np.pi * x[m]) ** 2
    return acc


def build_truth(kind: str, duration_s: float, **kw) -> Truth:
    """Kinematics on a 2 ms grid (IMU instants and mid-intervals), then attitude and rates."""
    h = DT / 2.0
    n_fine = int(round(duration_s / h)) + 1
    tf = np.arange(n_fine) * h
    yaw0 = kw.get("yaw0", math.radians(30.0))
    if kind == "static":
        a = np.zeros((n_fine, 3))
        v = np.zeros((n_fine, 3))
        p = np.zeros((n_fine, 3))
        yaw = np.full(n_fine, yaw0)
    elif kind == "yaw_rate":
        rate = kw.get("rate", 0.5)
        t0 = kw.get("t_start", 5.0)
        x = np.clip(tf - t0, 0.0, 1.0)
        yaw = yaw0 + cumtrapz(rate * (3 * x ** 2 - 2 * x ** 3), h, 0.0)
        a = np.zeros((n_fine, 3))
        v = np.zeros((n_fine, 3))
        p = np.zeros((n_fine, 3))
    elif kind == "straight":
        chi = kw.get("course", math.radians(30.0))
        V = kw.get("speed", 2.0)
        t1, t2 = kw.get("t_accel", 12.0), kw.get("t_decel", 36.0)
        s_dd = speed_profile(tf, [(t1, V), (t2, -V)])
        s_d = cumtrapz(s_dd, h, 0.0)
        s = cumtrapz(s_d, h, 0.0)
        u = np.array([math.cos(chi), math.sin(chi), 0.0])
        a, v, p = s_dd[:, None] * u, s_d[:, None] * u, s[:, None] * u
        yaw = np.full(n_fine, chi)
    elif kind == "circle":
        V = kw.get("speed", 3.0)
        rc = kw.get("radius", 10.0)
        t1 = kw.get("t_accel", 12.0)
        s_dd = speed_profile(tf, [(t1, V)])
        s_d = cumtrapz(s_dd, h, 0.0)
        s = cumtrapz(s_d, h, 0.0)
        th = s / rc                                   # angle about the centre, from north
        c, sn = np.cos(th), np.sin(th)
        tang = np.stack([-sn, c, np.zeros_like(th)], axis=1)
        rad = np.stack([c, sn, np.zeros_like(th)], axis=1)
        p = rc * rad - np.array([rc, 0.0, 0.0])       # starts at the origin
        v = s_d[:, None] * tang
        a = s_dd[:, None] * tang - (s_d ** 2 / rc)[:, None] * rad
        yaw = th + math.pi / 2.0
    else:
        raise ValueError(kind)
    R_all = attitude(a, yaw)
    R = R_all[::2]
    t = tf[::2]
    n = len(t)
    gyro = np.zeros((n, 3))
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])          # R_{k-1}ᵀ R_k
    gyro[1:] = Rotation.from_matrix(rel).as_rotvec() / DT
    gyro[0] = gyro[1] if n > 1 else 0.0
    f_mid = np.einsum("nji,nj->ni", R_all, a - np.array([0.0, 0.0, G]))
    f_b = np.empty((n, 3))
    f_b[1:] = f_mid[1::2][: n - 1]
    f_b[0] = f_mid[0]
    return Truth(t=t, p=p[::2], v=v[::2], R=R, gyro=gyro, f_b=f_b, bias_g=np.zeros((n, 3)),
                 bias_a=np.zeros((n, 3)))


# ---------------------------------------------------------------------------- sensors
@dataclass
class Sensors:
    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    baro: np.ndarray
    gps: list                # (t_rx, lat, lon, alt, (vn, ve, vd))


def make_sensors(tr: Truth, rng: np.random.Generator, gps_latency_s: float = 0.1) -> Sensors:
    n = len(tr.t)
    sq = math.sqrt(DT)
    bg0 = 0.003 * rng.choice([-1.0, 1.0], size=3)
    bg = bg0 + np.cumsum(rng.normal(0.0, 4e-5 * sq, (n, 3)), axis=0)
    ba0 = rng.uniform(-0.05, 0.05, size=3)
    ba = ba0 + np.cumsum(rng.normal(0.0, 3e-3 * sq, (n, 3)), axis=0)
    gyro = tr.gyro + bg + rng.normal(0.0, 1e-4 / sq, (n, 3))
    accel = tr.f_b + ba + rng.normal(0.0, 2e-3 / sq, (n, 3))
    tr.bias_g[:] = bg
    tr.bias_a[:] = ba
    mag = np.einsum("nji,j->ni", tr.R, B_NED) + rng.normal(0.0, 0.005, (n, 3))
    drift = np.cumsum(rng.normal(0.0, 0.0083 * sq, n))
    baro = ALT0 - tr.p[:, 2] + rng.normal(0.0, 0.12, n) + drift
    gps = []
    for k in range(0, n, 25):         # 10 Hz, measured at IMU instants k·DT
        pn = tr.p[k] + rng.normal(0.0, 1.0, 3) * np.array([0.3, 0.3, 0.5])
        vn = tr.v[k] + rng.normal(0.0, 0.05, 3)
        lat = LAT0 + pn[0] / K_DEG
        lon = LON0 + pn[1] / (K_DEG * math.cos(math.radians(LAT0)))
        gps.append((tr.t[k] + gps_latency_s, lat, lon, ALT0 - pn[2], tuple(vn)))
    return Sensors(accel=accel, gyro=gyro, mag=mag, baro=baro, gps=gps)


# ---------------------------------------------------------------------------- runs
@dataclass
class Run:
    t: np.ndarray
    q: np.ndarray          # (N, 4)
    p: np.ndarray
    v: np.ndarray
    bias: np.ndarray
    home: tuple | None
    health: dict           # k -> EstimatorHealth at sampled instants
    est: Estimator


def run(tr: Truth, se: Sensors, params: EstimatorParams = EstimatorParams(),
        gps_off: tuple[float, float] | None = None, health_every: int = 25,
        tamper=None, est: Estimator | None = None) -> Run:
    """Feed the estimator in arrival order; record its state at every IMU frame."""
    est = Estimator(params) if est is None else est
    n = len(tr.t)
    q = np.zeros((n, 4))
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    bias = np.zeros((n, 3))
    health = {}
    gi = 0
    gps = se.gps
    for k in range(n):
        t = float(tr.t[k])
        mag = tuple(se.mag[k]) if k % 5 == 0 else None
        baro = float(se.baro[k]) if k % 5 == 2 else None
        acc, gyr = tuple(se.accel[k]), tuple(se.gyro[k])
        if tamper is not None:
            acc, gyr, mag, baro = tamper(k, acc, gyr, mag, baro, est)
        est.update_imu(t, acc, gyr, mag_b=mag, baro_alt_m=baro)
        while gi < len(gps) and gps[gi][0] <= t + 1e-9:
            t_rx, lat, lon, alt, vel = gps[gi]
            gi += 1
            if gps_off is not None and gps_off[0] <= t_rx < gps_off[1]:
                continue
            est.update_gps(t_rx, lat, lon, alt, vel, 3, 10)
        s = est.state()
        q[k], p[k], v[k], bias[k] = s.q_ned_b, s.p_ned, s.v_ned, s.gyro_bias_b
        if k % health_every == 0:
            health[k] = est.health()
    return Run(t=tr.t, q=q, p=p, v=v, bias=bias, home=est.state().home, health=health, est=est)


def attitude_errors(tr: Truth, r: Run):
    """(tilt_x, tilt_y, heading) NED-frame attitude errors in degrees, (N, 3)."""
    R_est = Rotation.from_quat(np.column_stack([r.q[:, 1:], r.q[:, 0]])).as_matrix()
    err = Rotation.from_matrix(np.einsum("nij,nkj->nik", tr.R, R_est)).as_rotvec()
    return np.degrees(err)


def bias_tilt_deg(tr: Truth, m: np.ndarray) -> float:
    """Largest tilt, deg, that the horizontal accelerometer bias explains over the window m.

    Without rotation a body x/y accelerometer bias b is indistinguishable from a
    tilt of ‖b‖/g: the accelerometer reads the gravity of a tilted attitude and
    the GPS Δv agrees with it (the INS integrates R f).  No filter can do better.
    """
    return math.degrees(np.max(np.hypot(tr.bias_a[m, 0], tr.bias_a[m, 1])) / G)


def euler321(R: np.ndarray) -> np.ndarray:
    """Aerospace roll, pitch, yaw (rad) of R_ned_b, (N, 3)."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.column_stack([roll, pitch, yaw])


def truth_in_est_frame(tr: Truth, r: Run) -> np.ndarray:
    """True position expressed about the estimator's origin.

    Horizontally the origin is the home, the first GPS fix; vertically it is where the
    vehicle aligned (the truth's start, height 0): the home fix only names its altitude.
    """
    lat, lon, _ = r.home
    off = np.array([(lat - LAT0) * K_DEG, (lon - LON0) * K_DEG * math.cos(math.radians(LAT0)),
                    0.0])
    return tr.p - off


def window(tr: Truth, t0: float, t1: float) -> np.ndarray:
    return (tr.t >= t0) & (tr.t <= t1)


def scenario(kind: str, duration_s: float, seed: int, **kw):
    tr = build_truth(kind, duration_s, **kw)
    se = make_sensors(tr, np.random.default_rng(seed))
    return tr, se


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def static_run():
    tr, se = scenario("static", 45.0, seed=1)
    return tr, se, run(tr, se)


@pytest.fixture(scope="module")
def straight_run():
    tr, se = scenario("straight", 50.0, seed=2)
    return tr, se, run(tr, se)


# ---------------------------------------------------------------------------- tests
def test_truth_generator_is_consistent():
    """The synthetic truth obeys the specific-force and rate definitions (test of the test)."""
    tr = build_truth("circle", 30.0)
    k = np.searchsorted(tr.t, 25.0)
    # steady circle at 3 m/s, r = 10 m: |f| = √(g² + (V²/r)²), yaw rate V/r
    assert np.linalg.norm(tr.f_b[k]) == pytest.approx(math.hypot(G, 0.9), rel=1e-4)
    w_ned = tr.R[k] @ tr.gyro[k]
    assert w_ned[2] == pytest.approx(0.3, rel=1e-3)
    # coordinated: the specific force lies along body z
    assert abs(tr.f_b[k][0]) < 1e-3 and abs(tr.f_b[k][1]) < 1e-3
    # v is the derivative of p
    assert np.allclose(np.gradient(tr.p[:, 0], DT)[1:-1], tr.v[1:-1, 0], atol=1e-3)


def test_static_alignment(static_run):
    tr, _, r = static_run
    e = attitude_errors(tr, r)
    eul_t, eul_e = euler321(tr.R), euler321(Rotation.from_quat(
        np.column_stack([r.q[:, 1:], r.q[:, 0]])).as_matrix())
    k10 = np.searchsorted(tr.t, 10.0)
    d = np.degrees(eul_e[k10:] - eul_t[k10:])
    d[:, 2] = (d[:, 2] + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(d[:, 0])) < 0.5, "roll"
    assert np.max(np.abs(d[:, 1])) < 0.5, "pitch"
    assert np.max(np.abs(d[:, 2])) < 2.0, "yaw"
    # right after the 0.2 s alignment window the heading is already within a few degrees
    k1 = np.searchsorted(tr.t, 1.0)
    assert abs(e[k1, 2]) < 2.0


def test_gyro_bias_estimated(static_run):
    tr, _, r = static_run
    k30 = np.searchsorted(tr.t, 30.0)
    err = np.abs(r.bias[k30:] - tr.bias_g[k30:])
    assert np.max(err) < 0.001
    # and it did start 0.003 rad/s off on every axis: the estimate moved
    assert np.all(np.abs(r.bias[k30]) > 0.002)


def test_alignment_takes_the_gyro_bias_from_a_still_window(static_run):
    tr, _, r = static_run
    prm = EstimatorParams()
    k = next(k for k in sorted(r.health) if r.health[k].aligned)
    h = r.health[k]
    # 1σ = N_g / √T with the filter's density (2e-4 rad/s/√Hz, twice the sensor's) over
    # the 0.2 s window: 4.5e-4 rad/s; the window is 0.2 s to within one 4 ms frame (2 %)
    sigma = prm.gyro_noise_rad_s_rthz / math.sqrt(prm.align_time_s)
    assert h.gyro_bias_sigma_rad_s == pytest.approx(sigma, rel=0.03)
    assert h.gyro_bias_sigma_rad_s < prm.converged_gyro_bias_sigma_rad_s
    # the sensor's own density gives half that σ: 3 reported σ is a 6σ bound on the truth
    err = np.abs(r.bias[k] - tr.bias_g[k])
    assert np.max(err) < 3.0 * h.gyro_bias_sigma_rad_s
    assert np.all(np.abs(r.bias[k]) > 0.002)       # it started 0.003 rad/s off per axis


def test_alignment_keeps_the_bias_prior_when_the_window_was_not_still():
    tr, se = scenario("static", 12.0, seed=11)

    def wobble(k, acc, gyr, mag, baro, est):
        # a hand-held wobble inside the static thresholds: 0.02 rad/s at 3 Hz on x,
        # a spread of 0.014 rad/s, over 2 × the 3.2e-3 rad/s the filter expects per frame
        if tr.t[k] < 1.0:
            gyr = (gyr[0] + 0.02 * math.sin(2 * math.pi * 3.0 * tr.t[k]), gyr[1], gyr[2])
        return acc, gyr, mag, baro

    r = run(tr, se, tamper=wobble, health_every=1)
    k = next(k for k in sorted(r.health) if r.health[k].aligned)
    assert r.health[k].gyro_bias_sigma_rad_s == pytest.approx(
        EstimatorParams().init_gyro_bias_sigma_rad_s)
    assert r.health[k].rejected_inputs.get("align_gyro_not_still", 0) >= 1
    assert not r.health[k].converged


def test_hover_position_velocity(static_run):
    tr, _, r = static_run
    m = window(tr, 10.0, 45.0)
    p_true = truth_in_est_frame(tr, r)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5
    assert np.max(np.linalg.norm(r.v[m] - tr.v[m], axis=1)) < 0.1


def test_straight_flight(straight_run):
    tr, _, r = straight_run
    m = window(tr, 10.0, 50.0)
    assert np.max(np.linalg.norm(tr.v, axis=1)) == pytest.approx(2.0, abs=1e-6)
    p_true = truth_in_est_frame(tr, r)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5
    assert np.max(np.linalg.norm(r.v[m] - tr.v[m], axis=1)) < 0.15
    e = attitude_errors(tr, r)
    assert np.max(np.hypot(e[m, 0], e[m, 1])) < bias_tilt_deg(tr, m) + 0.3
    assert np.max(np.abs(e[m, 2])) < 2.0


def test_latency_compensation_matters(straight_run):
    """Fusing the 100 ms old fixes as if current leaves the estimate 0.2 m behind at 2 m/s."""
    tr, se, r = straight_run
    naive = run(tr, se, replace(EstimatorParams(), gps_delay_s=0.0))
    cruise = window(tr, 20.0, 34.0)
    u = tr.v[cruise] / np.linalg.norm(tr.v[cruise], axis=1)[:, None]

    def along_track(x: Run) -> float:
        d = x.p[cruise] - truth_in_est_frame(tr, x)[cruise]
        return float(np.mean(np.sum(d * u, axis=1)))

    # same sensor noise in both runs, so the difference isolates the lag: 2 m/s × 0.1 s
    lag = along_track(naive) - along_track(r)
    assert -0.25 < lag < -0.15
    assert abs(along_track(r)) < 0.1


@pytest.fixture(scope="module")
def yaw_scenario():
    """Hover at rest for 5 s, then yaw at 0.5 rad/s (about three turns)."""
    return scenario("yaw_rate", 40.0, seed=11, rate=0.5)


def test_constant_yaw_rate(yaw_scenario):
    tr, se = yaw_scenario
    r = run(tr, se)
    e = attitude_errors(tr, r)
    m = window(tr, 10.0, 40.0)
    assert np.max(np.abs(e[m, 2])) < 2.0
    # under rotation the horizontal accelerometer bias is observable: no bias allowance
    assert np.max(np.hypot(e[m, 0], e[m, 1])) < 0.3
    k30 = np.searchsorted(tr.t, 30.0)
    assert np.max(np.abs(r.bias[k30:] - tr.bias_g[k30:])) < 0.001
    p_true = truth_in_est_frame(tr, r)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5


def test_yaw_rate_needs_accel_bias_states(yaw_scenario):
    """Without them the accelerometer bias b/g shows up as a gyro bias error (b/g) × ω."""
    tr, se = yaw_scenario
    frozen = replace(EstimatorParams(), init_accel_bias_sigma_m_s2=1e-5,
                     accel_bias_walk_m_s3_rthz=1e-8)
    r = run(tr, se, frozen)
    k30 = np.searchsorted(tr.t, 30.0)
    expected = math.radians(bias_tilt_deg(tr, window(tr, 30.0, 40.0))) * 0.5     # ε ω
    assert expected > 0.0015
    assert np.max(np.abs(r.bias[k30:] - tr.bias_g[k30:])) > 0.6 * expected


def test_coordinated_circle():
    """3 m/s on a 10 m circle: 0.9 m/s² centripetal, 5.2° bank, ‖f‖ only 0.4 % above g."""
    tr, se = scenario("circle", 45.0, seed=4)
    r = run(tr, se)
    e = attitude_errors(tr, r)
    m = window(tr, 10.0, 45.0)
    assert np.max(np.hypot(e[m, 0], e[m, 1])) < bias_tilt_deg(tr, m) + 0.3
    assert np.max(np.abs(e[m, 2])) < 2.0
    p_true = truth_in_est_frame(tr, r)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5
    assert np.max(np.linalg.norm(r.v[m] - tr.v[m], axis=1)) < 0.15


def test_circle_needs_manoeuvre_handling():
    """Without de-weighting and the GPS tilt the gravity assumption tilts the estimate."""
    tr, se = scenario("circle", 45.0, seed=4)
    naive = replace(EstimatorParams(), accel_manoeuvre_deweight=0.0, accel_norm_deweight=0.0,
                    gps_tilt_noise_floor_rad=1.0)
    r = run(tr, se, naive)
    e = attitude_errors(tr, r)
    m = window(tr, 10.0, 45.0)
    assert np.max(np.hypot(e[m, 0], e[m, 1])) > bias_tilt_deg(tr, m) + 0.6


def test_health_convergence(static_run):
    tr, _, r = static_run
    ks = sorted(r.health)
    h0 = r.health[ks[0]]
    assert not h0.aligned and not h0.converged and not h0.attitude_ok
    assert "EKF: attitude not aligned (need static IMU+mag)" in h0.reasons
    prm = EstimatorParams()
    # never before every checked measurement has a history of converged_min_history_s
    # after the alignment (the first GPS fix is fused 0.1 s after it arrives)
    t_earliest = prm.align_time_s + prm.converged_min_history_s
    early = [r.health[k] for k in ks if tr.t[k] < t_earliest]
    assert not any(h.converged for h in early)
    assert any(h.attitude_ok for h in early)           # attitude is usable quickly
    t_conv = next(tr.t[k] for k in ks if r.health[k].converged)
    # at rest the gyro bias comes from the alignment window, and the test ratios are
    # averages of what was seen: nothing else to wait for than that history, the GPS
    # delay and one health sample (0.1 s)
    assert t_earliest <= t_conv < t_earliest + prm.gps_delay_s + 0.3
    late = [r.health[k] for k in ks if tr.t[k] >= 15.0]
    assert all(h.converged and h.position_ok and h.velocity_ok and h.gps_ok for h in late)
    assert all(h.reasons == [] for h in late)
    hl = late[-1]
    assert hl.test_ratios_filtered["gps_pos_ne"] < 0.3
    assert hl.tilt_sigma_rad < math.radians(0.5)


def test_gps_loss_detected():
    tr, se = scenario("straight", 40.0, seed=5)
    r = run(tr, se, gps_off=(25.0, 32.0), health_every=1)
    ks = sorted(r.health)
    last_rx = max(g[0] for g in se.gps if g[0] < 25.0)
    t_lost = next(tr.t[k] for k in ks if tr.t[k] > 25.0 and not r.health[k].position_ok)
    assert 0.9 < t_lost - last_rx < 1.5
    h = r.health[int(np.searchsorted(tr.t, 27.0))]
    assert not h.gps_ok and not h.position_ok and not h.converged
    assert h.velocity_ok                   # 2 s of dead reckoning: velocity still usable
    assert any(s.startswith("EKF: GPS lost") for s in h.reasons)
    h = r.health[int(np.searchsorted(tr.t, 31.0))]
    assert not h.velocity_ok               # beyond velocity_dead_reckoning_s = 5 s
    # the first fix after the gap restores it
    first_back = min(g[0] for g in se.gps if g[0] >= 32.0)
    k_ok = next(k for k in ks if tr.t[k] > 32.0 and r.health[k].position_ok)
    assert tr.t[k_ok] - first_back < 0.2
    # 7 s of dead reckoning in flight stays well inside a metre and comes back
    p_true = truth_in_est_frame(tr, r)
    m = window(tr, 25.0, 40.0)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 1.5
    m2 = window(tr, 35.0, 40.0)
    assert np.max(np.linalg.norm(r.p[m2] - p_true[m2], axis=1)) < 0.5


def shifted_gps(se: Sensors, t0: float, t1: float, north_m: float) -> Sensors:
    """Copy of the sensors with the GPS positions received in [t0, t1) moved north."""
    gps = [(g[0], g[1] + (north_m / K_DEG if t0 <= g[0] < t1 else 0.0)) + g[2:] for g in se.gps]
    return replace(se, gps=gps)


def test_gps_glitch_rejected():
    """A 2 s, 15 m position glitch is gated out; position_ok drops while it lasts."""
    tr, se = scenario("straight", 30.0, seed=10)
    r = run(tr, shifted_gps(se, 18.0, 20.0, 15.0), health_every=5)
    p_true = truth_in_est_frame(tr, r)
    m = window(tr, 10.0, 30.0)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5
    rej = r.est.health().innovation_rejections
    assert rej["gps_pos_ne"] == 20 and "gps_reset_h" not in rej
    h = r.health[int(np.searchsorted(tr.t, 19.6))]
    assert h.gps_ok and not h.position_ok and h.velocity_ok
    assert "EKF: GPS rejected (innovation gate)" in h.reasons
    assert h.test_ratios["gps_pos_ne"] > 1.0
    assert r.health[int(np.searchsorted(tr.t, 21.0))].position_ok


def test_gps_jump_reset_after_timeout():
    """A lasting 15 m jump is rejected for gps_reset_after_s, then the filter resets to it."""
    tr, se = scenario("straight", 30.0, seed=10)
    r = run(tr, shifted_gps(se, 15.0, 99.0, 15.0))
    assert r.est.health().innovation_rejections["gps_reset_h"] == 1
    p_true = truth_in_est_frame(tr, r)
    k_before, k_after = np.searchsorted(tr.t, [19.9, 20.4])      # 15.1 + 5 s
    assert np.linalg.norm(r.p[k_before] - p_true[k_before]) < 0.5
    shift = r.p[k_after] - p_true[k_after]
    assert shift[0] == pytest.approx(15.0, abs=0.6) and abs(shift[1]) < 0.6
    assert r.est.health().position_ok


def test_poor_fix_sets_no_home():
    est = Estimator()
    for k in range(300):
        est.update_imu(k * DT, (0.0, 0.0, -G), (0.0, 0.0, 0.0), mag_b=tuple(B_NED))
        if k % 25 == 0:
            est.update_gps(k * DT, LAT0, LON0, ALT0, (0.0, 0.0, 0.0), 2, 12)
    h = est.health()
    assert est.state().home is None and not h.home_set and not h.position_ok
    assert "EKF: GPS fix type 2 < 3" in h.reasons
    assert h.rejected_inputs["gps_poor_fix"] == 12
    est.update_gps(300 * DT, LAT0, LON0, ALT0, (0.0, 0.0, 0.0), 3, 5)
    assert est.state().home is None
    assert "EKF: GPS 5 satellites < 6" in est.health().reasons
    est.update_gps(301 * DT, LAT0, LON0, ALT0, (0.0, 0.0, 0.0), 3, 6, eph_m=655.35, epv_m=-1.0)
    assert est.state().home == (LAT0, LON0, ALT0)
    assert est.health().rejected_inputs["gps_accuracy_invalid"] == 1     # epv < 0; eph unknown


def test_bad_inputs_rejected_and_counted():
    tr, se = scenario("straight", 30.0, seed=6)
    nan = float("nan")

    def tamper(k, acc, gyr, mag, baro, est):
        if k % 50 == 7:
            acc = (nan, acc[1], acc[2])
        elif k % 50 == 17:
            gyr = (gyr[0], float("inf"), gyr[2])
        elif k % 50 == 25 and mag is not None:
            mag = (nan, nan, nan)
        if baro is not None and k % 100 == 52:
            baro = nan
        if k % 500 == 300:
            est.update_gps(k * DT, nan, LON0, ALT0, (0.0, 0.0, 0.0), 3, 10)
            est.update_gps(k * DT, LAT0, LON0, ALT0, (nan, 0.0, 0.0), 3, 10)
        return acc, gyr, mag, baro

    r = run(tr, se, tamper=tamper)
    clean = run(tr, se)
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.p)) and np.all(np.isfinite(r.v))
    bad = r.est.health().rejected_inputs
    n = len(tr.t)
    assert bad["imu_nonfinite"] == len([k for k in range(n) if k % 50 in (7, 17)])
    assert bad["mag_invalid"] == len([k for k in range(n) if k % 50 == 25])
    assert bad["baro_invalid"] == len([k for k in range(n) if k % 100 == 52 and k % 5 == 2])
    assert bad["gps_invalid"] == 2 * len([k for k in range(n) if k % 500 == 300])
    # losing 4 % of the IMU frames barely changes the estimate
    m = window(tr, 10.0, 30.0)
    p_true = truth_in_est_frame(tr, r)
    assert np.max(np.linalg.norm(r.p[m] - p_true[m], axis=1)) < 0.5
    assert np.max(np.abs(r.p[m] - clean.p[m])) < 0.2


def test_magnetic_disturbance_gated():
    """A 3 s, 0.15 G disturbance (≈ 30° of heading) is rejected; the gyro holds the heading."""
    tr, se = scenario("yaw_rate", 25.0, seed=11, rate=0.3)

    def tamper(k, acc, gyr, mag, baro, est):
        if mag is not None and 15.0 <= tr.t[k] < 18.0:
            mag = (mag[0] + 0.15, mag[1] + 0.05, mag[2])
        return acc, gyr, mag, baro

    r = run(tr, se, tamper=tamper)
    e = attitude_errors(tr, r)
    m = window(tr, 10.0, 25.0)
    assert np.max(np.abs(e[m, 2])) < 1.0
    assert r.est.health().innovation_rejections["mag"] == 150      # every sample of the 3 s
    assert "mag_forced" not in r.est.health().innovation_rejections


def test_align_without_magnetometer_waits_for_heading():
    est = Estimator()
    for k in range(600):                       # 2.4 s, no magnetometer
        est.update_imu(k * DT, (0.0, 0.0, -G), (0.0, 0.0, 0.0))
    h = est.health()
    assert h.aligned and not h.attitude_ok and "EKF: no magnetometer heading" in h.reasons
    yaw = math.radians(-50.0)                  # then the field of a vehicle heading −50°
    m_b = (math.cos(yaw) * B_NED[0], -math.sin(yaw) * B_NED[0], B_NED[2])
    for k in range(600, 900):
        est.update_imu(k * DT, (0.0, 0.0, -G), (0.0, 0.0, 0.0), mag_b=m_b if k % 5 == 0 else None)
    assert est.health().attitude_ok
    q0, q1, q2, q3 = est.state().q_ned_b
    assert math.degrees(math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))) \
        == pytest.approx(-50.0, abs=0.5)


def test_time_going_backwards_is_rejected():
    est = Estimator()
    for k in range(100):
        est.update_imu(k * DT, (0.0, 0.0, -G), (0.0, 0.0, 0.0), mag_b=tuple(B_NED))
    q = est.state().q_ned_b
    est.update_imu(0.2, (5.0, 0.0, -G), (1.0, 0.0, 0.0))            # older than the last
    est.update_imu(99 * DT, (5.0, 0.0, -G), (1.0, 0.0, 0.0))        # same time
    assert est.state().q_ned_b == q
    assert est.health().rejected_inputs["imu_time"] == 2
    est.update_imu(100 * DT, (0.0, 0.0, -500.0), (0.0, 0.0, 0.0))   # beyond 16 g
    assert est.health().rejected_inputs["imu_range"] == 1


def test_deterministic():
    tr, se = scenario("circle", 20.0, seed=7)
    a = run(tr, se)
    b = run(tr, se)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.p, b.p) and np.array_equal(a.v, b.v)
    tr2, se2 = scenario("circle", 20.0, seed=8)
    c = run(tr2, se2)
    assert not np.array_equal(a.p, c.p)


def test_reset_and_given_home():
    tr, se = scenario("static", 20.0, seed=9)
    est = Estimator()
    est.set_home(LAT0, LON0, ALT0)           # the true origin: truth needs no shift
    r = run(tr, se, est=est)
    assert r.home == (LAT0, LON0, ALT0)
    m = window(tr, 10.0, 20.0)
    assert np.max(np.linalg.norm(r.p[m] - tr.p[m], axis=1)) < 0.5
    est.reset(keep_home=True)
    h = est.health()
    assert not h.aligned and not h.converged and h.home_set
    assert est.state().p_ned == (0.0, 0.0, 0.0)
    est.reset()
    assert est.state().home is None and not est.health().home_set


def test_params_validated():
    with pytest.raises(ValueError, match="gps_delay_s"):
        EstimatorParams(gps_delay_s=-0.1)
    with pytest.raises(ValueError, match="gyro_noise_rad_s_rthz"):
        EstimatorParams(gyro_noise_rad_s_rthz=float("nan"))
    with pytest.raises(ValueError, match="gps_min_satellites"):
        EstimatorParams(gps_min_satellites=5.5)
    with pytest.raises(ValueError, match="gps_dealy_s"):
        EstimatorParams.from_mapping({"gps_dealy_s": 0.1})
    assert EstimatorParams.from_mapping({"gps_delay_s": 0.05}).gps_delay_s == 0.05


# ---------------------------------------------------------------------------- height
# The estimator fed by the plant's own sensor models (sitl.sensors, the vehicle file's
# figures, GPS wander and baro drift included) along a scripted 6-min flight: 1 min on
# the ground, takeoff to 5 m, 8 m, a box, 3 m, 5 m for 2 min, landing (ekf_replay.py).
#
# Bounds: the height is the barometer's, referenced to where the vehicle aligned; the
# GPS altitude only corrects its offset slowly, because the receiver's slow error (1 m,
# 60 s) exceeds the baro drift (0.1 Pa/√s = 0.0087 m/√s at 488 m; white 1.5 Pa =
# 0.13 m, filtered).  1σ of the drift: 0.0087·√t = 0.10 m at 2 min, 0.16 m at 6 min.
# The goals, 0.3 m RMS and 0.5 m max in the air, are 2σ and 3σ of the drift at
# the end; 0.2 m on the ground at 2 min is 2σ.  The old filter (GPS altitude as white
# noise) gave 0.52-1.23 m RMS and 1.3-2.0 m max on these seeds.
HEIGHT_SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def climb_replays():
    return {seed: replay(seed) for seed in HEIGHT_SEEDS}


@pytest.mark.parametrize("seed", HEIGHT_SEEDS)
def test_height_in_a_flight_with_climbs(climb_replays, seed):
    r = climb_replays[seed]
    air = airborne(r)
    err = r.p_est[air, 2] - r.p_true[air, 2]
    rms, worst = float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err)))
    assert rms <= 0.3 and worst <= 0.5, (rms, worst)
    # the vertical velocity is GPS-observed and white: 0.05 m/s per fix; 0.15 m/s is 3σ
    assert np.max(np.abs(r.v_est[air, 2] - r.v_true[air, 2])) < 0.15


@pytest.mark.parametrize("seed", HEIGHT_SEEDS)
def test_height_on_the_ground(climb_replays, seed):
    r = climb_replays[seed]
    k = np.searchsorted(r.t, 59.9)           # before the takeoff at 60 s
    assert np.max(np.abs(r.p_est[:k, 2][r.t[:k] > 2.0])) <= 0.2


@pytest.mark.parametrize("seed", HEIGHT_SEEDS)
def test_height_on_the_ground_after_two_minutes(seed):
    r = replay(seed, segments=((125.0, (0.0, 0.0, 0.0)),))
    k = np.searchsorted(r.t, 120.0)
    assert abs(r.p_est[k, 2]) <= 0.2
    assert np.max(np.abs(r.p_est[k:, 2])) <= 0.2


def test_height_needs_the_gps_altitude_error_state():
    """With the slow GPS error modelled as white, the height follows it."""
    # gps_alt_wander_m = 0: g does not wander (a constant offset once the first fix is
    # in), and the GPS altitude is white with the receiver's epv, 1.1 m (white and
    # wander together), as the old filter took it
    r = replay(2, params=EstimatorParams(gps_alt_wander_m=0.0, gps_pos_noise_d_m=1.1))
    air = airborne(r)
    worst = float(np.max(np.abs(r.p_est[air, 2] - r.p_true[air, 2])))
    assert worst > 0.5, worst                # 1.7 m on this seed


# ---------------------------------------------------------------------------- at rest
LOSS_FLIGHT = ((20.0, (0.0, 0.0, 0.0)), (6.0, (0.0, 0.0, -5.0)), (20.0, (0.0, 0.0, -5.0)),
               (6.0, (0.0, 0.0, 0.0)), (60.0, (0.0, 0.0, 0.0)))   # GPS lost at 40 s


def _ground_drift(params: EstimatorParams, seed: int):
    r = replay(seed, segments=LOSS_FLIGHT, params=params, gps_off_after_s=40.0)
    k0 = np.searchsorted(r.t, 53.0)          # a second after touchdown
    return np.linalg.norm(r.p_est[-1, :2] - r.p_est[k0, :2]), r


@pytest.mark.parametrize("seed", (0, 1))
def test_gps_lost_standing_still_does_not_drift(seed):
    drift, r = _ground_drift(EstimatorParams(), seed)
    h = r.est.health()
    assert h.at_rest and h.zero_velocity_fusions > 500      # ~10 Hz for a minute
    # zero velocity at 10 Hz with 0.05 m/s 1σ leaves a few mm/s; 0.1 m over the minute
    assert drift < 0.1, drift
    assert np.linalg.norm(r.v_est[-1]) < 0.05
    assert not h.position_ok and not h.gps_ok             # still honest: no GPS


def test_gps_lost_standing_still_drifts_without_zero_velocity():
    # the gyro threshold at its minimum: never at rest (the IMU's own noise exceeds it)
    drift, r = _ground_drift(EstimatorParams(at_rest_gyro_max_rad_s=1e-4), 1)
    assert r.est.health().zero_velocity_fusions == 0
    assert drift > 1.0, drift                              # it drifted 9 m on this seed


def test_no_zero_velocity_in_a_smooth_cruise_without_gps():
    """A constant-velocity leg is IMU-still; without the land detector's word the speed
    gate keeps zero velocity out (straight: 2 m/s, GPS off 25-32 s)."""
    tr, se = scenario("straight", 34.0, seed=5)
    r = run(tr, se, gps_off=(25.0, 32.0))
    assert r.est.health().zero_velocity_fusions == 0


def test_zero_velocity_when_told_landed():
    tr, se = scenario("static", 20.0, seed=6)
    est = Estimator()
    est.set_landed(True)
    r = run(tr, se, gps_off=(8.0, 21.0), est=est)
    h = r.est.health()
    assert h.at_rest and h.zero_velocity_fusions > 50
    k = np.searchsorted(tr.t, 9.0)
    assert np.linalg.norm(r.p[-1, :2] - r.p[k, :2]) < 0.05
