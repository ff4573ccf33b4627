"""The MAVLink face's services as state machines on a fake clock (no sockets, no sleeps)."""

from __future__ import annotations

import json
import math
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

from autopilot.gcs.clock import ManualClock
from autopilot.gcs.commands import CommandService, Pending
from autopilot.gcs.heartbeat import LinkMonitor, timesync_reply
from autopilot.gcs.identity import Identity
from autopilot.gcs.missions import ITEM_TIMEOUT_S, MAX_ITEMS, RETRIES, MissionService
from autopilot.gcs.outbox import RecordingOutbox, Source
from autopilot.gcs.params import (INT32, REAL32, ParamRegistry, ParamService, ParamSpec,
                                  decode_value, encode_value)
from autopilot.gcs.router import Router
from autopilot.gcs.signing import SigningVerifier, now_timestamp
from autopilot.gcs.telemetry import TelemetryService, msg_id
from autopilot.vehicle_api import FlightMode, MissionStore, MissionType, Outcome, Result

M = mavlink
GCS = Source(0, ("127.0.0.1", 14550), 255, 190)
OTHER = Source(1, ("127.0.0.1", 14540), 245, 190)


def new_mav(sysid=255, compid=190):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


ENC = new_mav(1, 1)            # the vehicle side's encoder
_PARSER = new_mav(1, 1)


def wire(msg, sender=None):
    """``msg`` as received: packed by ``sender`` and parsed again (has its bytes)."""
    data = msg.pack(sender or new_mav())
    return _PARSER.parse_buffer(data)[0]


def cmd_long(command, *params, confirmation=0, sender=None):
    p = list(params) + [0.0] * (7 - len(params))
    return wire(ENC.command_long_encode(1, 1, command, confirmation, *p), sender)


def acks(out):
    return [(m.command, m.result, m.progress) for m in out.of_type("COMMAND_ACK")]


# --- command protocol ------------------------------------------------------------------------
class TestCommands:
    def setup_method(self):
        self.clock = ManualClock()
        self.out = RecordingOutbox()
        self.svc = CommandService(self.clock, self.out, ENC)
        self.calls = []

        def arm(c):
            self.calls.append(c.integer(1, 0, 1))
            return Outcome(Result.ACCEPTED)
        self.svc.register(M.MAV_CMD_COMPONENT_ARM_DISARM, arm)

    def test_unknown_command_is_unsupported(self):
        self.svc.handle(cmd_long(31999), GCS)
        assert acks(self.out) == [(31999, M.MAV_RESULT_UNSUPPORTED, 0)]

    def test_nan_and_out_of_range_params_are_denied(self):
        for bad in (math.nan, 2.0, 0.5, math.inf):
            self.svc.handle(cmd_long(M.MAV_CMD_COMPONENT_ARM_DISARM, bad), GCS)
        assert [r for _, r, _ in acks(self.out)] == [M.MAV_RESULT_DENIED] * 4
        assert self.calls == []
        assert len(self.out.texts()) == 4          # each refusal says why

    def test_retransmission_with_raised_confirmation_executes_once(self):
        for conf in range(3):
            self.svc.handle(cmd_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=conf), GCS)
            self.clock.advance(0.5)
        assert self.calls == [1]
        assert acks(self.out) == [(400, M.MAV_RESULT_ACCEPTED, 0)] * 3
        assert self.svc.retransmissions == 2

    def test_new_command_after_the_window_or_with_confirmation_zero_executes_again(self):
        self.svc.handle(cmd_long(400, 1), GCS)
        self.svc.handle(cmd_long(400, 1), GCS)                  # confirmation 0: a new one
        self.clock.advance(10.0)
        self.svc.handle(cmd_long(400, 1, confirmation=1), GCS)  # far too late to be a retry
        self.svc.handle(cmd_long(400, 0, confirmation=1), GCS)  # other parameters
        assert self.calls == [1, 1, 1, 0]

    def test_command_int_repeat_is_a_retransmission(self):
        msg = wire(ENC.command_int_encode(1, 1, 0, 400, 0, 0, 1, 0, 0, 0, 0, 0, 0))
        self.svc.handle(msg, GCS)
        self.clock.advance(0.3)
        self.svc.handle(msg, GCS)
        assert self.calls == [1] and len(acks(self.out)) == 2

    def test_long_command_reports_progress_then_its_result(self):
        class Slow(Pending):
            timeout_s = 10.0

            def __init__(self, clock):
                self.t0 = clock()

            def poll(self, now):
                done = (now - self.t0) / 2.0
                return Outcome(Result.ACCEPTED) if done >= 1 else int(done * 100)

        self.svc.register(M.MAV_CMD_PREFLIGHT_CALIBRATION, lambda c: Slow(self.clock))
        self.svc.handle(cmd_long(M.MAV_CMD_PREFLIGHT_CALIBRATION, 1), GCS)
        for _ in range(5):
            self.clock.advance(0.5)
            self.svc.tick()
        # a retransmission while running gets IN_PROGRESS again, not a second run
        self.svc.handle(cmd_long(M.MAV_CMD_PREFLIGHT_CALIBRATION, 1, confirmation=1), GCS)
        got = acks(self.out)
        assert got[0] == (241, M.MAV_RESULT_IN_PROGRESS, 0)
        assert (241, M.MAV_RESULT_IN_PROGRESS, 25) in got and (241, M.MAV_RESULT_IN_PROGRESS, 75) in got
        assert (241, M.MAV_RESULT_ACCEPTED, 0) in got
        assert got[-1] == (241, M.MAV_RESULT_ACCEPTED, 0)

    def test_long_command_times_out_as_failed(self):
        class Never(Pending):
            timeout_s = 1.0

            def poll(self, now):
                return 255
        self.svc.register(241, lambda c: Never())
        self.svc.handle(cmd_long(241), GCS)
        for _ in range(30):
            self.clock.advance(0.1)
            self.svc.tick()
        assert acks(self.out)[-1] == (241, M.MAV_RESULT_FAILED, 0)

    def test_handler_exception_is_failed_not_fatal(self):
        self.svc.register(242, lambda c: 1 / 0)
        self.svc.handle(cmd_long(242), GCS)
        assert acks(self.out) == [(242, M.MAV_RESULT_FAILED, 0)] and self.svc.errors == 1


