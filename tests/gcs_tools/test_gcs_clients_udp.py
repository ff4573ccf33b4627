"""The mission and parameter clients over real UDP against a small fake vehicle.

Unit tests of the clients only; `test_gcs_sitl.py` flies the real thing.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_fake_vehicle import HOME, FakeVehicle, free_udp_port
from gcs_tools import planfile
from gcs_tools.cli import main
from gcs_tools.paramfile import parse_params
from pymavlink.dialects.v20 import all as mavlink

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture
def port():
    return free_udp_port()


def run(*argv) -> int:
    return main(list(argv))


def conn(port):
    return ["--connect", f"udpin:127.0.0.1:{port}", "--wait", "5"]


def test_plan_round_trip_through_the_vehicle(port, tmp_path, capsys):
    src = FIXTURES / "survey_gliwice.plan"
    with FakeVehicle(port) as v:
        assert run("mission", "upload", str(src), *conn(port)) == 0
        assert [len(v.lists[t]) for t in (0, 1, 2)] == [6, 9, 2]
        out = tmp_path / "back.plan"
        assert run("mission", "download", str(out), *conn(port)) == 0
        original, back = planfile.read_plan_file(src), planfile.read_plan_file(out)
        assert back.same_content(original)
        assert back.home == HOME                        # the vehicle's HOME_POSITION
        # what we write is stable: upload what we downloaded, download again, same bytes
        assert run("mission", "upload", str(out), *conn(port)) == 0
        again = tmp_path / "again.plan"
        assert run("mission", "download", str(again), *conn(port)) == 0
        assert again.read_bytes() == out.read_bytes()
    text = capsys.readouterr().out
    assert "mission: 6 item(s) uploaded" in text and "fence: 9 item(s) uploaded" in text


def test_wpl_round_trip_through_the_vehicle(port, tmp_path):
    src = FIXTURES / "square.waypoints"
    with FakeVehicle(port) as v:
        assert run("mission", "upload", str(src), *conn(port)) == 0
        assert len(v.lists[0]) == 4 and v.received["MISSION_COUNT"] == 1    # mission only
        out = tmp_path / "back.waypoints"
        assert run("mission", "download", str(out), *conn(port)) == 0
        back = planfile.read_plan_file(out)
        assert back.same_content(planfile.read_plan_file(src))
        assert run("mission", "upload", str(out), *conn(port)) == 0
        again = tmp_path / "again.txt"
        assert run("mission", "download", str(again), *conn(port)) == 0
        assert again.read_bytes() == out.read_bytes()


def test_malformed_file_sends_nothing(port, tmp_path, capsys):
    doc = json.loads((FIXTURES / "survey_gliwice.plan").read_text())
    doc["mission"]["items"][4]["params"][5] = 200.0               # longitude out of range
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(doc))
    with FakeVehicle(port) as v:
        assert run("mission", "upload", str(bad), *conn(port)) == 2
        assert sum(v.received.values()) == 0                       # not even a heartbeat
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert "mission.items[4].params[5]" in err and "longitude 200" in err


def test_upload_survives_lost_messages(port):
    # the vehicle's first request and first ACK are lost: the client resends
    with FakeVehicle(port, drop={"MISSION_REQUEST_INT": 1, "MISSION_ACK": 1}) as v:
        assert run("mission", "upload", str(FIXTURES / "square.waypoints"), *conn(port)) == 0
        assert len(v.lists[0]) == 4
        assert v.received["MISSION_COUNT"] >= 2


def test_refused_upload_is_one_line(port, tmp_path, capsys):
    with FakeVehicle(port, reject_count=mavlink.MAV_MISSION_NO_SPACE):
        assert run("mission", "upload", str(FIXTURES / "square.waypoints"), *conn(port)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "MAV_MISSION_NO_SPACE" in err


def test_fence_unsupported_vehicle(port, tmp_path, capsys):
    with FakeVehicle(port, fence_supported=False):
        assert run("mission", "upload", str(FIXTURES / "hop.plan"), *conn(port)) == 0
        assert "fence: not supported" in capsys.readouterr().out
        out = tmp_path / "x.plan"
        assert run("mission", "download", str(out), *conn(port)) == 0
        assert len(planfile.read_plan_file(out).mission) == 3


def test_clear(port, capsys):
    with FakeVehicle(port) as v:
        run("mission", "upload", str(FIXTURES / "survey_gliwice.plan"), *conn(port))
        assert run("mission", "clear", *conn(port)) == 0
        assert v.lists == {0: [], 1: [], 2: []}


def test_no_vehicle_is_one_line(port, capsys):
    assert run("mission", "download", "x.plan", "--connect", f"udpin:127.0.0.1:{port}",
               "--wait", "0.3") == 2
    err = capsys.readouterr().err
    assert "no vehicle heard" in err and err.strip().count("\n") == 0


# --- parameters -----------------------------------------------------------------------------
def test_params_dump_load_round_trip(port, tmp_path, capsys):
    with FakeVehicle(port) as v:
        first = tmp_path / "first.params"
        assert run("params", "dump", str(first), *conn(port)) == 0
        text = first.read_text()
        assert "# Vehicle-Id Component-Id Name Value Type" in text
        assert "1\t1\tSYS_AUTOSTART\t4001\t6" in text
        assert "1\t1\tBAT_LOW_THR\t0.150000005960464478\t9" in text
        assert "1\t1\tNAV_DLL_ACT\t-3\t6" in text                   # bytewise negative int32
        # change two on the vehicle, load the file: exactly those two are set back
        assert run("params", "set", "MPC_XY_VEL_MAX", "7.5", *conn(port)) == 0
        assert run("params", "set", "SYS_AUTOSTART", "4010", *conn(port)) == 0
        assert v.params["SYS_AUTOSTART"][0] == 4010
        sets_before = v.received["PARAM_SET"]
        assert run("params", "load", str(first), *conn(port)) == 0
        assert v.received["PARAM_SET"] - sets_before == 2
        second = tmp_path / "second.params"
        assert run("params", "dump", str(second), *conn(port)) == 0
        assert second.read_bytes() == first.read_bytes()
        assert run("params", "get", "SYS_AUTOSTART", "SIM_TINY", *conn(port)) == 0
    out = capsys.readouterr().out
    assert "2 set, 6 already equal" in out
    assert "SYS_AUTOSTART\t4001\tINT32" in out and "SIM_TINY\t1e-07\tREAL32" in out
    assert parse_params(text)[0].name == "BAT_LOW_THR"


def test_params_refused_set_and_bad_values(port, tmp_path, capsys):
    with FakeVehicle(port, read_only=("SYS_HAS_GPS",)):
        assert run("params", "set", "SYS_HAS_GPS", "0", *conn(port)) == 2
        assert "kept 1" in capsys.readouterr().err
        assert run("params", "set", "SYS_HAS_GPS", "300", *conn(port)) == 2
        assert "outside the UINT8 range" in capsys.readouterr().err
        assert run("params", "set", "SYS_AUTOSTART", "4.5", *conn(port)) == 2
        assert "not an integer" in capsys.readouterr().err
        bad = tmp_path / "bad.params"
        bad.write_text("# x\n1\t1\tNO_SUCH_PARAM\t1\t6\n1\t1\tSYS_AUTOSTART\t4002\t6\n")
        assert run("params", "load", str(bad), *conn(port)) == 2
        assert "no parameter NO_SUCH_PARAM; nothing set" in capsys.readouterr().err
        bad.write_text("1\t1\tSYS_AUTOSTART\tfour\t6\n")
        assert run("params", "load", str(bad), *conn(port)) == 2
        assert "line 1: SYS_AUTOSTART: 'four' is not a number" in capsys.readouterr().err


def test_param_list_with_lost_values_is_completed(port, tmp_path):
    with FakeVehicle(port, drop={"PARAM_VALUE": 3}) as v:
        out = tmp_path / "p.params"
        assert run("params", "dump", str(out), *conn(port)) == 0
        assert len(parse_params(out.read_text())) == len(v.params)


def test_fly_with_a_bad_mission_sends_nothing(port, tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t50\t18\t0\t1\n1\t0\t3\t16\t0\t0\n")
    with FakeVehicle(port) as v:
        assert run("fly", str(bad), *conn(port)) == 2
        assert sum(v.received.values()) == 0
    assert "bad.waypoints: line 3: expected 12" in capsys.readouterr().err


def test_fly_heartbeats_before_anything_else(port, capsys):
    """Issue 19: fly's first heartbeat left about 1 s after it had armed, so the vehicle
    saw a command from no ground station.  Now the heartbeat is first, at once."""
    import time
    with FakeVehicle(port) as v:
        t0 = time.monotonic()
        # the fake vehicle never reports a position: fly gives up waiting (exit 2)
        assert run("fly", "--hover", "1", "--connect", f"udpin:127.0.0.1:{port}",
                   "--wait", "1") == 2
        assert v.arrivals, "fly sent nothing"
        t_first, first = v.arrivals[0]
    assert first == "HEARTBEAT", v.arrivals[:3]
    # connect returns at the fake's first heartbeat (sent every 0.2 s): 0.5 s is that
    # period, the 50 ms receive turns and a loaded machine's scheduling, well below 1 s
    assert t_first - t0 < 0.5
