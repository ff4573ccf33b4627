"""pymavlink against ``quadsitl up --lockstep`` over real UDP: parameters, missions, commands,
streams, modes, routing to the plant, the tlog, bad input."""

from __future__ import annotations

import hashlib
import json
import math
import struct
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

from .sim import LossyProxy, Sim, mission_items, same_item

M = mavlink
INSTANCE = 3


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with Sim(tmp_path_factory.mktemp("pymavlink"), INSTANCE) as s:
        yield s


@pytest.fixture()
def gcs(sim):
    g = sim.gcs()
    assert g.recv("HEARTBEAT", 10.0) is not None, sim.logs()
    yield g
    g.close()


def bytewise_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def test_identity_and_autopilot_version(sim, gcs):
    hb = gcs.recv("HEARTBEAT")
    assert (hb.autopilot, hb.type) == (M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_QUADROTOR)
    assert mavutil.mode_string_v10(hb) == "LOITER"            # HOLD on the ground
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ver = gcs.recv("AUTOPILOT_VERSION")
    caps = ver.capabilities
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert caps & bit, bit
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    from importlib.metadata import version
    major, minor, patch = (int(x) for x in version("quadsitl").split(".")[:3])
    assert ver.flight_sw_version >> 8 == (major << 16) | (minor << 8) | patch
    uid = int.from_bytes(hashlib.sha256(f"quadsitl instance {INSTANCE}".encode()).digest()[:8],
                         "little")
    assert ver.uid == uid