# --- parameters -------------------------------------------------------------------------------
SPECS = (ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.5, 100.0, "m", "takeoff altitude"),
         ParamSpec("NAV_DLL_ACT", INT32, 2, 0, 5, "", "datalink loss action"),
         ParamSpec("QS_RO", REAL32, 1.0, 0.0, 2.0, "", "read-only", readonly=True))


def param_set(name, value, ptype):
    return wire(ENC.param_set_encode(1, 1, name.encode(), value, ptype))


class TestParams:
    def setup_method(self):
        self.out = RecordingOutbox()
        self.reg = ParamRegistry(SPECS)
        self.svc = ParamService(self.reg, self.out, True, ENC)

    def values(self):
        return {m.param_id: (m.param_value, m.param_type) for m in self.out.of_type("PARAM_VALUE")}

    def test_list_is_complete_typed_and_paced(self):
        specs = tuple(ParamSpec(f"P{i:02d}", REAL32, 0.0, -1, 1, "", "") for i in range(40))
        svc = ParamService(ParamRegistry(specs + SPECS), self.out, True, ENC)
        svc.handle(wire(ENC.param_request_list_encode(1, 1)), GCS)
        assert self.out.of_type("PARAM_VALUE") == []             # nothing inside the handler
        svc.tick()
        assert len(self.out.of_type("PARAM_VALUE")) == ParamService.BATCH
        for _ in range(5):
            svc.tick()
        got = self.out.of_type("PARAM_VALUE")
        assert sorted(m.param_index for m in got) == list(range(43))
        assert {m.param_count for m in got} == {43}
        types = {m.param_id: m.param_type for m in got}
        assert types["NAV_DLL_ACT"] == M.MAV_PARAM_TYPE_INT32
        assert types["MIS_TAKEOFF_ALT"] == M.MAV_PARAM_TYPE_REAL32

    def test_out_of_range_set_is_refused_and_echoed_unchanged(self):
        self.svc.handle(param_set("MIS_TAKEOFF_ALT", 1e6, REAL32), GCS)
        assert self.values()["MIS_TAKEOFF_ALT"][0] == pytest.approx(2.5)
        assert self.reg.get("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        assert any("outside" in t for t in self.out.texts())

    def test_wrong_type_nan_and_read_only_are_refused_with_the_value_in_force(self):
        for msg in (param_set("MIS_TAKEOFF_ALT", 3.0, INT32), param_set("NAV_DLL_ACT", 1.0, REAL32),
                    param_set("MIS_TAKEOFF_ALT", math.nan, REAL32),
                    param_set("QS_RO", 1.5, REAL32)):
            self.svc.handle(msg, GCS)
        assert len(self.out.of_type("PARAM_VALUE")) == 4
        assert self.svc.refused == 4
        assert self.reg.get("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        assert self.reg.get("NAV_DLL_ACT") == 2 and self.reg.get("QS_RO") == 1.0

    def test_int_set_accepted_bytewise_and_c_cast_and_echoed_bytewise(self):
        bytewise = struct.unpack("<f", struct.pack("<i", 3))[0]
        self.svc.handle(param_set("NAV_DLL_ACT", bytewise, INT32), GCS)
        assert self.reg.get("NAV_DLL_ACT") == 3
        self.svc.handle(param_set("NAV_DLL_ACT", 1.0, INT32), GCS)      # C cast (pymavlink)
        assert self.reg.get("NAV_DLL_ACT") == 1
        wire_value = self.out.of_type("PARAM_VALUE")[-1].param_value
        assert struct.unpack("<i", struct.pack("<f", wire_value))[0] == 1
        self.svc.handle(param_set("NAV_DLL_ACT", 2.5, INT32), GCS)       # not an integer
        assert self.reg.get("NAV_DLL_ACT") == 1

    def test_encoding_round_trip(self):
        spec = SPECS[1]
        for bytewise in (True, False):
            for v in (0, 1, 5, -3, 123456):
                assert decode_value(spec, encode_value(spec, v, bytewise), INT32) == v

    def test_read_by_name_and_index_and_unknown_names(self):
        self.svc.handle(wire(ENC.param_request_read_encode(1, 1, b"NAV_DLL_ACT", -1)), GCS)
        self.svc.handle(wire(ENC.param_request_read_encode(1, 1, b"", 0)), GCS)
        self.svc.handle(wire(ENC.param_request_read_encode(1, 1, b"NOPE", -1)), GCS)
        self.svc.handle(wire(ENC.param_request_read_encode(1, 1, b"", 99)), GCS)
        self.svc.handle(param_set("NOPE", 1.0, REAL32), GCS)
        assert [m.param_id for m in self.out.of_type("PARAM_VALUE")] == ["NAV_DLL_ACT",
                                                                         "MIS_TAKEOFF_ALT"]
        assert self.svc.unknown == 3
        with pytest.raises(KeyError):
            self.reg.get("MIS_TAKEOF_ALT")

    def test_values_persist_and_bad_stored_values_are_skipped(self, tmp_path):
        path = tmp_path / "instance0" / "params.json"
        reg = ParamRegistry(SPECS, path)
        assert reg.set("MIS_TAKEOFF_ALT", 7.5) == (True, "")
        assert json.loads(path.read_text()) == {"MIS_TAKEOFF_ALT": 7.5}
        assert ParamRegistry(SPECS, path).get("MIS_TAKEOFF_ALT") == 7.5
        path.write_text(json.dumps({"MIS_TAKEOFF_ALT": 1e9, "NAV_DLL_ACT": 1, "GONE": 3}))
        reg = ParamRegistry(SPECS, path)
        assert reg.get("MIS_TAKEOFF_ALT") == pytest.approx(2.5) and reg.get("NAV_DLL_ACT") == 1

    def test_change_listeners_see_accepted_changes_only(self):
        seen = []
        self.reg.on_change(lambda n, v: seen.append((n, v)))
        self.reg.set("NAV_DLL_ACT", 9)
        self.reg.set("NAV_DLL_ACT", 3)
        assert seen == [("NAV_DLL_ACT", 3)]

    def test_a_storage_read_tells_the_listeners_what_it_changed(self, tmp_path):
        # the flight logic keeps the values it read until a listener call says otherwise
        path = tmp_path / "params.json"
        reg = ParamRegistry(SPECS, path)
        seen = []
        reg.on_change(lambda n, v: seen.append((n, v)))
        path.write_text(json.dumps({"MIS_TAKEOFF_ALT": 7.5}))
        reg.load()
        assert reg.get("MIS_TAKEOFF_ALT") == 7.5 and seen == [("MIS_TAKEOFF_ALT", 7.5)]
        reg.load()                                         # nothing changed: nothing said
        assert seen == [("MIS_TAKEOFF_ALT", 7.5)]

    def test_the_vehicle_registry_has_the_px4_names_tools_read(self):
        reg = ParamRegistry()
        for name in ("MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "MPC_XY_CRUISE", "NAV_ACC_RAD",
                     "COM_DL_LOSS_T", "NAV_DLL_ACT", "COM_RC_LOSS_T", "NAV_RCL_ACT",
                     "BAT_LOW_THR", "BAT_CRIT_THR", "GF_ACTION", "GF_MAX_HOR_DIST",
                     "GF_MAX_VER_DIST", "COM_OF_LOSS_T"):
            assert name in reg
            assert len(name) <= 16
        assert reg.spec("NAV_DLL_ACT").type == INT32


# --- missions -----------------------------------------------------------------------------------
def item(seq, kind=0, lat=50.0, command=M.MAV_CMD_NAV_WAYPOINT, p1=0.0, frame=6, z=10.0):
    return wire(ENC.mission_item_int_encode(1, 1, seq, frame, command, 0, 1, p1, 2.0, 0.0,
                                            math.nan, int(lat * 1e7) + seq, 186000000, z, kind))


class TestMissions:
    def setup_method(self):
        self.clock = ManualClock()
        self.out = RecordingOutbox()
        self.store = MissionStore()
        self.svc = MissionService(self.store, self.clock, self.out, ENC)

    def requests(self):
        return [m.seq for m in self.out.of_type("MISSION_REQUEST_INT")]

    def results(self):
        return [m.type for m in self.out.of_type("MISSION_ACK")]

    def upload(self, n, src=GCS, kind=0):
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, n, kind)), src)
        for seq in range(n):
            self.svc.handle(item(seq, kind, command=M.MAV_CMD_NAV_RALLY_POINT if kind == 2
                                 else M.MAV_CMD_NAV_WAYPOINT), src)

    def test_upload_installs_only_when_complete(self):
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, 3, 0)), GCS)
        self.svc.handle(item(0), GCS)
        self.svc.handle(item(2), GCS)                     # out of sequence: ask for 1 again
        assert self.store.mission == []
        self.svc.handle(item(1), GCS)
        self.svc.handle(item(2), GCS)
        assert self.requests() == [0, 1, 1, 2]
        assert self.results() == [M.MAV_MISSION_ACCEPTED]
        assert [i.seq for i in self.store.mission] == [0, 1, 2]
        assert self.out.of_type("MISSION_CURRENT")          # new mission announced

    def test_timeouts_retry_then_cancel_and_keep_the_previous_mission(self):
        self.upload(2)
        before = list(self.store.mission)
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, 5, 0)), GCS)
        self.svc.handle(item(0), GCS)
        self.out.clear()
        # PX4's rule: a retry every 250 ms, cancelled after 5 s without an item
        assert RETRIES * ITEM_TIMEOUT_S == pytest.approx(5.0)
        for _ in range(2 * RETRIES + 1):              # just short of the give-up
            self.clock.advance(ITEM_TIMEOUT_S / 2)
            self.svc.tick()
        assert self.requests() == [1] * RETRIES and not self.results()
        for _ in range(4):
            self.clock.advance(ITEM_TIMEOUT_S / 2)
            self.svc.tick()
        assert self.requests() == [1] * RETRIES
        assert self.results() == [M.MAV_MISSION_OPERATION_CANCELLED]
        assert self.store.mission == before

    def test_bad_items_end_the_upload_with_the_matching_error(self):
        self.upload(2)
        before = list(self.store.mission)
        cases = [(item(0, p1=math.inf), M.MAV_MISSION_INVALID_PARAM1),
                 (item(0, lat=95.0), M.MAV_MISSION_INVALID_PARAM5_X),
                 (item(0, command=31999), M.MAV_MISSION_UNSUPPORTED),
                 (item(0, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
                  M.MAV_MISSION_UNSUPPORTED_FRAME),
                 (item(0, z=math.nan), M.MAV_MISSION_INVALID_PARAM7)]
        for bad, expected in cases:
            self.out.clear()
            self.svc.handle(wire(ENC.mission_count_encode(1, 1, 3, 0)), GCS)
            self.svc.handle(bad, GCS)
            assert self.results() == [expected]
            assert self.store.mission == before

    def test_oversized_count_no_space_and_another_sender_is_denied_while_busy(self):
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, MAX_ITEMS[MissionType.MISSION] + 1,
                                                      0)), GCS)
        assert self.results() == [M.MAV_MISSION_NO_SPACE]
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, 2, 0)), GCS)
        self.svc.handle(wire(ENC.mission_count_encode(1, 1, 2, 0)), OTHER)
        assert self.results()[-1] == M.MAV_MISSION_DENIED

    def test_lost_final_ack_is_repeated(self):
        self.upload(2)
        self.clock.advance(0.3)
        self.svc.handle(item(1), GCS)
        assert self.results() == [M.MAV_MISSION_ACCEPTED] * 2

    def test_download_from_a_snapshot_and_legacy_request(self):
        self.upload(3)
        self.svc.handle(wire(ENC.mission_request_list_encode(1, 1, 0)), OTHER)
        self.upload(1, src=GCS)                                   # changes under the download
        self.svc.handle(wire(ENC.mission_request_encode(1, 1, 2, 0)), OTHER)
        self.svc.handle(wire(ENC.mission_request_int_encode(1, 1, 5, 0)), OTHER)
        assert [m.count for m in self.out.of_type("MISSION_COUNT")] == [3]
        got = self.out.of_type("MISSION_ITEM_INT")
        assert [(m.seq, m.x) for m in got] == [(2, 500000002)]
        assert self.results()[-1] == M.MAV_MISSION_INVALID_SEQUENCE

    def test_fence_rally_clear_current_and_reached(self):
        self.upload(2, kind=2)
        assert len(self.store.rally) == 2 and self.store.mission == []
        self.upload(4)
        self.svc.handle(wire(ENC.mission_set_current_encode(1, 1, 3)), GCS)
        assert self.store.current == 3 and self.out.of_type("MISSION_CURRENT")[-1].seq == 3
        self.svc.handle(wire(ENC.mission_set_current_encode(1, 1, 9)), GCS)
        assert self.store.current == 3 and "refused" in self.out.texts()[-1]
        self.store.reached(2)
        assert self.out.of_type("MISSION_ITEM_REACHED")[-1].seq == 2
        self.svc.handle(wire(ENC.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL)), GCS)
        assert self.store.mission == [] and self.store.rally == []


