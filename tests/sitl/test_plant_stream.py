"""The plant process's HIL stream over real UDP: rates, time stamps, the frame's content,
the accelerometer at rest and the initial attitude (issue 3, "What it must show").

Every test starts ``python -m sitl`` as a real process (``gcs_tools.testing.SitlPlant``)
and talks to it from a stand-in autopilot (tests/sitl/harness.py) in lockstep; nothing here
sleeps on the wall clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_tools.testing import SitlPlant
from harness import FRAME_US, PLANT_COMPONENT, Responder, SimClient, airborne

pytestmark = pytest.mark.usefixtures("warm_kernels")

DURATION_S = 2.0


@pytest.fixture(scope="module")
def ground_stream(tmp_path_factory):
    """Resting on the ground, disarmed, lockstep, 2 s, every message recorded.

    At t = 1 s (the plant waiting in lockstep on that frame) the accelerometer noise is
    switched off with SIM_ACC_NOISE = 0, so the frames after it read the truth.
    """
    run_dir = tmp_path_factory.mktemp("ground_stream")
    with SitlPlant(run_dir, seed=11, plant_args=("--duration", DURATION_S)) as plant:
        r = Responder(plant.port, record=True, system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        try:
            r.run(1.0)
            echo = sim.param_set("SIM_ACC_NOISE", 0.0)
            bound = udp_bindings(plant.port)
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
        assert plant.wait(10) == 0, plant.output()
    return r, echo, bound


def udp_bindings(port: int) -> list:
    """Local addresses (hex, as /proc/net/udp shows them) of UDP sockets bound to port."""
    rows = open("/proc/net/udp").read().splitlines()[1:]
    return [row.split()[1].split(":")[0] for row in rows
            if int(row.split()[1].split(":")[1], 16) == port]


def frame_messages(r: Responder, kind: str):
    return [(t, m) for t in r.frames for m in r.frame_msgs[t] if m.get_type() == kind]


def test_hil_sensor_every_4000_us_nothing_lost_or_reordered(ground_stream):
    r, _, _ = ground_stream
    n = int(round(DURATION_S * 1e6 / FRAME_US))
    assert r.frames == [k * FRAME_US for k in range(n)]          # 250 Hz, from t = 0, exact
    # Every datagram seen (resends included) is the newest frame again or the next one:
    # nothing skipped, nothing out of order.
    steps = np.diff(r.received)
    assert set(steps.tolist()) <= {0, FRAME_US}
    assert r.received.count(0) == 1          # the first frame is sent once, not twice
    for t in r.frames:
        msgs = r.frame_msgs[t]
        assert msgs[-1].get_type() == "HIL_SENSOR"                # closes the frame
        assert msgs[-1].time_usec == t
        assert all((m.get_srcSystem(), m.get_srcComponent()) == (r.system_id, PLANT_COMPONENT)
                   for m in msgs)
        # accelerometer and gyro are fresh in every frame
        assert msgs[-1].fields_updated & 0x3F == 0x3F


def test_plant_binds_to_loopback_only(ground_stream):
    _, _, bound = ground_stream
    assert bound == ["0100007F"]                                 # 127.0.0.1, nothing else


def test_hil_sensor_baro_mag_fields_and_values_at_rest(ground_stream, vehicle):
    r, _, _ = ground_stream
    sensors = [m for _, m in frame_messages(r, "HIL_SENSOR")]
    mag_fresh = [m for m in sensors if m.fields_updated & 0x1C0 == 0x1C0]
    baro_fresh = [m for m in sensors if m.fields_updated & 0x1A00 == 0x1A00]
    assert len(mag_fresh) == len(baro_fresh) == 100              # 50 Hz each over 2 s
    assert all(m.fields_updated & 0x0400 == 0 for m in sensors)  # no airspeed sensor
    # At rest 0.1 m above a sea-level home: ISA 1013.24 hPa, 15.0 degC (1.5 Pa noise).
    assert all(abs(m.abs_pressure - 1013.24) < 0.1 for m in baro_fresh)
    assert all(abs(m.pressure_alt - 0.1) < 1.0 for m in baro_fresh)
    assert all(abs(m.temperature - 15.0) < 0.01 for m in baro_fresh)
    # level, nose north: the field's north and down components, 0.005 G noise
    mag = vehicle.sensors.magnetometer
    inc = np.radians(mag.inclination_deg)
    assert np.mean([m.xmag for m in mag_fresh]) == pytest.approx(
        mag.field_G * np.cos(inc), abs=0.003)
    assert np.mean([m.zmag for m in mag_fresh]) == pytest.approx(
        mag.field_G * np.sin(inc), abs=0.003)


def test_rotor_speeds_gps_truth_battery_heartbeat_rates(ground_stream):
    r, _, _ = ground_stream
    for t in r.frames:
        rpm = [m for m in r.frame_msgs[t] if m.get_type() == "RAW_RPM"]
        assert [m.index for m in rpm] == [0, 1, 2, 3]             # RAW_RPM x 4 per frame
        assert all(m.frequency == 0.0 for m in rpm)                # resting, rotors still
    gps = frame_messages(r, "HIL_GPS")
    assert [t for t, _ in gps] == list(range(0, int(DURATION_S * 1e6), 100_000))  # 10 Hz
    assert all(m.time_usec == t and m.fix_type == 3 for t, m in gps)
    truth = frame_messages(r, "HIL_STATE_QUATERNION")
    assert [t for t, _ in truth] == list(range(0, int(DURATION_S * 1e6), 20_000))  # 50 Hz
    assert all(m.time_usec == t for t, m in truth)
    battery = frame_messages(r, "BATTERY_STATUS")
    assert [t for t, _ in battery] == list(range(0, int(DURATION_S * 1e6), 100_000))
    # a full 3S pack at rest: 12.6 V, 100 %
    assert all(m.voltages[0] == 12600 and m.battery_remaining == 100 for _, m in battery)
    beats = frame_messages(r, "HEARTBEAT")
    assert [t for t, _ in beats] == [0, 1_000_000]                # 1 Hz
    assert r.counts["ODOMETRY"] == len(r.frames)


def test_accelerometer_reads_minus_g_on_the_ground(ground_stream, vehicle):
    r, echo, _ = ground_stream
    g = vehicle.environment.gravity_m_s2
    acc = np.array([[m.xacc, m.yacc, m.zacc] for _, m in frame_messages(r, "HIL_SENSOR")])
    t = np.array(r.frames) * 1e-6
    # The frame at t = 1 s was already on its way when the change arrived: it applies from
    # the next frame on.
    noisy, clean = acc[t < 1.0], acc[t > 1.0]
    # Noise on: the reading is -g plus the bias, uniform within +-accel_initial_bias
    # (0.05 m/s^2) and walking 3e-3 m/s^2 per sqrt(s) (3 sigma over 1 s: 0.009), plus white
    # noise 2e-3/sqrt(0.004 s) = 0.032 m/s^2 per sample, 0.002 on the mean of 250.
    bound = vehicle.sensors.imu.accel_initial_bias + 0.009 + 3 * 0.002
    assert abs(noisy[:, 2].mean() + g) < bound
    assert abs(noisy[:, 0].mean()) < bound and abs(noisy[:, 1].mean()) < bound
    assert noisy[:, 2].std() > 0.01                                # the noise is there
    # SIM_ACC_NOISE = 0 from t = 1 s: truth up to the 1e-3 m/s^2 quantization.
    assert echo.param_value == 0.0
    assert np.all(np.abs(clean[:, 2] + g) <= 0.0005 + 1e-9)
    assert np.all(np.abs(clean[:, :2]) <= 0.0005 + 1e-9)
    assert abs(clean[:, 2].mean() + g) < 0.05                     # the criterion


def quat_axis(axis: int, angle: float) -> np.ndarray:
    q = np.zeros(4)
    q[0] = math.cos(angle / 2)
    q[1 + axis] = math.sin(angle / 2)
    return q


def hamilton(a, b) -> np.ndarray:
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0])


def test_initial_attitude_e123_reported_in_state_quaternion_and_odometry(tmp_path, vehicle):
    from sitl.model.frames import dcm_br_from_e123, dcm_from_quat, quat_from_dcm
    roll, pitch, yaw = (math.radians(20.0),) * 3
    with SitlPlant(tmp_path, initial_state=airborne(attitude_e123_deg=(20.0, 20.0, 20.0)),
                   plant_args=("--duration", 0.02)) as plant:
        r = Responder(plant.port, record=True, system_id=plant.system_id)
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
    first = {m.get_type(): m for m in r.frame_msgs[0]}
    q_state = np.array(first["HIL_STATE_QUATERNION"].attitude_quaternion)
    q_odom = np.array(first["ODOMETRY"].q)
    # E123: about x by roll, then the new y by pitch, then the newest z by yaw (intrinsic),
    # so q_ned_b = q_x(roll) (x) q_y(pitch) (x) q_z(yaw), built here independently...
    q_indep = hamilton(hamilton(quat_axis(0, roll), quat_axis(1, pitch)), quat_axis(2, yaw))
    # ... and from the model's frames module (R_ib = R_br^T at r = NED).
    q_model = quat_from_dcm(dcm_br_from_e123(roll, pitch, yaw).T)
    assert np.allclose(q_indep, q_model, atol=1e-12)     # two products of 3 rotations: ~10 ε
    # float32 on the wire: ½ ulp of a unit quaternion component is 6e−8; 1e−6 is ×16
    for q in (q_state, q_odom):
        assert np.allclose(q, q_indep, atol=1e-6) or np.allclose(q, -q_indep, atol=1e-6)
    assert not np.allclose(q_indep, [1, 0, 0, 0], atol=0.1)        # really rotated
    # The magnetometer sees the same attitude: m_b = R_ib^T B_ned (noise 0.005 G, 1 sigma).
    mag = vehicle.sensors.magnetometer
    inc, dec = math.radians(mag.inclination_deg), math.radians(mag.declination_deg)
    b_ned = mag.field_G * np.array([math.cos(inc) * math.cos(dec),
                                    math.cos(inc) * math.sin(dec), math.sin(inc)])
    expected = dcm_from_quat(*q_indep).T @ b_ned
    sensor = first["HIL_SENSOR"]
    measured = np.array([sensor.xmag, sensor.ymag, sensor.zmag])
    # one sample, σ = 0.005 G per axis: 0.025 G is 5σ (two-sided 6e−7 per axis), plus the
    # 1e−4 G quantisation; the level reading differs by > 0.05 G (next line)
    assert np.allclose(measured, expected, atol=0.025)
    assert not np.allclose(measured, b_ned, atol=0.05)            # not the level reading


def test_disabled_sensor_and_noise_scale_options(tmp_path):
    """--disable-sensor gps sends no HIL_GPS; --noise-scale 0 makes the accelerometer exact."""
    import numpy as np
    with SitlPlant(tmp_path, plant_args=("--duration", "1.0", "--disable-sensor", "gps",
                                         "--noise-scale", "0")) as plant:
        r = Responder(plant.port, system_id=plant.system_id)
        accel = []

        def policy(t, latest):
            m = latest["HIL_SENSOR"]
            accel.append((m.xacc, m.yacc, m.zacc))
            return [0.0] * 4, False
        r.policy = policy
        try:
            r.run(0.9, wall_timeout=60)
        finally:
            r.close()
    assert r.counts.get("HIL_GPS", 0) == 0
    assert r.counts["HIL_SENSOR"] >= 225
    a = np.array(accel)
    # resting on its gear, noiseless: exactly -g on z up to the 1e-3 quantization
    assert np.max(np.abs(a[:, 2] + 9.81)) < 2e-3 and np.max(np.abs(a[:, :2])) < 2e-3
