"""``quadsitl params get|set|dump|load``: the parameter protocol, QGroundControl files.

Values are typed (MAV_PARAM_TYPE).  PARAM_VALUE carries every value in a float
field; integer parameters are encoded the way the vehicle declares in
AUTOPILOT_VERSION (bytewise, as PX4; or C cast, as ArduPilot; without that
answer: bytewise for a PX4 heartbeat, C cast otherwise).  Every PARAM_SET is
checked against the vehicle's PARAM_VALUE echo: a vehicle that keeps another
value (read-only, out of bounds) is reported by name, never silently accepted.

``load FILE`` reads and checks the whole file first, fetches the vehicle's
list, refuses a file naming a parameter the vehicle does not have (nothing
is set), then sets only the parameters whose values differ.
"""

from __future__ import annotations

import logging
import struct
import sys

from . import paramfile
from .errors import UserError
from .link import decode_text, mavlink, raw_payload
from .paramfile import INT_RANGES, REAL32, TYPE_NAMES, Param, ParamFileError
from .planfile import shortest32
from .vehicle import add_connection_arguments, connect

log = logging.getLogger(__name__)

READ_TIMEOUT_S = 1.0
READ_RETRIES = 3
LIST_QUIET_S = 1.0            # no PARAM_VALUE for this long: ask for the missing ones
LIST_ROUNDS = 5

_INT_FMT = {paramfile.UINT8: "<B", paramfile.INT8: "<b", paramfile.UINT16: "<H",
            paramfile.INT16: "<h", paramfile.UINT32: "<I", paramfile.INT32: "<i"}


def encode_value(value, ptype: int, bytewise: bool) -> float:
    """The float that PARAM_SET / PARAM_VALUE carry for a typed value."""
    if ptype == REAL32:
        return float(value)
    if ptype not in _INT_FMT:
        raise ParamFileError(f"{TYPE_NAMES.get(ptype, ptype)} parameters do not fit the "
                             "4-byte PARAM_SET value")
    if not bytewise:
        return float(int(value))
    raw = struct.pack(_INT_FMT[ptype], int(value))
    return struct.unpack("<f", raw + bytes(4 - len(raw)))[0]


def decode_value(m, bytewise: bool):
    """A PARAM_VALUE's value as its type (int or float), from the raw bytes when we have them."""
    ptype = m.param_type
    payload = raw_payload(m)             # exact bits: a float would quiet a signalling NaN
    raw = payload[:4].ljust(4, b"\0") if payload else struct.pack("<f", m.param_value)
    if ptype == REAL32 or ptype not in _INT_FMT:
        return struct.unpack("<f", raw)[0]
    if bytewise:
        fmt = _INT_FMT[ptype]
        return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]
    return int(round(struct.unpack("<f", raw)[0]))


def same_value(a, b, ptype: int) -> bool:
    if ptype == REAL32:
        return struct.pack("<f", a) == struct.pack("<f", b)
    return int(a) == int(b)