# --- telemetry ----------------------------------------------------------------------------------
class FakeView:
    def __init__(self):
        self.ready = True

    def encoder(self, name):
        if name == "HEARTBEAT":
            return lambda: ENC.heartbeat_encode(2, 12, 0, 0, 3)
        if name == "ATTITUDE":
            return lambda: ENC.attitude_encode(0, 0, 0, 0, 0, 0, 0) if self.ready else None
        return lambda: None


class TestTelemetry:
    def setup_method(self):
        self.clock = ManualClock()
        self.out = RecordingOutbox()
        self.view = FakeView()
        self.svc = TelemetryService(self.clock, self.out, self.view, {0: "gcs", 1: "api"})

    def run_for(self, seconds, link=0, kind="ATTITUDE"):
        self.out.clear()
        t_end = self.clock() + seconds
        while self.clock() < t_end:
            self.svc.tick()
            self.clock.advance(0.001)
        return len([1 for how, to, m in self.out.sent if to == link and m.get_type() == kind])

    def test_default_rates_per_link(self):
        assert self.run_for(10.0, 0) == pytest.approx(100, abs=1)
        assert self.run_for(10.0, 1) == pytest.approx(200, abs=1)
        assert self.run_for(10.0, 0, "HEARTBEAT") == pytest.approx(10, abs=1)

    def test_set_message_interval_changes_one_link_only(self):
        att = msg_id("ATTITUDE")
        assert self.svc.set_interval(0, att, 20000) == (True, "")       # 50 Hz
        assert self.run_for(10.0, 0) == pytest.approx(500, abs=1)
        assert self.run_for(10.0, 1) == pytest.approx(200, abs=1)
        assert self.svc.set_interval(0, att, -1)[0] and self.run_for(2.0, 0) == 0
        assert self.svc.set_interval(0, att, 0)[0]
        assert self.run_for(10.0, 0) == pytest.approx(100, abs=1)

    def test_heartbeat_rate_is_fixed_and_unknown_messages_unsupported(self):
        assert self.svc.set_interval(0, 0, 100000) == (False, "denied")
        assert self.svc.set_interval(0, 99999, 100000) == (False, "unsupported")

    def test_missing_data_is_skipped_not_zeroed(self):
        self.view.ready = False
        assert self.run_for(2.0, 0) == 0

    def test_a_stall_does_not_burst(self):
        self.run_for(1.0)
        self.clock.advance(30.0)
        assert self.run_for(0.05, 0) <= 1


