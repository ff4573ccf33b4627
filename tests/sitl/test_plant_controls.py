"""Sim controls over MAVLink: the SIM_* parameter service and MAV_CMD_INJECT_FAILURE, sent to
the plant's own component (system 1+N of instance N, component 25 = MAV_COMP_ID_USER1) from
a separate ground-side socket while the plant runs in lockstep (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.testing import SitlPlant
from harness import PLANT_COMPONENT, Responder, SimClient, voltage_policy

pytestmark = pytest.mark.usefixtures("warm_kernels")

# What the issue asks the plant to expose (wind, Dryden, SDG gust, noise scales, battery,
# per-motor efficiency) and the fault counters; the service may hold more.
REQUIRED = {
    "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB", "SIM_GUST_SPD", "SIM_GUST_DIR",
    "SIM_GUST_RISE", "SIM_GUST_HOLD", "SIM_GUST_START", "SIM_ACC_NOISE", "SIM_GYR_NOISE",
    "SIM_MAG_NOISE", "SIM_BARO_NOISE", "SIM_GPS_NOISE", "SIM_BAT_CAP", "SIM_BAT_SOC",
    "SIM_MOT1_EFF", "SIM_MOT2_EFF", "SIM_MOT3_EFF", "SIM_MOT4_EFF", "SIM_RX_BAD",
    "SIM_RX_DROP", "SIM_RESEND",
}


def name_of(m) -> str:
    return SimClient._name(m)


def test_param_service_list_read_set_and_refusals(tmp_path):
    from sitl.simparams import PARAMS
    with SitlPlant(tmp_path, plant_args=("--duration", 0.4)) as plant:
        r = Responder(plant.port, system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        try:
            r.run(0.2)                                   # the plant now waits at t = 0.2 s
            listed = sim.param_list()
            time_now = sim.param_get("SIM_TIME")
            ok = sim.param_set("SIM_WIND_SPD", 7.5)
            too_big = sim.param_set("SIM_WIND_SPD", 51.0)    # range [0, 50] m/s
            negative = sim.param_set("SIM_BAT_CAP", -1.0)
            not_a_number = sim.param_set("SIM_GUST_SPD", float("nan"))
            read_only = sim.param_set("SIM_RX_BAD", 5.0)
            by_index = sim._request(
                sim.mav.param_request_read_encode(plant.system_id, PLANT_COMPONENT, b"", 3),
                lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 3)
            warnings = [m.text for m in sim.seen if m.get_type() == "STATUSTEXT"]
            # an unknown name is ignored (PARAM protocol), nothing comes back
            sim.send(sim.mav.param_set_encode(plant.system_id, PLANT_COMPONENT, b"SIM_NO_SUCH",
                                              1.0, mavlink.MAV_PARAM_TYPE_REAL32))
            unknown = sim._wait_for(lambda m: m.get_type() == "PARAM_VALUE", 0.3)
            # addressed to another component: not ours
            other = SimClient(plant.control_port, target_system=plant.system_id,
                              target_component=mavlink.MAV_COMP_ID_AUTOPILOT1)
            other.send(other.mav.param_request_list_encode(plant.system_id,
                                                           mavlink.MAV_COMP_ID_AUTOPILOT1))
            foreign = other._wait_for(lambda m: m.get_type() == "PARAM_VALUE", 0.3)
            other.close()
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()

    names = [name_of(m) for m in listed]
    count = listed[0].param_count
    assert count == len(PARAMS) == len(listed)                   # one PARAM_VALUE each
    assert sorted(m.param_index for m in listed) == list(range(count))
    assert all(m.param_count == count for m in listed)
    assert len(set(names)) == count and all(n.startswith("SIM_") for n in names)
    assert REQUIRED <= set(names)
    assert all(m.param_type == mavlink.MAV_PARAM_TYPE_REAL32 for m in listed)
    values = {name_of(m): m.param_value for m in listed}
    assert values["SIM_WIND_SPD"] == 0.0 and values["SIM_BAT_CAP"] == 5.0   # vehicle file
    assert values["SIM_RX_BAD"] == 0.0 and values["SIM_RESEND"] == 0.0
    assert time_now == np.float32(0.2)                           # the plant's own clock
    assert by_index.param_index == 3 and name_of(by_index) == names[[m.param_index
                                                                     for m in listed].index(3)]
    assert ok.param_value == 7.5
    assert too_big.param_value == 7.5                            # refused: unchanged
    assert negative.param_value == 5.0
    assert not_a_number.param_value == 0.0
    assert read_only.param_value == 0.0
    assert len(warnings) >= 4                                    # each refusal says why
    assert unknown is None and foreign is None
    assert plant.proc.returncode == 0


def test_motor_failure_spins_rotor_1_down_and_gps_failure_drops_the_fix(tmp_path, u_hover,
                                                                       hover_trim):
    # On the ground at 90 % of the hover voltages: the rotors run near hover speed, the
    # vehicle stays put (thrust 0.85 m g), so only the failed rotor changes.
    t_fail, t_fix, T = 1.0, 2.0, 2.6
    with SitlPlant(tmp_path, plant_args=("--duration", T)) as plant:
        r = Responder(plant.port, voltage_policy([0.9 * u for u in u_hover]), record=True,
                      system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        try:
            r.run(t_fail)
            motor_off = sim.command_long(mavlink.MAV_CMD_INJECT_FAILURE,
                                         mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                         mavlink.FAILURE_TYPE_OFF, 1)
            gps_off = sim.command_int(mavlink.MAV_CMD_INJECT_FAILURE,      # COMMAND_INT too
                                      mavlink.FAILURE_UNIT_SENSOR_GPS,
                                      mavlink.FAILURE_TYPE_OFF, 0)
            # the place command is defined for COMMAND_LONG only (x, y are integers here)
            place_int = sim.command_int(mavlink.MAV_CMD_USER_1, 0, 0, 0, 0, 10, 10, -5)
            eff = sim.param_get("SIM_MOT1_EFF")
            unknown = sim.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
            bad_motor = sim.command_long(mavlink.MAV_CMD_INJECT_FAILURE,
                                         mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                         mavlink.FAILURE_TYPE_OFF, 9)
            bad_type = sim.command_long(mavlink.MAV_CMD_INJECT_FAILURE,
                                        mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                        mavlink.FAILURE_TYPE_SLOW, 2)
            r.run(t_fix)
            motor_ok = sim.command_long(mavlink.MAV_CMD_INJECT_FAILURE,
                                        mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                        mavlink.FAILURE_TYPE_OK, 1)
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
        log = plant.truth()

    for ack in (motor_off, gps_off, motor_ok):
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert (ack.target_system, ack.target_component) == (
            255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    assert ack.get_srcComponent() == PLANT_COMPONENT
    assert unknown.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert place_int.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert bad_motor.result == mavlink.MAV_RESULT_DENIED
    assert bad_type.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert eff == 0.0

    t = np.array(r.frames) * 1e-6
    rpm = np.array([[m.frequency for m in r.frame_msgs[f] if m.get_type() == "RAW_RPM"]
                    for f in r.frames])
    at_fail = rpm[np.searchsorted(t, t_fail)]
    before_fix = rpm[np.searchsorted(t, t_fix)]
    # Motor off, no regeneration: only the rotor's drag torque Q ~ Omega^2 and the motor's
    # friction slow it, Omega(t) = Omega0 / (1 + Omega0 k t), k = Q_h/(I_w Omega_h^2): a
    # third of its speed after 1 s.  The others hold theirs (1 % sensor noise).
    rpm_hover = hover_trim["omega_rad_s"][0] * 30 / np.pi
    assert 0.85 * rpm_hover < at_fail[0] < rpm_hover             # near hover speed before
    assert before_fix[0] < 0.5 * at_fail[0]
    assert np.allclose(before_fix[1:], at_fail[1:], rtol=0.04)
    omega1 = log["omega1_rad_s"]
    tl = log["t_s"]
    falling = (tl > t_fail + 0.01) & (tl <= t_fix)
    assert np.all(np.diff(omega1[falling]) < 0)                  # monotonic spin-down
    # no current into motor 1 (its terminals show only the back EMF); motor 2 still driven
    assert np.all(log["i1_A"][falling] == 0.0) and np.all(log["i2_A"][falling] > 3.0)
    # restored: back near its speed within 0.6 s (0.12 s motor-rotor time constant)
    assert rpm[-1][0] > 0.9 * at_fail[0]

    fix = {f: m.fix_type for f in r.frames for m in r.frame_msgs[f] if m.get_type() == "HIL_GPS"}
    assert all(v == 3 for f, v in fix.items() if f <= t_fail * 1e6)
    after = [v for f, v in fix.items() if f > t_fail * 1e6]
    assert len(after) >= 15 and all(v == 0 for v in after)       # HIL_GPS goes on, no fix
    # the truth log says so, and holds no NaN for the missing fix (it keeps the last one)
    assert np.all(log["gps_fix_type"][tl <= t_fail] == 3)
    assert np.all(log["gps_fix_type"][tl > t_fail + 0.11] == 0)
    assert np.all(np.isfinite(log.view((np.float64, len(log.dtype.names)))))
    assert np.all(log["gps_lat_deg"][tl > t_fail] == log["gps_lat_deg"][tl <= t_fail][-1])


def test_place_command_and_truth_geodesy_agree_with_the_gps(tmp_path, u_hover):
    """MAV_CMD_USER_1 places the vehicle 1 km north, 0.5 km west, 10 m up; HIL_GPS (noise
    off) and the HIL_STATE_QUATERNION truth must then give the same latitude/longitude,
    both from the flat-Earth mapping around the --home given."""
    home = (47.3977, 8.5456, 488.0)
    with SitlPlant(tmp_path, plant_args=("--duration", 0.8, "--home", *home)) as plant:
        r = Responder(plant.port, voltage_policy(u_hover), record=True,
                      system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        try:
            r.run(0.0)
            assert sim.param_set("SIM_GPS_NOISE", 0.0).param_value == 0.0
            r.run(0.2)
            placed = sim.command_long(mavlink.MAV_CMD_USER_1, 1000.0, -500.0, -10.0,
                                      0.0, 0.0, 0.0, 1.0)
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
        log = plant.truth()
    assert placed.result == mavlink.MAV_RESULT_ACCEPTED
    after = log["t_s"] > 0.2 + 1e-9
    assert np.allclose(log["p_n_m"][after], 1000.0, atol=1e-3)
    assert np.allclose(log["p_e_m"][after], -500.0, atol=1e-3)
    assert np.all(log["omega1_rad_s"][after] > 300.0)             # airborne, rotors at trim
    # Independently: 1 km north on a 6371 km sphere, 0.5 km west at latitude 47.4 deg.
    lat = home[0] + np.degrees(1000.0 / 6371000.0)
    lon = home[1] + np.degrees(-500.0 / (6371000.0 * np.cos(np.radians(home[0]))))
    late = [t for t in r.frames if t >= 400_000]                  # past the GPS latency
    gps = [m for t in late for m in r.frame_msgs[t] if m.get_type() == "HIL_GPS"]
    state = [m for t in late for m in r.frame_msgs[t]
             if m.get_type() == "HIL_STATE_QUATERNION"]
    assert len(gps) >= 3 and len(state) >= 15
    for m in gps + state:                                         # 1e-7 deg = 1.1 cm
        assert abs(m.lat - lat * 1e7) <= 1.5 and abs(m.lon - lon * 1e7) <= 1.5
        # mm; at 498 m the air is 4.7 % thinner than the trim's, the vehicle sinks at
        # ~0.26 m/s^2 (k_rho = 0.56): under 0.1 m by the end
        assert abs(m.alt - (home[2] + 10.0) * 1e3) < 100


def test_instance_offsets_port_and_system_id(tmp_path):
    # SitlPlant's command line for instance N, python -m sitl --port 4560 --instance N
    # --control-port 4600+N, binds 4560 + N and is system 1 + N: addressed here by the
    # numbers, not by the object's properties
    with SitlPlant(tmp_path, plant_args=("--duration", 0.04)) as plant:
        n = plant.instance
        assert n != 0                        # a leased instance: never 0, so it offsets
        r = Responder(4560 + n, system_id=1 + n, record=True)
        sim = SimClient(4600 + n, target_system=1 + n)
        try:
            r.run(0.0)
            value = sim.param_get("SIM_TIME")
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
        assert plant.wait(10) == 0, plant.output()
    assert value == 0.0
    assert r.frames == [0, 4000, 8000, 12000, 16000, 20000, 24000, 28000, 32000, 36000]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in r.frame_msgs[0]} == {
        (1 + n, PLANT_COMPONENT)}
