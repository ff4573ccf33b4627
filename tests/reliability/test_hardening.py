"""Commands, signing and parameters hardened (issue 18, defects 5, 6 and 7): reserved
command parameters must be 0 or NaN, a signed frame far ahead of the vehicle's signing
clock is refused and moves nothing, an unknown parameter name gets an answer.

The services run on a fake outbox (no sockets); the last test sends every registered
command with a bad reserved parameter to a real vehicle over UDP."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import all as mavlink

from autopilot.gcs.clock import ManualClock
from autopilot.gcs.commands import Command, CommandService, reserved_violation
from autopilot.gcs.outbox import RecordingOutbox, Source
from autopilot.gcs.params import REAL32, ParamRegistry, ParamService
from autopilot.gcs.signing import FUTURE_MARGIN, SigningVerifier
from autopilot.vehicle_api import Outcome, Result

from .procs import up

M = mavlink
GCS = Source(0, ("127.0.0.1", 14550), 255, 190)
NAN = math.nan
INSTANCE = 23
KEY = bytes(range(32))


def _mav(sysid=255, compid=190):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


_PARSER = _mav(1, 1)


def wire(msg, sender=None):
    data = msg.pack(sender or _mav())
    return _PARSER.parse_buffer(data)[0]


# --- reserved command parameters -------------------------------------------------------------
def test_reserved_parameters_denied_before_the_command_runs():
    out = RecordingOutbox()
    svc = CommandService(ManualClock(), out, _mav(1, 1))
    ran = []
    svc.register(M.MAV_CMD_COMPONENT_ARM_DISARM,
                 lambda c: ran.append(c.p(1)) or Outcome(Result.ACCEPTED))
    svc.register(M.MAV_CMD_GET_HOME_POSITION,
                 lambda c: ran.append("home") or Outcome(Result.ACCEPTED))
    enc = _mav(1, 1)
    cases = [  # (message, expected result)
        (enc.command_long_encode(1, 1, 400, 0, 1, 0, math.inf, 0, 0, 0, 0), M.MAV_RESULT_DENIED),
        (enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 1e-3), M.MAV_RESULT_DENIED),
        (enc.command_long_encode(1, 1, 410, 0, *[12345.0] * 7), M.MAV_RESULT_DENIED),
        (enc.command_int_encode(1, 1, 0, 410, 0, 0, 0, 0, 0, 0, 12345, 0, 0),
         M.MAV_RESULT_DENIED),
        (enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), M.MAV_RESULT_ACCEPTED),
        (enc.command_long_encode(1, 1, 400, 0, 0, 21196, NAN, NAN, NAN, NAN, NAN),
         M.MAV_RESULT_ACCEPTED),
        (enc.command_int_encode(1, 1, 0, 410, 0, 0, NAN, 0, 0, NAN, 2 ** 31 - 1, 0, NAN),
         M.MAV_RESULT_ACCEPTED),
    ]
    for msg, _ in cases:
        svc.handle(wire(msg), GCS)
    got = [m.result for m in out.of_type("COMMAND_ACK")]
    assert got == [r for _, r in cases]
    assert ran == [1.0, 0.0, "home"]                       # the denied ones never ran
    assert any("param3 = inf is reserved" in t for t in out.texts())


def _cmd(command, *params, is_int=False):
    p = tuple(float(v) for v in params) + (0.0,) * (7 - len(params))
    return Command(command, p, GCS, is_int)


# What QGroundControl (0 in unused parameters) and MAVSDK (NaN) send for their usual
# commands, with the values they put in the used ones.
USUAL = [
    ("QGC arm", _cmd(400, 1, 0)),
    ("QGC force disarm", _cmd(400, 0, 21196)),
    ("MAVSDK arm", _cmd(400, 1, 0, NAN, NAN, NAN, NAN, NAN)),
    ("QGC takeoff", _cmd(22, -1, 0, 0, NAN, NAN, NAN, 505.0)),
    ("MAVSDK takeoff", _cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, 510.0)),
    ("QGC land", _cmd(21, 0, 0, 0, NAN, NAN, NAN, NAN)),
    ("MAVSDK land", _cmd(21, NAN, NAN, NAN, NAN, NAN, NAN, NAN)),
    ("QGC RTL", _cmd(20)),
    ("MAVSDK RTL", _cmd(20, *[NAN] * 7)),
    ("QGC set mode", _cmd(176, 1, 3, 0)),
    ("MAVSDK set mode", _cmd(176, 1, 4, 3, NAN, NAN, NAN, NAN)),
    ("MAVSDK standard mode", _cmd(262, 2, NAN, NAN, NAN, NAN, NAN, NAN)),
    ("QGC pause", _cmd(193, 0)),
    ("QGC mission current", _cmd(224, 3)),
    ("MAVSDK goto", _cmd(192, -1, 1, 0, NAN, 502885000, 186773000, 510, is_int=True)),
    ("QGC change speed", _cmd(178, 1, 5, -1, 0)),
    ("QGC set home", _cmd(179, 1, 0, 0, 0, 0, 0, 0)),
    ("MAVSDK message rate", _cmd(511, 33, 1e5, NAN, NAN, NAN, NAN, 0)),
    ("MAVSDK request message", _cmd(512, 148, NAN, NAN, NAN, NAN, NAN, NAN)),
    ("QGC capabilities", _cmd(520, 1)),
    ("QGC storage", _cmd(245, 1, -1, 0, 0)),
    ("MAVSDK failure", _cmd(420, 5, 1, 0, NAN, NAN, NAN, NAN)),
    ("QGC home", _cmd(410)),
    ("QGC fence", _cmd(207, 1)),
    ("QGC terminate", _cmd(185, 1)),
    ("QGC prearm", _cmd(401)),
]


def test_usual_ground_station_commands_pass_the_check():
    bad = [(name, reserved_violation(c)) for name, c in USUAL if reserved_violation(c)]
    assert bad == []


# --- signing clock ----------------------------------------------------------------------------
def _signed(ts, link_id=7, sysid=250):
    mav = _mav(sysid, 190)
    mav.signing.secret_key = KEY
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = ts
    data = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
    return _mav(1, 1).parse_buffer(data)[0]


def test_far_future_signed_frame_refused_and_clock_unmoved():
    v = SigningVerifier(KEY)
    now = [10 ** 12]
    v.clock = lambda: now[0]
    v.timestamp = now[0]
    day = 24 * 3600 * 100_000                             # signing units are 10 us
    assert v.check(_signed(now[0] + day)) == "future"
    assert v.check(_signed(now[0] + FUTURE_MARGIN + 1, link_id=8)) == "future"
    assert v.timestamp == now[0] and v.streams == {}      # nothing moved
    # a new stream (a restarted ground station) at the wall clock is still taken
    assert v.check(_signed(now[0] + 5, link_id=0, sysid=255)) is None
    # within the margin: taken, and the clock follows it
    assert v.check(_signed(now[0] + FUTURE_MARGIN - 10, link_id=9)) is None
    assert v.timestamp == now[0] + FUTURE_MARGIN - 10
    # ... and a ground station 30 s behind the wall clock still gets in afterwards
    assert v.check(_signed(now[0] - FUTURE_MARGIN + 100, link_id=1, sysid=254)) is None


# --- unknown parameter names ------------------------------------------------------------------
def test_unknown_parameter_names_are_answered():
    out = RecordingOutbox()
    svc = ParamService(ParamRegistry(), out, True, _mav(1, 1))
    enc = _mav()
    svc.handle(wire(enc.param_set_encode(1, 1, b"NO_SUCH", 1.0, REAL32)), GCS)
    svc.handle(wire(enc.param_set_encode(1, 0, b"NO_SUCH2", 1.0, REAL32)), GCS)
    svc.handle(wire(enc.param_request_read_encode(1, 1, b"NO_SUCH3", -1)), GCS)
    svc.handle(wire(enc.param_request_read_encode(1, 1, b"", 9999)), GCS)
    svc.handle(wire(enc.param_set_encode(1, 0, b"SIM_WIND_SPD", 1.0, REAL32)), GCS)
    errors = out.of_type("PARAM_ERROR")
    assert [(e.param_id, e.param_index, e.error) for e in errors] == [
        ("NO_SUCH", -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST),
        ("NO_SUCH2", -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST),
        ("NO_SUCH3", -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST),
        ("", 9999, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)]
    assert all(e.target_system == 255 and e.target_component == 190 for e in errors)
    assert len(out.texts()) == 4 and out.of_type("PARAM_VALUE") == []


# --- end to end --------------------------------------------------------------------------------
def test_every_command_with_a_bad_reserved_parameter_is_denied_over_udp(tmp_path):
    """Every command the vehicle registers, each reserved parameter in turn set to 1,
    -1, 12345, inf or -inf (0 and NaN elsewhere): 100 % DENIED, and the vehicle is
    still disarmed on the ground afterwards (none of them ran)."""
    from autopilot.gcs.commands import _reserved
    # the commands GcsFace._register_commands registers
    commands = [400, 22, 21, 20, 176, 262, 300, 193, 224, 192, 178, 179, 511, 510, 512,
                520, 245, 401, 185, 420, 410, 207]
    cases = [(c, i, v) for c in commands for i in _reserved(c)
             for v in (1.0, -1.0, 12345.0, math.inf, -math.inf)]
    assert len(cases) > 165
    with up(tmp_path, INSTANCE) as sim:
        g = sim.gcs()
        assert g.recv("HEARTBEAT", 10.0) is not None
        results = []
        for c, i, v in cases:
            p = [0.0] * 7
            p[i - 1] = v
            ack = g.command(c, *p, retries=2, timeout=1.5)
            results.append(None if ack is None else ack.result)
        hb = g.recv("HEARTBEAT", 3.0)
        g.close()
    denied = sum(r == M.MAV_RESULT_DENIED for r in results)
    assert denied == len(cases), [(c, r) for c, r in zip(cases, results)
                                  if r != M.MAV_RESULT_DENIED][:10]
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