# --- link monitor, timesync -----------------------------------------------------------------------
class FakeCommander:
    def __init__(self):
        self.calls = []

    def gcs_link(self, seen, lost=False, keepalive=False):
        self.calls.append((seen, lost))


def test_datalink_loss_on_the_wall_clock_and_regain():
    clock = ManualClock()
    params = ParamRegistry(SPECS + (ParamSpec("COM_DL_LOSS_T", REAL32, 10.0, 1, 300, "s", ""),
                                    ParamSpec("COM_RC_LOSS_T", REAL32, 0.5, 0.1, 35, "s", ""),
                                    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.1, 60, "s", "")))
    cm = FakeCommander()
    mon = LinkMonitor(clock, params, cm)
    hb = wire(ENC.heartbeat_encode(M.MAV_TYPE_GCS, 8, 0, 0, 0))
    not_gcs = wire(ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, 12, 0, 0, 0))
    mon.tick()
    assert not mon.gcs_connected() and cm.calls == []
    mon.on_heartbeat(not_gcs, GCS)
    assert not mon.gcs_connected()
    for _ in range(5):
        mon.on_heartbeat(hb, GCS)
        clock.advance(1.0)
        mon.tick()
    assert mon.gcs_connected() and (True, False) in cm.calls
    clock.advance(8.5)                     # 9.5 s after the last heartbeat
    mon.tick()
    assert mon.gcs_connected()
    clock.advance(1.0)
    mon.tick()
    assert mon.lost("datalink") and cm.calls[-1] == (False, True)
    mon.on_heartbeat(hb, GCS)
    assert mon.gcs_connected() and cm.calls[-1] == (True, False)