def test_parameter_list_complete_and_typed(gcs):
    params = gcs.params()
    count = next(iter(params.values())).param_count
    assert len(params) == count >= 30
    assert sorted(p.param_index for p in params.values()) == list(range(count))
    assert params["NAV_DLL_ACT"].param_type == M.MAV_PARAM_TYPE_INT32
    assert params["MIS_TAKEOFF_ALT"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert 0 <= bytewise_int(params["NAV_DLL_ACT"].param_value) <= 5       # byte-wise (px4)
    assert params["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    for name in ("RTL_RETURN_ALT", "MPC_XY_CRUISE", "NAV_ACC_RAD", "COM_DL_LOSS_T",
                 "COM_RC_LOSS_T", "NAV_RCL_ACT", "BAT_LOW_THR", "BAT_CRIT_THR", "GF_ACTION",
                 "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "COM_OF_LOSS_T"):
        assert name in params


def test_param_set_out_of_range_is_refused_and_echoed_unchanged(sim, gcs):
    gcs.mav.param_set_send(sim.sysid, 1, b"MPC_XY_CRUISE", 50.0, M.MAV_PARAM_TYPE_REAL32)
    got = {}
    gcs.wait(lambda m: got.setdefault(m.get_type(), m) and len(got) == 2, 3.0,
             ["PARAM_VALUE", "STATUSTEXT"])
    assert got["PARAM_VALUE"].param_id == "MPC_XY_CRUISE"
    assert got["PARAM_VALUE"].param_value == pytest.approx(2.0)
    assert "MPC_XY_CRUISE" in got["STATUSTEXT"].text and "outside" in got["STATUSTEXT"].text
    # wrong type: refused, echoed
    gcs.mav.param_set_send(sim.sysid, 1, b"NAV_DLL_ACT", 1.0, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "NAV_DLL_ACT")
    assert echo.param_type == M.MAV_PARAM_TYPE_INT32 and bytewise_int(echo.param_value) == 2
    # a good one is taken, echoed and persisted
    gcs.mav.param_set_send(sim.sysid, 1, b"MPC_XY_CRUISE", 1.5, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "MPC_XY_CRUISE")
    assert echo.param_value == pytest.approx(1.5)
    stored = json.loads((sim.state_dir / f"instance{INSTANCE}" / "params.json").read_text())
    assert stored["MPC_XY_CRUISE"] == pytest.approx(1.5)


def test_twenty_item_mission_up_and_down_identical(sim, gcs):
    items = mission_items(gcs.mav, sim.sysid, 20)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    got = gcs.download()
    assert got is not None and len(got) == 20
    for a, b in zip(items, got):
        assert same_item(a, b), (a, b)


@pytest.mark.slow
def test_twenty_item_mission_through_a_link_dropping_30_percent(sim):
    proxy = LossyProxy(("127.0.0.1", sim.api_local), loss=0.3, seed=7)
    g = sim.gcs(f"udpout:127.0.0.1:{proxy.port}", source_system=254)
    try:
        assert g.recv("HEARTBEAT", 10.0) is not None
        for kind, n in ((0, 20), (2, 5)):
            items = mission_items(g.mav, sim.sysid, n, kind=kind)
            assert g.upload(items, kind, timeout=90) == M.MAV_MISSION_ACCEPTED
            got = g.download(kind, timeout=90)
            assert got is not None and all(same_item(a, b) for a, b in zip(items, got))
        assert min(proxy.dropped) > 10                  # the link really lost datagrams
    finally:
        g.close()
        proxy.close()


def test_failed_upload_keeps_the_previous_mission(sim, gcs):
    items = mission_items(gcs.mav, sim.sysid, 4)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    bad = mission_items(gcs.mav, sim.sysid, 6)
    bad[3].param1 = math.inf
    assert gcs.upload(bad) == M.MAV_MISSION_INVALID_PARAM1
    gcs.mav.mission_count_send(sim.sysid, 1, 60000, 0)
    nack = gcs.recv("MISSION_ACK", 3.0)
    assert nack.type == M.MAV_MISSION_NO_SPACE
    got = gcs.download()
    assert len(got) == 4 and all(same_item(a, b) for a, b in zip(items, got))


def test_unknown_command_unsupported_and_bad_params_denied(sim, gcs):
    assert gcs.command(31999).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, math.inf, 1000).result == \
        M.MAV_RESULT_DENIED
    # another system's or another component's command gets no answer from us
    gcs.mav.command_long_send(sim.sysid + 50, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.mav.command_long_send(sim.sysid, 77, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
    assert gcs.recv("COMMAND_ACK", 1.0, comp=None) is None


def measure(gcs, kind: str, seconds: float) -> float:
    gcs.drain(0.3)
    n, t_end = 0, time.monotonic() + seconds
    while time.monotonic() < t_end:
        if gcs.recv(kind, max(t_end - time.monotonic(), 0.01)) is not None:
            n += 1
    return n / seconds


def test_set_message_interval_changes_the_measured_rate(gcs):
    att = M.MAVLINK_MSG_ID_ATTITUDE
    base = measure(gcs, "ATTITUDE", 2.0)
    assert base == pytest.approx(20.0, rel=0.15)
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000).result == \
        M.MAV_RESULT_ACCEPTED
    assert measure(gcs, "ATTITUDE", 2.0) == pytest.approx(50.0, rel=0.15)
    assert gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att).result == M.MAV_RESULT_ACCEPTED
    assert gcs.recv("MESSAGE_INTERVAL", 2.0).interval_us == 20000
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1).result == M.MAV_RESULT_ACCEPTED
    assert measure(gcs, "ATTITUDE", 1.0) == 0
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0).result == M.MAV_RESULT_ACCEPTED
    assert measure(gcs, "ATTITUDE", 2.0) == pytest.approx(20.0, rel=0.15)
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100000).result == M.MAV_RESULT_DENIED


def test_standard_modes(sim, gcs):
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0).result == \
        M.MAV_RESULT_ACCEPTED
    modes = {}
    while True:
        m = gcs.recv("AVAILABLE_MODES", 1.0)
        if m is None:
            break
        modes[m.mode_index] = m
    assert len(modes) == next(iter(modes.values())).number_modes == 8
    names = {m.mode_name for m in modes.values()}
    assert {"Hold", "Mission", "Return", "Land", "Takeoff", "Position"} <= names
    cur = gcs.recv("CURRENT_MODE", 5.0)
    assert cur.standard_mode == M.MAV_STANDARD_MODE_NON_STANDARD        # HOLD
    assert gcs.command(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_ORBIT).result == \
        M.MAV_RESULT_FAILED


