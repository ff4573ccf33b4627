"""Parameters: one typed registry, the PARAM protocol on top, persisted per instance.

Every parameter is one :class:`ParamSpec` record (name of at most 16
characters, MAVLink type, default, min, max, unit, description); the same
record validates a PARAM_SET, drives the protocol's PARAM_VALUE and checks
the persisted file at load.  The flight logic's parameters are defined once,
in :data:`autopilot.flight_params.FLIGHT_PARAMS`, under the PX4 names that
QGroundControl and MAVSDK read for the concepts the vehicle has (takeoff
altitude, return altitude, cruise speed, acceptance radius, failsafe
time-outs and actions, battery thresholds, geofence) with their PX4 meaning;
:func:`default_specs` turns them into ParamSpecs and adds the face's own
(``QS_*``; the read-only ``QS_RX_*`` counters are added by the face).

The face hands the registry to the vehicle with ``commander.use_parameters``
(:class:`autopilot.vehicle_api.ParameterUser`); the Commander and the flight
logic then read it through their :class:`autopilot.flight_params.ParamView`.
``get`` of an unknown name raises :class:`KeyError` (a misspelled name is an
error, never a silent default).

Protocol (https://mavlink.io/en/services/parameter.html):

- PARAM_REQUEST_LIST: every parameter as PARAM_VALUE, paced over a few loop
  turns so the control loop is never held up;
- PARAM_REQUEST_READ: by index (``param_index >= 0``) or by name;
- PARAM_SET: validated (name, type, finite, range, read-only); the value in
  force is always broadcast back as PARAM_VALUE, also when the set was
  refused, so the sender sees its change did not happen (plus a STATUSTEXT
  saying why).
- an unknown name (PARAM_SET or PARAM_REQUEST_READ) or index is answered
  with PARAM_ERROR (MAV_PARAM_ERROR_DOES_NOT_EXIST, newer MAVLink common) and
  a STATUSTEXT, as PX4 tells the user of an unknown parameter; a ``SIM_*`` name
  sent to all components is left to the plant, which has it.  Integer values are accepted C-cast or byte-wise (they cannot
  be confused for values below 2^23); PARAM_VALUE uses the identity's
  encoding.

Values persist in ``<state dir>/instance<N>/params.json`` (state dir:
``--state-dir``, else ``$QUADSITL_STATE_DIR``, else
``$XDG_STATE_HOME/quadsitl`` = ``~/.local/state/quadsitl``); only values that
differ from the default are written, atomically (a ``.tmp`` file, flushed to
disk, renamed over the old one), after every accepted change.
A stored value that no longer validates (renamed parameter, new range) is
skipped with a warning naming the file.

Settings are never lost: a file that cannot be read as a JSON object
(truncated, garbage, empty, a list) is moved aside to
``params.json.bad-<UTC time>`` before anything is written, and the problem is
kept in :attr:`ParamRegistry.problems` (the face says it to the ground station
and ``quadsitl up`` prints it).  A file that cannot be read at all (permissions)
is never written over: saving stays off for the run.  A ``.tmp`` left by a
process killed in the middle of a save is removed at load (the file itself is
whole: the rename is atomic).
"""

from __future__ import annotations