def test_timesync_answers_requests_only():
    req = wire(ENC.timesync_encode(0, 123456))
    reply = timesync_reply(ENC, req, 42_000_000)
    assert (reply.tc1, reply.ts1) == (42_000_000, 123456)
    assert timesync_reply(ENC, wire(ENC.timesync_encode(5, 6)), 1) is None


# --- signing --------------------------------------------------------------------------------------
KEY = bytes(range(32))


def signed_sender(key=KEY, link_id=0, timestamp=None, sysid=255):
    mav = new_mav(sysid)
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = timestamp if timestamp is not None else now_timestamp()
    return mav


def test_signing_rejects_unsigned_bad_and_replayed_frames_but_not_radio_status():
    ver = SigningVerifier(KEY)
    assert ver.check(cmd_long(400, 1)) == "unsigned"
    assert ver.check(wire(ENC.radio_status_encode(1, 2, 3, 4, 5, 6, 7))) is None
    gcs = signed_sender()
    good = cmd_long(400, 1, sender=gcs)
    assert ver.check(good) is None
    assert ver.check(good) == "replay"                          # the same frame again
    assert ver.check(cmd_long(400, 1, sender=signed_sender(bytes(32)))) == "bad_signature"
    old = signed_sender(timestamp=now_timestamp() - 10_000_000, sysid=77)
    assert ver.check(cmd_long(400, 1, sender=old)) == "stale"    # new stream, > 1 min old


