"""Sensor models (docs/model.md §9): noise statistics, quantization, geometry, GPS timing, failures."""

import dataclasses
import math

import numpy as np
import pytest

from sitl.model import load_vehicle
from sitl.model.atmosphere import isa
from sitl.model.vehicle import Sensors
from sitl.sensors import (ABS_PRESSURE_BIT, ACCEL_BITS, BARO_BITS, FAILED_NOISE, GYRO_BITS,
                          MAG_BITS, PRESSURE_ALT_BIT, SENSOR_NAMES, TEMPERATURE_BIT,
                          SensorSuite, geodetic_from_ned, ned_from_geodetic)

G = 9.81
DT = 0.004                      # 250 Hz sensor frames
LEVEL = (1.0, 0.0, 0.0, 0.0)
REST_F = (0.0, 0.0, -G)
ZERO = (0.0, 0.0, 0.0)
S = math.sqrt(0.5)


def sensors(**sections) -> Sensors:
    """Default sensors with some fields replaced: sensors(imu=dict(accel_range=20.0))."""
    cfg = Sensors()
    for name, fields in sections.items():
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **fields)})
    return cfg


def suite(cfg=None, seed=0, lat=0.0, lon=0.0, alt=0.0, dt=DT, quiet=()) -> SensorSuite:
    s = SensorSuite(cfg or Sensors(), np.random.default_rng(seed), lat, lon, alt, dt)
    for name in quiet:
        s.set_noise_scale(name, 0.0)
    return s


def run_imu(s, n, f=REST_F, w=ZERO, q=LEVEL, p=ZERO, dt=DT, t0=0.0):
    """n frames at constant truth; returns (accel (n,3), gyro (n,3), samples)."""
    samples = [s.imu(t0 + i * dt, f, w, q, p) for i in range(n)]
    return (np.array([x.accel_b for x in samples]), np.array([x.gyro_b for x in samples]),
            samples)


NO_IMU_BIAS = dict(accel_bias_walk=0.0, accel_initial_bias=0.0, gyro_bias_walk=0.0,
                   gyro_initial_bias=0.0)


# ------------------------------------------------------------------ config

def test_vehicle_file_gives_model_md_defaults():
    cfg = load_vehicle().sensors
    assert cfg == Sensors()
    assert (cfg.imu.accel_noise_density, cfg.imu.gyro_bias_walk) == (2.0e-3, 4.0e-5)
    assert (cfg.gps.rate_hz, cfg.gps.latency_s, cfg.gps.wander_time_s) == (10.0, 0.1, 60.0)


# ------------------------------------------------------------- accel, gyro

def test_accelerometer_at_rest_reads_minus_g():
    acc, gyro, _ = run_imu(suite(seed=1), 250)
    sigma = 2.0e-3 / math.sqrt(DT)
    # Mean over 1 s: initial bias (|b| <= 0.05) + walk (3e-3 sqrt(1 s)) + noise/sqrt(250).
    tol = 0.05 + 3 * 3e-3 + 4 * sigma / math.sqrt(250)
    assert np.all(np.abs(acc.mean(axis=0) - REST_F) < tol)
    assert acc.mean(axis=0)[2] == pytest.approx(-9.81, abs=tol)
    assert np.all(np.abs(gyro.mean(axis=0)) < 0.003 + 3 * 4e-5 + 4 * 1.58e-3 / math.sqrt(250))


def test_white_noise_sigma_is_density_over_sqrt_dt():
    s = suite(sensors(imu=NO_IMU_BIAS), seed=2)
    f, w = (0.3, -0.2, -G), (0.01, 0.02, -0.03)
    acc, gyro, _ = run_imu(s, 5000, f=f, w=w)
    for meas, truth, density in ((acc, f, 2.0e-3), (gyro, w, 1.0e-4)):
        err = meas - truth
        assert err.std() == pytest.approx(density / math.sqrt(DT), rel=0.05)
        assert np.all(np.abs(err.mean(axis=0)) < 4 * density / math.sqrt(DT) / math.sqrt(5000))
        lag1 = np.mean([np.corrcoef(err[:-1, j], err[1:, j])[0, 1] for j in range(3)])
        assert abs(lag1) < 0.05                       # white: uncorrelated frame to frame