import json
import logging
import math
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
_TYPE_NAMES = {REAL32: "REAL32", INT32: "INT32"}
_INT32_MIN, _INT32_MAX = -(2 ** 31), 2 ** 31 - 1


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: int               # MAV_PARAM_TYPE_REAL32 or MAV_PARAM_TYPE_INT32
    default: float
    min: float
    max: float
    unit: str
    description: str
    readonly: bool = False
    values: tuple = ()      # enumerations of an INT32: ((value, label), ...)

    def __post_init__(self):
        if not (0 < len(self.name) <= 16 and self.name.isascii()):
            raise ValueError(f"parameter name {self.name!r}: 1 to 16 ASCII characters")
        if self.type not in _TYPE_NAMES:
            raise ValueError(f"{self.name}: type must be REAL32 or INT32")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")

    def check(self, value) -> tuple[bool, str]:
        """(ok, reason) for a candidate value (already decoded from the wire)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False, f"{self.name}: {value!r} is not a number"
        if not math.isfinite(value):
            return False, f"{self.name}: {value!r} is not finite"
        if self.type == INT32 and value != int(value):
            return False, f"{self.name}: {value!r} is not an integer"
        if not (self.min <= value <= self.max):
            return False, f"{self.name}: {value:g} outside [{self.min:g}, {self.max:g}]"
        if self.values and int(value) not in {v for v, _ in self.values}:
            allowed = ", ".join(f"{v} {label}" for v, label in self.values)
            return False, f"{self.name}: {int(value)} is not one of {allowed}"
        return True, ""

    def typed(self, value):
        return int(value) if self.type == INT32 else float(struct.unpack("<f", struct.pack(
            "<f", value))[0])


def _flight_specs() -> tuple[ParamSpec, ...]:
    """The flight logic's parameters (autopilot.flight_params: names, PX4 meanings, ranges)."""
    from ..flight_params import FLIGHT_PARAMS
    return tuple(ParamSpec(p.name, INT32 if p.integer else REAL32, p.default, p.lo, p.hi,
                           p.unit, p.doc) for p in FLIGHT_PARAMS)


# Parameters of the MAVLink face itself (the flight logic's come from flight_params).
FACE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("QS_ARM_VBAT_MIN", REAL32, 10.5, 0.0, 30.0, "V",
              "pre-arm check: least battery bus voltage to arm (Commander.battery_min_v)"),
    # PX4's name and meaning; PX4 ships it 0, a simulator is where failures are injected
    ParamSpec("SYS_FAILURE_EN", INT32, 1, 0, 1, "",
              "failure injection: 1 MAV_CMD_INJECT_FAILURE is carried out (this simulator's "
              "default), 0 it is DENIED", values=((0, "Disabled"), (1, "Enabled"))),
)


def default_specs() -> tuple[ParamSpec, ...]:
    """Every parameter of the autopilot component: the flight logic's and the face's."""
    return _flight_specs() + FACE_SPECS