def test_flight_mode_names_through_a_takeoff_and_landing(sim, gcs):
    gcs.mav.param_set_send(sim.sysid, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
    # PX4: NAV_TAKEOFF selects Takeoff and does not arm; arming then takes off
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                       math.nan).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    seen = set()

    def names(m):                  # heartbeats, and CURRENT_MODE (sent at once on a change)
        if m.get_type() == "HEARTBEAT":
            seen.add(mavutil.mode_string_v10(m))
            return bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) and "LOITER" in seen \
                and "TAKEOFF" in seen
        seen.add(mavutil.interpret_px4_mode(0, m.custom_mode))
        return False
    hb = gcs.wait(names, 60.0, ["HEARTBEAT", "CURRENT_MODE"])
    assert hb is not None, seen
    pos = gcs.recv("GLOBAL_POSITION_INT", 3.0)
    assert pos.relative_alt == pytest.approx(3000, abs=300)
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait(lambda h: mavutil.mode_string_v10(h) == "LAND", 10.0, "HEARTBEAT")
    landed = gcs.wait(lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 90.0,
                      "HEARTBEAT")
    assert landed is not None
    ext = gcs.recv("EXTENDED_SYS_STATE", 3.0)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # DO_SET_MODE with PX4's encoding: LAND on the ground is refused, HOLD accepted
    base, main, sub = mavutil.px4_map["LOITER"]
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, base, main, sub).result == M.MAV_RESULT_ACCEPTED
    base, main, sub = mavutil.px4_map["LAND"]
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, base, main, sub).result == M.MAV_RESULT_DENIED


def test_telemetry_streams_and_sys_status_health(gcs):
    kinds = {"SYS_STATUS", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "GPS_RAW_INT",
             "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION",
             "VFR_HUD", "ALTITUDE", "HOME_POSITION", "ESC_TELEMETRY_1_TO_4",
             "ACTUATOR_OUTPUT_STATUS", "SYSTEM_TIME", "MISSION_CURRENT", "CURRENT_MODE"}
    seen, t_end = {}, time.monotonic() + 4.0
    while time.monotonic() < t_end and not kinds <= set(seen):
        m = gcs.recv(None, 0.5)
        if m is not None:
            seen[m.get_type()] = m
    assert kinds <= set(seen), kinds - set(seen)
    st = seen["SYS_STATUS"]
    need = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_GPS
            | M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_AHRS)
    assert st.onboard_control_sensors_present & need == need
    assert st.onboard_control_sensors_health & need == need
    assert seen["GPS_RAW_INT"].fix_type >= 3
    assert seen["BATTERY_STATUS"].voltages[0] == pytest.approx(12600, abs=300)


def test_plant_component_reached_through_the_autopilot(sim, gcs):
    gcs.mav.param_request_read_send(sim.sysid, 25, b"SIM_WIND_SPD", -1)
    p = gcs.recv("PARAM_VALUE", 3.0, lambda v: v.param_id == "SIM_WIND_SPD", comp=25)
    assert p is not None and p.param_value == 0.0
    # MAV_CMD_INJECT_FAILURE to the autopilot is carried out by the plant, ACKed by us
    ack = gcs.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_several_ground_stations_at_once(sim, gcs):
    other = sim.gcs("udpout-gcs", source_system=253)
    try:
        assert other.recv("HEARTBEAT", 5.0) is not None
        assert other.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        assert gcs.recv("HEARTBEAT", 3.0) is not None
    finally:
        other.close()


def test_tlog_is_readable_by_mavlogdump(sim, gcs):
    gcs.command(31999)
    time.sleep(0.3)
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                          "HEARTBEAT,COMMAND_LONG,COMMAND_ACK", str(sim.run_dir / "gcs.tlog")],
                         capture_output=True, text=True, timeout=60)
    if out.returncode != 0 or "No module" in out.stderr:
        out = subprocess.run(["mavlogdump.py", "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK",
                              str(sim.run_dir / "gcs.tlog")], capture_output=True, text=True,
                             timeout=60)
    assert "COMMAND_LONG" in out.stdout and "command : 31999" in out.stdout
    assert "COMMAND_ACK" in out.stdout and "HEARTBEAT" in out.stdout