def test_forged_far_future_frame_does_not_lock_out_the_real_ground_station():
    ver = SigningVerifier(KEY)
    gcs = signed_sender()
    assert ver.check(cmd_long(400, 1, sender=gcs)) is None
    forger = signed_sender(key=b"\x55" * 32, timestamp=now_timestamp() + 10 ** 12)
    assert ver.check(cmd_long(400, 1, sender=forger)) == "bad_signature"
    for _ in range(3):
        assert ver.check(cmd_long(400, 1, sender=gcs)) is None
    # pymavlink's own check would have been locked out by the same forged frame:
    naive = new_mav(1, 1)
    naive.signing.secret_key = KEY
    gcs2 = signed_sender()
    naive.parse_buffer(ENC.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs2))
    forged = ENC.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        signed_sender(key=b"\x55" * 32, timestamp=now_timestamp() + 10 ** 12))
    naive.parse_buffer(forged)
    later = naive.parse_buffer(ENC.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                               .pack(gcs2)) or []
    assert [m.get_type() for m in later] in ([], ["BAD_DATA"])


# --- identity, router -------------------------------------------------------------------------------
def test_px4_identity_names_every_mode_for_pymavlink():
    ident = Identity("px4")
    names = {FlightMode.ALTITUDE: "ALTCTL", FlightMode.POSITION: "POSCTL",
             FlightMode.MISSION: "MISSION", FlightMode.HOLD: "LOITER", FlightMode.RETURN: "RTL",
             FlightMode.LAND: "LAND", FlightMode.TAKEOFF: "TAKEOFF",
             FlightMode.OFFBOARD: "OFFBOARD"}
    for mode, name in names.items():
        hb = ENC.heartbeat_encode(2, ident.autopilot, ident.base_mode(mode, True),
                                  ident.custom_mode(mode), 4)
        assert mavutil.mode_string_v10(hb) == name
        assert ident.mode_from_custom(ident.custom_mode(mode)) is mode
        base, main, sub = mavutil.px4_map[name]
        assert ident.mode_from_do_set_mode(base, main, sub) is mode