def test_bias_random_walk_variance_grows_as_density_squared_times_t():
    dt, n1, n2, runs = 0.02, 50, 200, 400         # t1 = 1 s, t2 = 4 s
    cfg = sensors(imu=dict(accel_noise_density=0.0, gyro_noise_density=0.0,
                           accel_initial_bias=0.0, gyro_initial_bias=0.0,
                           accel_resolution=0.0, gyro_resolution=0.0))
    a1, a2, g1, g2 = [], [], [], []
    for seed in range(runs):
        acc, gyro, _ = run_imu(suite(cfg, seed=seed, dt=dt), n2 + 1, dt=dt)
        a1.append(acc[n1] - REST_F)
        a2.append(acc[n2] - REST_F)
        g1.append(gyro[n1])
        g2.append(gyro[n2])
    for x1, x2, nb in ((a1, a2, 3e-3), (g1, g2, 4e-5)):
        v1, v2 = np.var(x1), np.var(x2)
        assert v1 == pytest.approx(nb**2 * n1 * dt, rel=0.15)
        assert v2 == pytest.approx(nb**2 * n2 * dt, rel=0.15)
        assert v2 / v1 == pytest.approx(4.0, rel=0.2)
        x2 = np.array(x2)
        assert abs(np.corrcoef(x2[:, 0], x2[:, 1])[0, 1]) < 0.2      # independent axes
        assert abs(np.corrcoef(x2[:, 1], x2[:, 2])[0, 1]) < 0.2


def test_initial_bias_uniform_within_bound_and_nonzero():
    cfg = sensors(imu=dict(accel_noise_density=0.0, gyro_noise_density=0.0,
                           accel_bias_walk=0.0, gyro_bias_walk=0.0,
                           accel_resolution=0.0, gyro_resolution=0.0))
    acc_b, gyro_b = [], []
    for seed in range(300):
        s = suite(cfg, seed=seed)
        sample = s.imu(0.0, REST_F, ZERO, LEVEL, ZERO)
        acc_b.append(sample.accel_b - REST_F)
        gyro_b.append(sample.gyro_b)
        np.testing.assert_allclose(s.accel_bias_b, acc_b[-1], atol=1e-12)   # (f+b)−f: ε|f| = 2e−15
    # n = 300 seeds per axis.  P(no |b| > 0.95 bound on an axis) = 0.95^300 = 2e−7.  The
    # sample variance of a uniform has relative σ √((κ − 1)/n) = √(0.8/300) = 0.052 (κ = 1.8):
    # rel 0.15 is 2.9σ.  A correlation coefficient has σ = 1/√n = 0.058: 0.2 is 3.5σ.
    # (Seeded, so these are fixed draws; the bounds say how unlikely a false alarm is if the
    # seeds change.)  A normal instead of a uniform bias (var b²·1 vs b²/3) fails the variance.
    for b, bound in ((np.array(acc_b), 0.05), (np.array(gyro_b), 0.003)):
        assert np.all(np.abs(b) <= bound)
        assert np.all(b != 0.0)
        assert np.abs(b).max() > 0.95 * bound
        assert b.var() == pytest.approx(bound**2 / 3, rel=0.15)      # uniform in [-b, b]
        assert abs(np.corrcoef(b[:, 0], b[:, 1])[0, 1]) < 0.2         # independent axes