class ParamClient:
    """Parameter protocol client for one component of the target vehicle."""

    def __init__(self, link, target, component: int | None = None, bytewise: bool | None = None):
        self.link = link
        self.target = target
        self.component = target.component if component is None else component
        self.version = ""                 # flight software version, from AUTOPILOT_VERSION
        self.bytewise = self._encoding() if bytewise is None else bytewise

    def _encoding(self) -> bool:
        """Bytewise or C-cast integers, from AUTOPILOT_VERSION (or the autopilot type)."""
        link, t = self.link, self.target
        link.send(mavlink.MAVLink_command_long_message(
            t.system, t.component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0), t.system)
        deadline = link.clock() + 1.0
        while link.clock() < deadline:
            for m in link.recv(0.1):
                t.note(m)
                if m.get_type() == "AUTOPILOT_VERSION" and m.get_srcSystem() == t.system:
                    v = m.flight_sw_version
                    if v:
                        self.version = f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}"
                    caps = m.capabilities
                    if caps & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE:
                        return True
                    if caps & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST:
                        return False
                    return t.is_px4
        return t.is_px4

    def _ours(self, m) -> bool:
        return (m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == self.target.system
                and m.get_srcComponent() == self.component)

    def read(self, name: str):
        """(value, type) of one parameter; None if the vehicle does not answer."""
        msg = mavlink.MAVLink_param_request_read_message(self.target.system, self.component,
                                                         name.encode(), -1)
        for _attempt in range(READ_RETRIES):
            self.link.send(msg, self.target.system)
            deadline = self.link.clock() + READ_TIMEOUT_S
            while self.link.clock() < deadline:
                for m in self.link.recv(0.1):
                    if self._ours(m) and decode_text(m.param_id) == name:
                        return decode_value(m, self.bytewise), m.param_type
        return None

    def fetch_all(self, progress=None) -> dict:
        """name -> (value, type) of every parameter (missing ones re-requested by index)."""
        link, t = self.link, self.target
        got: dict[int, tuple] = {}
        count = None
        link.send(mavlink.MAVLink_param_request_list_message(t.system, self.component),
                  t.system)
        rounds = 0
        quiet_since = link.clock()
        first_wait = link.clock() + READ_TIMEOUT_S * READ_RETRIES
        while count is None or len(got) < count:
            for m in link.recv(0.1):
                if not self._ours(m):
                    continue
                count = m.param_count
                if m.param_index < 0xFFFF:
                    got[m.param_index] = (decode_text(m.param_id),
                                          decode_value(m, self.bytewise), m.param_type)
                quiet_since = link.clock()
                if progress:
                    progress(len(got), count)
            now = link.clock()
            if count is None:
                if now > first_wait:
                    return None
                if now - quiet_since > READ_TIMEOUT_S:
                    link.send(mavlink.MAVLink_param_request_list_message(t.system,
                                                                         self.component),
                              t.system)
                    quiet_since = now
                continue
            if len(got) < count and now - quiet_since > LIST_QUIET_S:
                if rounds >= LIST_ROUNDS:
                    missing = [k for k in range(count) if k not in got]
                    raise TimeoutError(f"{len(missing)} of {count} parameters never arrived "
                                       f"(indices {missing[:8]}...)")
                rounds += 1
                for k in range(count):
                    if k not in got:
                        link.send(mavlink.MAVLink_param_request_read_message(
                            t.system, self.component, b"", k), t.system)
                quiet_since = now
        return {name: (value, ptype) for name, value, ptype in got.values()}

    def set(self, name: str, value, ptype: int):
        """Set and check the echo: (ok, value the vehicle reports) — (False, None) if silent."""
        msg = mavlink.MAVLink_param_set_message(self.target.system, self.component,
                                                name.encode(),
                                                encode_value(value, ptype, self.bytewise), ptype)
        echo = None
        for _attempt in range(READ_RETRIES):
            self.link.send(msg, self.target.system)
            deadline = self.link.clock() + READ_TIMEOUT_S
            while self.link.clock() < deadline:
                for m in self.link.recv(0.1):
                    self.target.note(m)           # a refusal's STATUSTEXT gives the reason
                    if self._ours(m) and decode_text(m.param_id) == name:
                        echo = decode_value(m, self.bytewise)
                        if same_value(echo, value, ptype):
                            return True, echo
                # a first echo with the old value may be a broadcast racing ours: wait on
            if echo is not None:
                return False, echo
        return False, echo


def _show(value, ptype) -> str:
    """For people: integers as such, floats in their shortest float32 form."""
    if ptype in INT_RANGES:
        return str(int(value))
    return str(shortest32(value)) if ptype == REAL32 else repr(float(value))


def _progress_printer(label: str):
    stream = sys.stderr
    if not stream.isatty():
        return None

    def show(done, total):
        stream.write(f"\r{label} {done}/{total} ")
        stream.flush()
        if done >= total:
            stream.write("\r\x1b[K")
    return show


def _cmd_get(args) -> int:
    link, target = connect(args)
    with link:
        client = ParamClient(link, target, args.component)
        for name in args.names:
            got = client.read(name)
            if got is None:
                raise UserError(f"{name}: no answer from component {client.component} "
                                f"after {READ_RETRIES} requests (no such parameter?)")
            value, ptype = got
            print(f"{name}\t{_show(value, ptype)}\t{TYPE_NAMES.get(ptype, ptype)}")
    return 0


def _cmd_set(args) -> int:
    link, target = connect(args)
    with link:
        client = ParamClient(link, target, args.component)
        got = client.read(args.name)
        if got is None:
            raise UserError(f"{args.name}: no such parameter on component {client.component} "
                            "(no answer to PARAM_REQUEST_READ)")
        old, ptype = got
        try:
            value = paramfile.parse_value(args.value, ptype, args.name)
        except ParamFileError as exc:
            raise UserError(str(exc)) from None
        since = len(target.statustexts)
        ok, echo = client.set(args.name, value, ptype)
        if not ok:
            if echo is None:
                raise UserError(f"{args.name}: no PARAM_VALUE echo after {READ_RETRIES} tries")
            # the vehicle says why (e.g. "Param refused: X: 1000 outside [0, 20]")
            why = next((t for _, t in reversed(list(target.statustexts)[since:])
                        if t.startswith("Param refused:")), "")
            why = why[len("Param refused:"):].strip() if why else \
                "read-only or out of range?"
            raise UserError(f"{args.name}: the vehicle kept {_show(echo, ptype)} (asked for "
                            f"{_show(value, ptype)}; {why})")
        print(f"{args.name}: {_show(old, ptype)} -> {_show(echo, ptype)} "
              f"({TYPE_NAMES.get(ptype, ptype)})")
    return 0


def _stack_info(target) -> tuple[str, str]:
    hb = target.heartbeat
    stack = {mavlink.MAV_AUTOPILOT_PX4: "PX4 Pro",
             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}.get(hb.autopilot,
                                                                  f"autopilot {hb.autopilot}")
    vehicle = {mavlink.MAV_TYPE_QUADROTOR: "Multi-Rotor",
               mavlink.MAV_TYPE_HEXAROTOR: "Multi-Rotor"}.get(hb.type, f"type {hb.type}")
    return stack, vehicle