@pytest.mark.slow
def test_parameters_persist_across_restarts(tmp_path):
    state = tmp_path / "state"
    with Sim(tmp_path / "a", INSTANCE + 1, state_dir=state) as s:
        g = s.gcs()
        assert g.recv("HEARTBEAT", 10.0)
        g.mav.param_set_send(s.sysid, 1, b"RTL_RETURN_ALT", 17.0, M.MAV_PARAM_TYPE_REAL32)
        assert g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "RTL_RETURN_ALT"
                      ).param_value == 17.0
        g.close()
    with Sim(tmp_path / "b", INSTANCE + 1, state_dir=state) as s:
        g = s.gcs()
        assert g.recv("HEARTBEAT", 10.0)
        g.mav.param_request_read_send(s.sysid, 1, b"RTL_RETURN_ALT", -1)
        assert g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "RTL_RETURN_ALT"
                      ).param_value == 17.0
        g.close()


def test_generic_identity(tmp_path):
    with Sim(tmp_path, 9, "--identity", "generic") as s:
        g = s.gcs()
        hb = g.recv("HEARTBEAT", 10.0)
        assert (hb.autopilot, hb.type) == (M.MAV_AUTOPILOT_GENERIC, M.MAV_TYPE_QUADROTOR)
        assert mavutil.mode_string_v10(hb) == "LOITER"
        assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                         ).result == M.MAV_RESULT_ACCEPTED
        caps = g.recv("AUTOPILOT_VERSION", 3.0).capabilities
        assert caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        g.mav.param_request_read_send(s.sysid, 1, b"NAV_DLL_ACT", -1)
        p = g.recv("PARAM_VALUE", 3.0, lambda v: v.param_id == "NAV_DLL_ACT")
        assert p.param_type == M.MAV_PARAM_TYPE_INT32 and p.param_value == 2.0   # C cast
        # pymavlink sets a generic quadrotor's modes by ArduCopter's numbers
        mode = mavutil.mode_mapping_byname(M.MAV_TYPE_QUADROTOR)["RTL"]
        assert g.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
                         ).result == M.MAV_RESULT_DENIED                 # not flying: refused
        g.close()


def test_arming_refusal_is_announced(sim, gcs):
    gcs.mav.param_set_send(sim.sysid, 1, b"QS_ARM_VBAT_MIN", 20.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "QS_ARM_VBAT_MIN")
    try:
        got = {}
        gcs.mav.command_long_send(sim.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                  0, 0, 0)
        gcs.wait(lambda m: got.setdefault(m.get_type(), m) and len(got) == 2, 5.0,
                 ["COMMAND_ACK", "STATUSTEXT"])
        assert got["COMMAND_ACK"].result == M.MAV_RESULT_DENIED
        assert "Arming denied" in got["STATUSTEXT"].text and "battery" in got["STATUSTEXT"].text
        assert got["STATUSTEXT"].severity == M.MAV_SEVERITY_CRITICAL
    finally:
        gcs.mav.param_set_send(sim.sysid, 1, b"QS_ARM_VBAT_MIN", 10.5, M.MAV_PARAM_TYPE_REAL32)
        assert gcs.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "QS_ARM_VBAT_MIN")


def test_mission_flown_reports_current_and_reached_items(sim, gcs):
    home = gcs.recv("HOME_POSITION", 5.0)
    lat, lon = home.latitude, home.longitude
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [gcs.mav.mission_item_int_encode(sim.sysid, 1, 0, rel, M.MAV_CMD_NAV_TAKEOFF, 0, 1,
                                             0, 0, 0, math.nan, lat, lon, 3.0, 0),
             gcs.mav.mission_item_int_encode(sim.sysid, 1, 1, rel, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                             0, 0.5, 0, math.nan, lat + 360, lon, 3.0, 0),
             gcs.mav.mission_item_int_encode(sim.sysid, 1, 2, rel, M.MAV_CMD_NAV_LAND, 0, 1,
                                             0, 0, 0, math.nan, lat + 360, lon, 0.0, 0)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 2).result == M.MAV_RESULT_ACCEPTED
    reached, current, modes = [], set(), set()

    def progress(m):
        kind = m.get_type()
        if kind == "MISSION_ITEM_REACHED" and m.seq not in reached:
            reached.append(m.seq)
        elif kind == "MISSION_CURRENT":
            current.add(m.seq)
        elif kind == "HEARTBEAT":
            modes.add(mavutil.mode_string_v10(m))
            return not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and len(reached) >= 2
        return False
    done = gcs.wait(progress, 120.0, ["MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT"])
    assert done is not None, (reached, current, modes, sim.logs())
    assert reached[:2] == [0, 1] and {1, 2} <= current and "MISSION" in modes