def state_root(override: str | os.PathLike | None = None) -> Path:
    """Where per-instance state lives (see the module docstring)."""
    if override:
        return Path(override)
    env = os.environ.get("QUADSITL_STATE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_STATE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".local" / "state") / "quadsitl"


def params_path(instance: int, override=None) -> Path:
    return state_root(override) / f"instance{instance}" / "params.json"


class ParamRegistry:
    """Typed parameter values by name, validated, persisted, observable."""

    def __init__(self, specs=None, path: Path | None = None,
                 dynamic: dict[str, tuple[ParamSpec, Callable[[], float]]] | None = None):
        self._specs: dict[str, ParamSpec] = {}
        self._sources: dict[str, Callable[[], float]] = {}
        for spec in (default_specs() if specs is None else specs):
            self._add(spec)
        for spec, source in (dynamic or {}).values():
            self._add(spec)
            self._sources[spec.name] = source
        self._names = sorted(self._specs)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._values = {n: s.typed(s.default) for n, s in self._specs.items()
                        if n not in self._sources}
        self._listeners: list[Callable[[str, float], None]] = []
        self.path = Path(path) if path else None
        self.problems: list[str] = []       # what went wrong with the file, for the user
        self._save_blocked = False          # the file exists but could not be read
        if self.path is not None:
            self._remove_stale_tmp()
            self._load()

    def _add(self, spec: ParamSpec) -> None:
        if spec.name in self._specs:
            raise ValueError(f"parameter {spec.name} defined twice")
        self._specs[spec.name] = spec

    # --- reading ---------------------------------------------------------------------------
    def names(self) -> list[str]:
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name) -> bool:
        return name in self._specs

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise KeyError(f"no parameter named {name!r}") from None

    def index(self, name: str) -> int:
        return self._index[self.spec(name).name]

    def get(self, name: str):
        """The value in force (int for INT32, float for REAL32); KeyError if unknown.

        One dict lookup for a stored value: the flight logic reads parameters every frame."""
        try:
            return self._values[name]
        except KeyError:
            pass
        spec = self.spec(name)
        return spec.typed(min(max(self._sources[name](), spec.min), spec.max))

    # --- writing ---------------------------------------------------------------------------
    def set(self, name: str, value) -> tuple[bool, str]:
        """Validate and apply; (ok, reason).  Listeners and the file see accepted changes."""
        if name not in self._specs:
            return False, f"no parameter named {name!r}"
        spec = self._specs[name]
        if spec.readonly or name in self._sources:
            return False, f"{name} is read-only"
        ok, reason = spec.check(value)
        if not ok:
            return False, reason
        new = spec.typed(value)
        if new != self._values[name]:
            self._values[name] = new
            self.save()
            for cb in list(self._listeners):
                cb(name, new)
        return True, ""

    def reset_defaults(self) -> None:
        for name, spec in self._specs.items():
            if not spec.readonly and name not in self._sources:
                self.set(name, spec.default)

    def on_change(self, callback: Callable[[str, float], None]) -> None:
        self._listeners.append(callback)

    # --- persistence -----------------------------------------------------------------------
    def save(self) -> None:
        if self.path is None:
            return
        if self._save_blocked:
            log.warning("not saving parameters: %s could not be read and is left as it is",
                        self.path)
            return
        changed = {n: v for n, v in self._values.items()
                   if v != self._specs[n].typed(self._specs[n].default)
                   and not self._specs[n].readonly}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self._tmp_path()
            with open(tmp, "w") as f:
                f.write(json.dumps(changed, indent=1, sort_keys=True) + "\n")
                f.flush()
                os.fsync(f.fileno())        # the data is on disk before the rename
            os.replace(tmp, self.path)
        except OSError as exc:
            log.warning("cannot save parameters to %s: %s", self.path, exc)

    def load(self) -> None:
        """Re-read the persisted values (MAV_CMD_PREFLIGHT_STORAGE read); listeners see
        each value that changed."""
        before = dict(self._values)
        self._load()
        for name, value in self._values.items():
            if value != before.get(name):
                for cb in list(self._listeners):
                    cb(name, value)

    def _tmp_path(self) -> Path:
        return self.path.with_name(self.path.name + ".tmp")

    def _remove_stale_tmp(self) -> None:
        tmp = self._tmp_path()
        try:
            tmp.unlink()
        except FileNotFoundError:
            return
        except OSError as exc:
            log.warning("cannot remove the stale %s: %s", tmp, exc)
            return
        log.warning("removed %s, left by a save that did not finish (%s is whole)", tmp,
                    self.path.name)

    def _load(self) -> None:
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return
        except OSError as exc:                   # unreadable: leave it, never write over it
            self._save_blocked = True
            self._problem(f"cannot read {self.path} ({exc}); defaults in force, changes "
                          "are not saved")
            return
        try:
            text = raw.decode("utf-8")
            stored = json.loads(text)
            why = None if isinstance(stored, dict) else \
                f"a JSON {type(stored).__name__}, not an object"
        except ValueError as exc:
            why = "empty" if not raw.strip() else f"not JSON ({exc})"
        if why is not None:
            self._move_aside(why)
            return
        for name, value in stored.items():
            spec = self._specs.get(name)
            if spec is None or spec.readonly or name in self._sources:
                log.warning("%s: skipping unknown or read-only parameter %r", self.path, name)
                continue
            ok, reason = spec.check(value)
            if not ok:
                log.warning("%s: skipping %s", self.path, reason)
                continue
            self._values[name] = spec.typed(value)

    def _move_aside(self, why: str) -> None:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        bad = self.path.with_name(f"{self.path.name}.bad-{stamp}")
        k = 1
        while bad.exists():
            bad = self.path.with_name(f"{self.path.name}.bad-{stamp}-{k}")
            k += 1
        try:
            os.replace(self.path, bad)
        except OSError as exc:
            self._save_blocked = True
            self._problem(f"{self.path} is {why} and cannot be moved aside ({exc}); "
                          "defaults in force, changes are not saved")
            return
        self._problem(f"{self.path.name} was {why}: kept as {bad.name}, defaults in force")

    def _problem(self, text: str) -> None:
        log.warning("parameters: %s", text)
        self.problems.append(text)