def _cmd_dump(args) -> int:
    link, target = connect(args)
    with link:
        client = ParamClient(link, target, args.component)
        try:
            values = client.fetch_all(_progress_printer("reading parameters"))
        except TimeoutError as exc:
            raise UserError(str(exc)) from None
        if values is None:
            raise UserError(f"component {client.component} of system {target.system} sent no "
                            "parameters")
    params = [Param(target.system, client.component, n, v, t) for n, (v, t) in values.items()]
    stack, vehicle = _stack_info(target)
    text = paramfile.format_params(params, target.system, stack, vehicle, client.version)
    try:
        with open(args.file, "w") as f:
            f.write(text)
    except OSError as exc:
        raise UserError(f"cannot write {args.file}: {exc.strerror}") from None
    print(f"{args.file}: {len(params)} parameters of system {target.system} component "
          f"{client.component}")
    return 0


def _cmd_load(args) -> int:
    try:
        wanted = paramfile.read_params_file(args.file)
    except ParamFileError as exc:
        raise UserError(str(exc)) from None
    link, target = connect(args)
    changed, same, refused = [], 0, []
    with link:
        by_comp: dict[int, list] = {}
        for p in wanted:
            by_comp.setdefault(p.component, []).append(p)
        systems = {p.system for p in wanted}
        if systems and systems != {target.system}:
            log.warning("%s was written for vehicle %s; loading into vehicle %d", args.file,
                        ", ".join(map(str, sorted(systems))), target.system)
        plan = []
        for comp, plist in sorted(by_comp.items()):
            client = ParamClient(link, target, comp)
            try:
                have = client.fetch_all(_progress_printer(f"reading component {comp}"))
            except TimeoutError as exc:
                raise UserError(str(exc)) from None
            if have is None:
                raise UserError(f"component {comp} of system {target.system} sent no "
                                "parameters; nothing set")
            unknown = [p.name for p in plist if p.name not in have]
            if unknown:
                raise UserError(f"{args.file}: the vehicle (component {comp}) has no "
                                f"parameter {', '.join(unknown[:5])}"
                                f"{' ...' if len(unknown) > 5 else ''}; nothing set")
            mistyped = [p.name for p in plist if have[p.name][1] != p.ptype]
            if mistyped:
                raise UserError(f"{args.file}: {', '.join(mistyped[:5])}: the vehicle's type "
                                "differs from the file's; nothing set")
            plan.append((client, plist, have))
        for client, plist, have in plan:
            for p in plist:
                if same_value(have[p.name][0], p.value, p.ptype):
                    same += 1
                    continue
                ok, echo = client.set(p.name, p.value, p.ptype)
                if ok:
                    changed.append(p.name)
                else:
                    refused.append(f"{p.name} (kept {_show(echo, p.ptype)})" if echo is not None
                                   else f"{p.name} (no echo)")
    print(f"{args.file}: {len(changed)} set, {same} already equal"
          + (f", {len(refused)} refused" if refused else ""))
    for name in changed:
        log.debug("set %s", name)
    if refused:
        raise UserError("refused by the vehicle: " + ", ".join(refused))
    return 0


def register(sub) -> None:
    p = sub.add_parser("params", help="get, set, dump or load parameters (QGC .params files)",
                       description="The MAVLink parameter protocol with typed values "
                                   "(MAV_PARAM_TYPE) and QGroundControl-compatible "
                                   "parameter files.")
    psub = p.add_subparsers(dest="action", metavar="ACTION", required=True)

    def common(q):
        add_connection_arguments(q)
        q.add_argument("--component", type=int, default=None, metavar="ID",
                       help="component id (default: the autopilot's; 25 is the plant's "
                            "SIM_* parameters in quadsitl)")

    g = psub.add_parser("get", help="print parameters")
    g.add_argument("names", nargs="+", metavar="NAME")
    common(g)
    g.set_defaults(func=_cmd_get)
    s = psub.add_parser("set", help="set one parameter (its type is read from the vehicle)")
    s.add_argument("name", metavar="NAME")
    s.add_argument("value", metavar="VALUE")
    common(s)
    s.set_defaults(func=_cmd_set)
    d = psub.add_parser("dump", help="write every parameter to a QGroundControl .params file")
    d.add_argument("file", metavar="FILE")
    common(d)
    d.set_defaults(func=_cmd_dump)
    ld = psub.add_parser("load", help="set the parameters of a .params file that differ",
                         description="Check FILE, read the vehicle's parameters, refuse a file "
                                     "naming unknown parameters (nothing is set), then set "
                                     "those that differ and check every echo. The file's "
                                     "component ids are used; its vehicle id is not.")
    ld.add_argument("file", metavar="FILE")
    add_connection_arguments(ld)
    ld.set_defaults(func=_cmd_load)