def test_generic_identity_names_modes_with_pymavlinks_table():
    ident = Identity("generic")
    for mode, name in {FlightMode.HOLD: "LOITER", FlightMode.LAND: "LAND",
                       FlightMode.RETURN: "RTL", FlightMode.MISSION: "AUTO",
                       FlightMode.ALTITUDE: "ALT_HOLD", FlightMode.POSITION: "POSITION"}.items():
        hb = ENC.heartbeat_encode(2, ident.autopilot, ident.base_mode(mode, False),
                                  ident.custom_mode(mode), 3)
        assert mavutil.mode_string_v10(hb) == name
    assert ident.mode_from_custom(12345) is None
    with pytest.raises(ValueError):
        Identity("ardupilot")


def test_routing_rules():
    r = Router(1, 1)
    r.hil_components.add(25)
    r.learn(OTHER, 0.0)
    hb = wire(ENC.heartbeat_encode(6, 8, 0, 0, 0))
    assert r.from_gcs(hb, GCS) == (True, [1], False)                     # broadcast
    ours = wire(ENC.param_request_list_encode(1, 1))
    assert r.from_gcs(ours, GCS) == (True, [], False)
    every = wire(ENC.param_request_list_encode(1, 0))
    assert r.from_gcs(every, GCS) == (True, [], True)                    # and the plant's
    plant = wire(ENC.param_request_list_encode(1, 25))
    assert r.from_gcs(plant, GCS) == (False, [], True)
    nobody = wire(ENC.param_request_list_encode(1, 99))
    assert r.from_gcs(nobody, GCS) == (False, [], False) and r.unroutable == 1
    to_other = wire(ENC.param_request_list_encode(245, 190))
    assert r.from_gcs(to_other, GCS) == (False, [1], False)
    ack = wire(ENC.command_ack_encode(420, 0, 0, 0, 255, 190))
    assert r.from_plant(ack) == (False, [])                               # 255 not heard yet
    r.learn(GCS, 0.0)
    assert r.from_plant(ack) == (False, [0])
    assert r.from_plant(wire(ENC.command_ack_encode(420, 0, 0, 0, 1, 1))) == (True, [])