# --- wire encoding ---------------------------------------------------------------------------
def encode_value(spec: ParamSpec, value, bytewise: bool) -> float:
    """The float that carries ``value`` in PARAM_VALUE.param_value."""
    if spec.type == INT32 and bytewise:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(spec: ParamSpec, wire: float, wire_type: int):
    """The value a PARAM_SET means, or None if its type does not match ``spec``.

    An INT32 may arrive byte-wise (PX4, MAVSDK, QGroundControl) or C-cast
    (pymavlink, MAVProxy); byte-wise small non-negative integers are zero or
    subnormal floats and small negative ones NaN patterns, C-cast ones are
    whole numbers of magnitude >= 1, so the two never collide for values of
    magnitude below 2^23.
    """
    if wire_type != spec.type:
        return None
    if spec.type == REAL32:
        return float(wire)
    bits = struct.unpack("<i", struct.pack("<f", wire))[0]
    if not math.isfinite(wire) or wire == 0.0 or abs(wire) < 1.1754943508222875e-38:
        return bits          # zero, subnormal (small) or NaN-patterned (negative): byte-wise
    if wire == int(wire) and _INT32_MIN <= wire <= _INT32_MAX:
        return int(wire)     # a whole float: C cast
    return bits


def param_name(raw) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


class ParamService:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over an outbox."""

    BATCH = 16          # PARAM_VALUEs per loop turn while a list is streaming

    def __init__(self, registry: ParamRegistry, out, bytewise: bool, mav):
        self.registry = registry
        self.out = out
        self.bytewise = bytewise
        self.mav = mav              # a pymavlink MAVLink object used as encoder only
        self._streams: list[list] = []      # [src, next index]
        self.refused = 0
        self.unknown = 0

    def value_msg(self, name: str):
        reg = self.registry
        spec = reg.spec(name)
        return self.mav.param_value_encode(
            name.encode("ascii"), encode_value(spec, reg.get(name), self.bytewise), spec.type,
            len(reg), reg.index(name))

    def handle(self, msg, src) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            self._streams = [s for s in self._streams if s[0] != src] + [[src, 0]]
        elif kind == "PARAM_REQUEST_READ":
            names = self.registry.names()
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self.out.reply(src, self.value_msg(names[msg.param_index]))
                else:
                    self._unknown(msg, src, "", msg.param_index)
                return
            name = param_name(msg.param_id)
            if name in self.registry:
                self.out.reply(src, self.value_msg(name))
            else:
                self._unknown(msg, src, name, -1)
        elif kind == "PARAM_SET":
            self._set(msg, src)

    def _set(self, msg, src) -> None:
        name = param_name(msg.param_id)
        reg = self.registry
        if name not in reg:
            self._unknown(msg, src, name, -1)
            return
        spec = reg.spec(name)
        value = decode_value(spec, msg.param_value, msg.param_type)
        if value is None:
            ok, reason = False, (f"{name}: type {msg.param_type} given, "
                                 f"{_TYPE_NAMES[spec.type]} expected")
        else:
            ok, reason = reg.set(name, value)
        if not ok:
            self.refused += 1
            log.warning("PARAM_SET refused: %s", reason)
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"Param refused: {reason}")
        # Always answer with the value in force, to everyone (spec: broadcast).
        self.out.broadcast(self.value_msg(name))

    def _unknown(self, msg, src, name: str, index: int) -> None:
        """No such parameter: PARAM_ERROR and a STATUSTEXT to the sender (no PARAM_VALUE:
        there is no value to echo)."""
        self.unknown += 1
        if msg.target_component == 0 and name.startswith("SIM_"):
            return                     # to all components: the plant's, it answers
        self.out.reply(src, self.mav.param_error_encode(
            src.sysid, src.compid, name.encode("ascii", "replace")[:16], index,
            mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST))
        what = name[:16] if index < 0 else f"index {index}"
        self.out.statustext(mavlink.MAV_SEVERITY_WARNING, f"Param {what}: unknown")

    def tick(self) -> None:
        """Stream pending PARAM_REQUEST_LIST answers, BATCH per call."""
        if not self._streams:
            return
        names = self.registry.names()
        budget = self.BATCH
        for stream in list(self._streams):
            src, i = stream
            while i < len(names) and budget > 0:
                self.out.reply(src, self.value_msg(names[i]))
                i += 1
                budget -= 1
            stream[1] = i
            if i >= len(names):
                self._streams.remove(stream)
            if budget <= 0:
                break