def test_noise_scale_multiplies_every_noise_figure():
    cfg = sensors(imu=dict(accel_resolution=0.0, gyro_resolution=0.0))
    f, w = (0.5, 0.1, -G), (0.1, 0.0, 0.2)
    one, two = suite(cfg, seed=3), suite(cfg, seed=3)
    two.set_noise_scale("accel", 2.0)
    two.set_noise_scale("gyro", 2.0)
    a1, g1, _ = run_imu(one, 200, f=f, w=w)
    a2, g2, _ = run_imu(two, 200, f=f, w=w)
    # White noise, initial bias and walk all doubled: the same draws, twice the error.
    # Subtracting f (≤ 9.81) costs ε|f| = 2e−15 absolute, so atol 1e−12 (gyro: |w| ≤ 0.2,
    # 1e−14); rtol 1e−9 covers the walk's sum over 200 steps (≤ 200 ε relative = 4e−14)
    np.testing.assert_allclose(a2 - f, 2.0 * (a1 - f), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(g2 - w, 2.0 * (g1 - w), rtol=1e-9, atol=1e-14)


def test_quantization_steps():
    s = suite(quiet=SENSOR_NAMES, alt=123.0)
    x = s.imu(0.0, (0.12345, -1.00049, -9.8106), (0.012345, -0.00016, 1.23456), LEVEL,
              (0.0, 0.0, -4.321))
    # k × step for an integer k: one rounding, ≤ ε × 9.811 = 2e−15 from the decimal value
    np.testing.assert_allclose(x.accel_b, (0.123, -1.000, -9.811), atol=1e-12)
    np.testing.assert_allclose(x.gyro_b, (0.0123, -0.0002, 1.2346), atol=1e-12)
    for value, step in ((x.mag_b_G, 1e-4), (x.abs_pressure_hPa * 100.0, 0.01)):
        k = np.asarray(value) / step
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    assert x.abs_pressure_hPa * 100 == pytest.approx(isa(127.321)[1], abs=0.005 + 1e-9)
    assert x.abs_pressure_hPa * 100 != pytest.approx(isa(127.321)[1], abs=1e-6)


def test_range_clipping():
    s = suite(quiet=("accel", "gyro"))
    x = s.imu(0.0, (200.0, -200.0, 50.0), (40.0, -40.0, 1.0), LEVEL, ZERO)
    np.testing.assert_allclose(x.accel_b, (156.9, -156.9, 50.0), atol=1e-12)   # clip: exact
    np.testing.assert_allclose(x.gyro_b, (34.9, -34.9, 1.0), atol=1e-12)
    # Noise is added before the clip: a saturated axis never reads beyond full scale.
    acc, _, _ = run_imu(suite(sensors(imu=NO_IMU_BIAS), seed=4), 200, f=(156.9, 0.0, -G))
    assert acc[:, 0].max() == pytest.approx(156.9)
    assert 0.3 < np.mean(acc[:, 0] == acc[:, 0].max()) < 0.7     # the upper half is clipped
    assert acc[:, 0].min() < 156.9 - 0.03


# --------------------------------------------------------------------- mag

@pytest.mark.parametrize("q, expected", [
    (LEVEL, (0.25, 0.0, 0.5 * math.sin(math.radians(60)))),           # level, facing north
    ((S, 0.0, 0.0, S), (0.0, -0.25, 0.5 * math.sin(math.radians(60)))),  # yaw 90: facing east
    ((S, S, 0.0, 0.0), (0.25, 0.5 * math.sin(math.radians(60)), 0.0)),   # roll 90: right wing down
    ((S, 0.0, S, 0.0), (-0.5 * math.sin(math.radians(60)), 0.0, 0.25)),  # pitch 90: nose up
])
def test_magnetometer_is_field_in_body_axes(q, expected):
    s = suite(quiet=("mag",))
    np.testing.assert_allclose(s.imu(0.0, REST_F, ZERO, q, ZERO).mag_b_G, expected, atol=5e-5)


def test_magnetometer_declination_and_noise():
    s = suite(sensors(magnetometer=dict(declination_deg=90.0)), quiet=("mag",))
    np.testing.assert_allclose(s.imu(0.0, REST_F, ZERO, LEVEL, ZERO).mag_b_G,
                               (0.0, 0.25, 0.5 * math.sin(math.radians(60))), atol=5e-5)
    # Field toward east, vehicle facing east: the horizontal part is dead ahead.
    np.testing.assert_allclose(s.imu(0.02, REST_F, ZERO, (S, 0.0, 0.0, S), ZERO).mag_b_G,
                               (0.25, 0.0, 0.5 * math.sin(math.radians(60))), atol=5e-5)
    s = suite(seed=5)
    samples = run_imu(s, 5000 * 5)[2]
    fresh = np.array([x.mag_b_G for x in samples if x.fields_updated & MAG_BITS])
    assert len(fresh) == 5000
    assert (fresh - s.mag_ned_G).std() == pytest.approx(0.005, rel=0.05)


def test_fields_updated_and_rates():
    samples = run_imu(suite(), 250)[2]
    bits = [x.fields_updated for x in samples]
    full = ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS
    assert full == 0b1101111111111
    assert BARO_BITS == ABS_PRESSURE_BIT | PRESSURE_ALT_BIT | TEMPERATURE_BIT
    assert bits[:6] == [full, 0x3F, 0x3F, 0x3F, 0x3F, full]      # mag and baro at 50 Hz
    assert sum(1 for b in bits if b & MAG_BITS) == 50
    assert sum(1 for b in bits if b & BARO_BITS == BARO_BITS) == 50
    # Between updates the last mag/baro values are carried, unflagged.
    assert np.array_equal(samples[1].mag_b_G, samples[0].mag_b_G)
    assert samples[3].abs_pressure_hPa == samples[0].abs_pressure_hPa


# -------------------------------------------------------------------- baro

def test_barometer_tracks_altitude():
    home = 100.0
    s = suite(seed=6, alt=home)
    dt, n = DT, 5000                           # 20 s climbing to 500 m above home
    errors = []
    for i in range(n):
        h_rel = 25.0 * i * dt
        x = s.imu(i * dt, REST_F, ZERO, LEVEL, (0.0, 0.0, -h_rel))
        if x.fields_updated & BARO_BITS:
            errors.append(x.pressure_alt_m - (home + h_rel))
            _, _, rho = isa(home + h_rel)
            sigma_m = math.hypot(1.5, 0.1 * math.sqrt(i * dt)) / (rho * 9.81)
            assert abs(errors[-1]) < 4.5 * sigma_m
    errors = np.array(errors)
    assert len(errors) == 1000
    sigma_m = 1.5 / (isa(home + 250.0)[2] * 9.81)                     # about 0.13 m
    assert np.sqrt(np.mean(errors**2)) == pytest.approx(sigma_m, rel=0.15)
    assert abs(errors.mean()) < 3 * (sigma_m / math.sqrt(len(errors)) + 0.1 * math.sqrt(20) / 11.5)


def test_barometer_pressure_and_temperature_are_isa():
    s = suite(quiet=("baro",), alt=1000.0)
    x = s.imu(0.0, REST_F, ZERO, LEVEL, (0.0, 0.0, 0.0))
    assert x.temperature_C == pytest.approx(8.5, abs=1e-9)
    assert x.abs_pressure_hPa == pytest.approx(898.7452, abs=1e-4)
    assert x.pressure_alt_m == pytest.approx(1000.0, abs=1e-3)


def test_barometer_drift_is_a_random_walk():
    cfg = sensors(barometer=dict(noise_Pa=0.0, resolution_Pa=0.0, rate_hz=25.0))
    dt, n, runs = 0.04, 100, 400                                 # 4 s
    drift = []
    for seed in range(runs):
        s = suite(cfg, seed=seed, dt=dt)
        x = run_imu(s, n + 1, dt=dt)[2][-1]
        drift.append(x.abs_pressure_hPa * 100.0 - isa(0.0)[1])
    assert np.var(drift) == pytest.approx(0.1**2 * n * dt, rel=0.2)


# --------------------------------------------------------------------- GPS

def fly_gps(s, n, dt, truth, t0=0.0):
    """Frames from t0 with truth(t) -> (p_ned, v_ned); returns the GPS samples produced."""
    out = []
    for i in range(n):
        t = t0 + i * dt
        p, v = truth(t)
        s.push_truth(t, p, v)
        g = s.gps(t)
        if g is not None:
            out.append(g)
    return out


def step_north(t_step, d=10.0):
    return lambda t: ((d if t >= t_step - 1e-9 else 0.0, 0.0, 0.0), ZERO)


@pytest.mark.parametrize("latency", [0.1, 0.055, 0.0])
def test_gps_latency(latency):
    dt = 0.01
    cfg = sensors(gps=dict(rate_hz=100.0, latency_s=latency))
    s = suite(cfg, dt=dt, quiet=("gps",))
    out = fly_gps(s, 300, dt, step_north(1.0))
    north = [ned_from_geodetic(g.lat_deg, g.lon_deg, g.alt_m, 0.0, 0.0, 0.0)[0] for g in out]
    first = next(g for g, x in zip(out, north) if x > 5.0)
    assert latency - 1e-9 <= first.time_s - 1.0 <= latency + dt + 1e-9
    assert all(x == pytest.approx(0.0, abs=0.01)
               for g, x in zip(out, north) if g.time_s < 1.0 + latency - 1e-9)
    assert all(g.time_s - latency - dt - 1e-9 <= g.truth_time_s <= g.time_s - latency + 1e-9
               for g in out if g.time_s > latency + dt)


def test_gps_rate():
    out = fly_gps(suite(), 2500, DT, lambda t: (ZERO, ZERO))           # 10 s at 250 Hz
    times = np.array([g.time_s for g in out])
    assert len(out) == 100
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
    out = fly_gps(suite(sensors(gps=dict(rate_hz=7.0))), 2500, DT, lambda t: (ZERO, ZERO))
    assert len(out) == 70
    gaps = np.diff([g.time_s for g in out])
    assert np.all(gaps > 1 / 7 - DT - 1e-9) and np.all(gaps < 1 / 7 + DT + 1e-9)


def test_gps_white_noise_sigma():
    cfg = sensors(gps=dict(horizontal_wander_m=0.0, vertical_wander_m=0.0, latency_s=0.0))
    out = fly_gps(suite(cfg, dt=0.1, seed=7), 4000, 0.1, lambda t: (ZERO, ZERO))
    p = np.array([ned_from_geodetic(g.lat_deg, g.lon_deg, g.alt_m, 0, 0, 0) for g in out])
    v = np.array([g.vel_ned_m_s for g in out])
    assert p[:, :2].std() == pytest.approx(0.3, rel=0.05)
    assert p[:, 2].std() == pytest.approx(0.5, rel=0.05)
    assert v.std() == pytest.approx(0.05, rel=0.05)


def test_gps_wander_is_gauss_markov():
    tau, dt = 1.0, 0.1
    cfg = sensors(gps=dict(horizontal_noise_m=0.0, vertical_noise_m=0.0, latency_s=0.0,
                           wander_time_s=tau))
    out = fly_gps(suite(cfg, dt=dt, seed=8), 20000, dt, lambda t: (ZERO, ZERO))
    p = np.array([ned_from_geodetic(g.lat_deg, g.lon_deg, g.alt_m, 0, 0, 0) for g in out])
    assert p[:, 0].std() == pytest.approx(0.5, rel=0.08)
    assert p[:, 1].std() == pytest.approx(0.5, rel=0.08)
    assert p[:, 2].std() == pytest.approx(1.0, rel=0.08)
    lag = int(round(tau / dt))                                        # correlation e^-1 at tau
    r = np.mean([np.corrcoef(p[:-lag, j], p[lag:, j])[0, 1] for j in range(3)])
    assert r == pytest.approx(math.exp(-1.0), abs=0.06)
    # The wander starts from its stationary law: the first fix already has the full spread.
    first = np.array([fly_gps(suite(cfg, dt=dt, seed=k), 1, dt, lambda t: (ZERO, ZERO))[0].alt_m
                      for k in range(400)])
    assert first.std() == pytest.approx(1.0, rel=0.15)


def test_gps_reported_accuracy_and_fix():
    g = fly_gps(suite(), 1, DT, lambda t: (ZERO, ZERO))[0]
    assert (g.fix_type, g.satellites) == (3, 10)
    assert (g.eph_cm, g.epv_cm) == (58, 112)           # hypot(0.3, 0.5) m, hypot(0.5, 1.0) m


def test_lat_lon_conversion():
    lat, lon, alt = geodetic_from_ned((1.0, 1.0, -2.0), 0.0, 0.0, 100.0)
    assert lat == pytest.approx(8.99e-6, abs=0.005e-6)          # 1 m north at the equator
    assert lon == pytest.approx(8.99e-6, abs=0.005e-6)
    assert alt == 102.0
    _, lon60, _ = geodetic_from_ned((0.0, 1.0, 0.0), 60.0, 10.0, 0.0)
    assert lon60 - 10.0 == pytest.approx(2 * 8.9932e-6, rel=1e-4)  # 1/cos 60°
    _, lon_w, _ = geodetic_from_ned((0.0, 10.0, 0.0), 0.0, 179.99995, 0.0)
    assert lon_w == pytest.approx(-179.99996, abs=1e-6)            # wraps at the antimeridian
    p = (123.4, -567.8, 9.1)
    np.testing.assert_allclose(ned_from_geodetic(*geodetic_from_ned(p, 47.4, 8.5, 400.0),
                                                 47.4, 8.5, 400.0), p, atol=1e-6)


def test_gps_mavlink_fields():
    s = suite(quiet=("gps",), lat=47.0, lon=8.0, alt=100.0, dt=0.1)
    v = (1.234, -2.5, 0.3)
    g = fly_gps(s, 1, 0.1, lambda t: ((1.0, 0.0, -10.5), v))[0]
    assert g.lat_degE7 == round((47.0 + 8.99321e-6) * 1e7)
    assert g.lon_degE7 == 80000000
    assert g.alt_mm == 110500
    assert (g.vn_cm_s, g.ve_cm_s, g.vd_cm_s) == (123, -250, 30)
    assert g.vel_cm_s == round(100 * math.hypot(1.234, 2.5)) == 279
    assert g.cog_cdeg == round(100 * (math.degrees(math.atan2(-2.5, 1.234)) + 360.0))
    assert g.eph_cm == 1 and g.eph_m == 0.0          # noiseless: claims the 1 cm floor


# ---------------------------------------------------------- noise scale 0

def test_noise_scale_zero_gives_truth():
    s = suite(sensors(magnetometer=dict(declination_deg=-30.0)), quiet=SENSOR_NAMES, alt=250.0,
              lat=47.0, lon=8.0)
    rng = np.random.default_rng(9)
    for i in range(20):
        f, w = rng.uniform(-20, 20, 3), rng.uniform(-3, 3, 3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p, v = rng.uniform(-100, 100, 3), rng.uniform(-5, 5, 3)
        t = i * 0.1                          # every call a fresh mag, baro and GPS sample
        x = s.imu(t, f, w, q, p)
        np.testing.assert_allclose(x.accel_b, f, atol=0.5e-3 + 1e-12)
        np.testing.assert_allclose(x.gyro_b, w, atol=0.5e-4 + 1e-12)
        R = np.array([[q[0]**2 + q[1]**2 - q[2]**2 - q[3]**2, 2 * (q[1] * q[2] - q[0] * q[3]),
                       2 * (q[1] * q[3] + q[0] * q[2])],
                      [2 * (q[1] * q[2] + q[0] * q[3]), q[0]**2 - q[1]**2 + q[2]**2 - q[3]**2,
                       2 * (q[2] * q[3] - q[0] * q[1])],
                      [2 * (q[1] * q[3] - q[0] * q[2]), 2 * (q[2] * q[3] + q[0] * q[1]),
                       q[0]**2 - q[1]**2 - q[2]**2 + q[3]**2]])
        np.testing.assert_allclose(x.mag_b_G, R.T @ s.mag_ned_G, atol=0.5e-4 + 1e-12)
        assert x.abs_pressure_hPa * 100 == pytest.approx(isa(250.0 - p[2])[1], abs=0.005 + 1e-9)
        assert x.fields_updated == ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS
        s.push_truth(t, p, v)
        g = s.gps(t + 0.1)                 # latency 0.1 s: exactly this truth
        assert g.truth_time_s == t
        lat, lon, alt = geodetic_from_ned(p, 47.0, 8.0, 250.0)
        assert (g.lat_deg, g.lon_deg, g.alt_m) == (lat, lon, alt)
        np.testing.assert_array_equal(g.vel_ned_m_s, v)
        omega = rng.uniform(0, 800, 4)
        np.testing.assert_array_equal(s.rotor_speed(omega), omega)


def test_rotor_speed_noise():
    s = suite(seed=10)
    omega = np.array([300.0, 350.0, 400.0, 450.0])
    meas = np.array([s.rotor_speed(omega) for _ in range(5000)])
    assert (meas / omega - 1.0).std() == pytest.approx(0.01, rel=0.05)
    assert np.all(np.abs(meas.mean(axis=0) / omega - 1.0) < 4 * 0.01 / math.sqrt(5000))
    with pytest.raises(ValueError, match="4 speeds"):
        s.rotor_speed(np.ones(3))


# --------------------------------------------------------- enable, failure

def test_disabled_sensor_clears_its_bits():
    s = suite(seed=11)
    s.imu(0.0, REST_F, ZERO, LEVEL, ZERO)
    s.set_enabled("accel", False)
    s.set_enabled("mag", False)
    x = s.imu(5 * DT, REST_F, ZERO, LEVEL, ZERO)           # a mag and baro frame
    assert x.fields_updated == GYRO_BITS | BARO_BITS
    assert np.array_equal(x.accel_b, ZERO) and np.array_equal(x.mag_b_G, ZERO)
    s.set_enabled("baro", False)
    s.set_enabled("gyro", False)
    assert s.imu(10 * DT, REST_F, ZERO, LEVEL, ZERO).fields_updated == 0
    s.set_enabled("gps", False)
    s.set_enabled("rotor_speed", False)
    s.push_truth(0.0, ZERO, ZERO)
    assert s.gps(0.0) is None
    assert s.rotor_speed(np.full(4, 300.0)) is None
    for name in SENSOR_NAMES:
        s.set_enabled(name, True)
    assert s.imu(15 * DT, REST_F, ZERO, LEVEL, ZERO).fields_updated == 0x1BFF
    assert s.gps(0.1) is not None and s.rotor_speed(np.full(4, 300.0)) is not None


def test_sensors_draw_independently():
    """Disabling or failing one sensor leaves the others' readings unchanged, bit for bit."""
    a, b = suite(seed=12), suite(seed=12)
    b.set_enabled("mag", False)
    b.set_failure("gyro", "noise")
    b.set_noise_scale("baro", 0.0)
    xa, ya = run_imu(a, 100)[0], [a.rotor_speed(np.full(4, 300.0)) for _ in range(10)]
    xb, yb = run_imu(b, 100)[0], [b.rotor_speed(np.full(4, 300.0)) for _ in range(10)]
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(ya, yb)
    # And the gyro, after recovering, is back on the same noise as if it never failed.
    b.set_failure("gyro", None)
    np.testing.assert_array_equal(run_imu(a, 5, t0=1.0)[1], run_imu(b, 5, t0=1.0)[1])


def test_failure_stuck_repeats_last_value():
    s = suite(seed=13)
    for i in range(10):
        last = s.imu(i * DT, (0.1 * i, 0.0, -G), ZERO, LEVEL, ZERO)
    s.set_failure("accel", "stuck")
    s.set_failure("mag", "stuck")
    for i in range(10, 30):
        x = s.imu(i * DT, (0.1 * i, 0.0, -G), ZERO, (S, 0.0, 0.0, S), ZERO)
        assert np.array_equal(x.accel_b, last.accel_b)
        assert np.array_equal(x.mag_b_G, last.mag_b_G)        # although the vehicle yawed 90°
        assert x.fields_updated & ACCEL_BITS == ACCEL_BITS
    s.set_failure("accel", None)
    x = s.imu(30 * DT, (3.0, 0.0, -G), ZERO, LEVEL, ZERO)
    assert x.accel_b[0] == pytest.approx(3.0, abs=0.2)


def test_failure_zero_noise_off_imu():
    s = suite(seed=14, alt=100.0)
    s.set_failure("accel", "zero")
    s.set_failure("baro", "zero")
    x = s.imu(0.0, REST_F, ZERO, LEVEL, ZERO)
    assert np.array_equal(x.accel_b, ZERO) and x.fields_updated & ACCEL_BITS == ACCEL_BITS
    assert (x.abs_pressure_hPa, x.pressure_alt_m, x.temperature_C) == (0.0, 0.0, 0.0)
    assert x.fields_updated & BARO_BITS == BARO_BITS
    s.set_failure("accel", "noise")
    acc = run_imu(s, 2000, t0=DT)[0]
    assert (acc - REST_F).std() == pytest.approx(FAILED_NOISE["accel"], rel=0.05)
    s.set_failure("gyro", "off")
    x = s.imu(3000 * DT, REST_F, (1.0, 0.0, 0.0), LEVEL, ZERO)
    assert x.fields_updated & GYRO_BITS == 0 and np.array_equal(x.gyro_b, ZERO)
    s.set_failure("gyro", None)
    assert s.imu(3001 * DT, REST_F, ZERO, LEVEL, ZERO).fields_updated & GYRO_BITS == GYRO_BITS


def test_failure_gps_and_rotor_speed():
    s = suite(seed=15, lat=47.0, lon=8.0)
    moving = lambda t: ((5.0 * t, 0.0, 0.0), (5.0, 0.0, 0.0))  # noqa: E731
    good = fly_gps(s, 250, DT, moving)[-1]
    s.set_failure("gps", "stuck")
    stuck = fly_gps(s, 250, DT, moving, t0=1.0)
    assert len(stuck) == 10
    assert all((g.lat_degE7, g.vn_cm_s, g.fix_type) == (good.lat_degE7, good.vn_cm_s, 3)
               for g in stuck)
    s.set_failure("gps", "off")
    g = fly_gps(s, 25, DT, moving, t0=2.0)[0]
    assert (g.fix_type, g.satellites, g.eph_cm, g.lat_degE7) == (0, 0, 65535, 0)
    assert math.isnan(g.lat_deg)
    s.set_failure("gps", "zero")
    g = fly_gps(s, 25, DT, moving, t0=2.1)[0]
    assert (g.lat_degE7, g.lon_degE7, g.alt_mm, g.vn_cm_s, g.fix_type) == (0, 0, 0, 0, 3)
    s.set_failure("gps", None)
    g = fly_gps(s, 25, DT, moving, t0=2.2)[0]
    assert g.vn_cm_s == pytest.approx(500, abs=25) and g.fix_type == 3
    s.set_failure("gps", "noise")
    out = fly_gps(s, 25000, DT, lambda t: (ZERO, ZERO), t0=2.3)
    north = [ned_from_geodetic(g.lat_deg, g.lon_deg, g.alt_m, 47.0, 8.0, 0.0)[0] for g in out]
    assert np.std(north) == pytest.approx(FAILED_NOISE["gps"], rel=0.1)

    omega = np.full(4, 300.0)
    last = s.rotor_speed(omega)
    s.set_failure("rotor_speed", "stuck")
    np.testing.assert_array_equal(s.rotor_speed(2 * omega), last)
    s.set_failure("rotor_speed", "zero")
    np.testing.assert_array_equal(s.rotor_speed(omega), np.zeros(4))
    s.set_failure("rotor_speed", "off")
    assert s.rotor_speed(omega) is None
    s.set_failure("rotor_speed", "noise")
    meas = np.array([s.rotor_speed(np.full(4, 10.0)) for _ in range(2000)])
    assert meas.min() == 0.0                                  # a speed never reads negative
    assert (meas / 10.0 - 1.0).std() > 0.2


def test_bad_controls_are_rejected():
    s = suite()
    with pytest.raises(ValueError, match="unknown sensor 'lidar'"):
        s.set_failure("lidar", "zero")
    with pytest.raises(ValueError, match="unknown failure mode 'melted'"):
        s.set_failure("gyro", "melted")
    with pytest.raises(ValueError, match="noise scale"):
        s.set_noise_scale("gyro", -1.0)
    with pytest.raises(TypeError, match="Generator"):
        SensorSuite(Sensors(), 42, 0.0, 0.0, 0.0, DT)
    with pytest.raises(ValueError, match="home_lat_deg"):
        SensorSuite(Sensors(), np.random.default_rng(), 90.0, 0.0, 0.0, DT)


# ------------------------------------------------------------ determinism

def record(seed):
    s = suite(seed=seed, lat=47.0, lon=8.0, alt=400.0)
    imu, gps, rotor = [], [], []
    for i in range(500):
        t = i * DT
        x = s.imu(t, REST_F, ZERO, LEVEL, (0.0, 0.0, -t))
        imu.append(np.concatenate([x.accel_b, x.gyro_b, x.mag_b_G,
                                   [x.abs_pressure_hPa, x.fields_updated]]))
        s.push_truth(t, (t, 0.0, -t), (1.0, 0.0, -1.0))
        g = s.gps(t)
        if g is not None:
            gps.append((g.lat_deg, g.lon_deg, g.alt_m, *g.vel_ned_m_s))
        rotor.append(s.rotor_speed(np.full(4, 361.0)))
    return np.array(imu), np.array(gps), np.array(rotor)


def test_determinism_with_a_seed():
    a, b, c = record(42), record(42), record(43)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for x, z in zip(a, c):
        assert not np.array_equal(x, z)
