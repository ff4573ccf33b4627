"""The face <-> vehicle contracts: the real Commander and Autopilot, and every test double,
satisfy the Protocols of autopilot.vehicle_api structurally.

``isinstance`` on a runtime-checkable Protocol checks only that the names exist; here
every member is checked: a method must be callable with every call the Protocol allows
(same positional order and names, a default wherever the Protocol has one, no extra
required parameter), a value must not be a method, and a value's type must match its
annotation (a Protocol-typed value is checked the same way, recursively).
"""

from __future__ import annotations

import ast
import collections.abc
import importlib.util
import inspect
import types
import typing
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from autopilot import vehicle_api as api
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.commander import Commander
from autopilot.gcs.params import ParamRegistry
from autopilot.gcs.telemetry import MessageSource, VehicleView
from autopilot.schedule import design_schedule

from .test_services import FakeCommander, FakeView

TESTS = Path(__file__).resolve().parents[1]
P = inspect.Parameter
POSITIONAL = (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD)


# --- the structural check ------------------------------------------------------------------
def protocol_members(proto) -> dict[str, str]:
    """name -> "method" | "property" | "value" for every member ``proto`` declares (with its
    Protocol bases)."""
    out = {}
    for base in reversed(proto.__mro__):
        if base is typing.Protocol or base is typing.Generic or base is object or \
                not getattr(base, "_is_protocol", False):
            continue
        for name in base.__dict__.get("__annotations__", {}):
            out[name] = "value"
        for name, v in base.__dict__.items():
            if name.startswith("_"):
                continue
            if isinstance(v, property):
                out[name] = "property"
            elif inspect.isfunction(v):
                out[name] = "method"
    return out


def signature_problems(want: inspect.Signature, got: inspect.Signature) -> list[str]:
    """Why a callable of signature ``got`` cannot take every call ``want`` allows (both
    without ``self``)."""
    problems = []
    wp = list(want.parameters.values())
    gp = list(got.parameters.values())
    g_pos = [p for p in gp if p.kind in POSITIONAL]
    g_varargs = any(p.kind is P.VAR_POSITIONAL for p in gp)
    g_varkw = any(p.kind is P.VAR_KEYWORD for p in gp)
    matched = set()
    for i, w in enumerate(p for p in wp if p.kind in POSITIONAL):
        if i < len(g_pos):
            g = g_pos[i]
            if w.kind is P.POSITIONAL_OR_KEYWORD and g.name != w.name:
                problems.append(f"parameter {i + 1} is {g.name!r}, not {w.name!r}")
            if g.kind is P.POSITIONAL_ONLY and w.kind is P.POSITIONAL_OR_KEYWORD:
                problems.append(f"{w.name!r} cannot be passed by keyword")
            if w.default is not P.empty and g.default is P.empty:
                problems.append(f"{w.name!r} needs a default")
            matched.add(g.name)
        elif not g_varargs:
            problems.append(f"no positional parameter {w.name!r}")
    for w in (p for p in wp if p.kind is P.KEYWORD_ONLY):
        g = got.parameters.get(w.name)
        if g is None or g.kind is P.POSITIONAL_ONLY:
            if not g_varkw:
                problems.append(f"no keyword parameter {w.name!r}")
            continue
        if w.default is not P.empty and g.default is P.empty:
            problems.append(f"{w.name!r} needs a default")
        matched.add(g.name)
    if any(p.kind is P.VAR_POSITIONAL for p in wp) and not g_varargs:
        problems.append("no *args")
    if any(p.kind is P.VAR_KEYWORD for p in wp) and not g_varkw:
        problems.append("no **kwargs")
    for g in gp:
        if g.name not in matched and g.kind not in (P.VAR_POSITIONAL, P.VAR_KEYWORD) \
                and g.default is P.empty:
            problems.append(f"extra required parameter {g.name!r}")
    return problems


def _is_protocol(hint) -> bool:
    return isinstance(hint, type) and getattr(hint, "_is_protocol", False)


def type_problems(value, hint, where: str) -> list[str]:
    if hint is typing.Any:
        return []
    if _is_protocol(hint):
        return structure_problems(value, hint, where)
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        options = [type_problems(value, arg, where) for arg in typing.get_args(hint)]
        return [] if any(not o for o in options) else min(options, key=len)
    if hint is None or hint is type(None):
        return [] if value is None else [f"{where}: {value!r} is not None"]
    cls = origin or hint
    if isinstance(cls, type) and not isinstance(value, cls):
        return [f"{where}: {type(value).__name__} {value!r:.60} is not {cls.__name__}"]
    return []


def structure_problems(obj, proto, where: str | None = None) -> list[str]:
    """Every way ``obj`` fails to satisfy ``proto``; empty when it does."""
    where = where or type(obj).__name__
    hints = typing.get_type_hints(proto)
    problems = []
    for name, kind in protocol_members(proto).items():
        at = f"{where}.{name}"
        if not hasattr(obj, name):
            problems.append(f"{at}: missing")
            continue
        value = getattr(obj, name)
        declared = getattr(proto, name, None)
        if kind == "method":
            if not callable(value) or inspect.isclass(value):
                problems.append(f"{at}: not a method")
                continue
            want = inspect.signature(declared)
            want = want.replace(parameters=list(want.parameters.values())[1:])   # self
            problems += [f"{at}: {p}" for p in signature_problems(want, inspect.signature(value))]
        else:
            if inspect.ismethod(value):
                problems.append(f"{at}: a method where a value is expected")
                continue
            hint = typing.get_type_hints(declared.fget).get("return", typing.Any) \
                if kind == "property" else hints.get(name, typing.Any)
            problems += type_problems(value, hint, at)
    return problems


# --- the checker catches what it must ------------------------------------------------------
class _Renamed:
    def gcs_link(self, seen, lost_it=False, keepalive=False):
        pass


class _Stricter:
    def gcs_link(self, seen, lost, keepalive=False):           # lost without a default
        pass


class _Greedy:
    def gcs_link(self, seen, lost=False, keepalive=False, *, why):   # one more required
        pass


class _Missing:
    pass


def test_the_check_rejects_a_missing_member_a_renamed_or_stricter_parameter():
    assert structure_problems(_Missing(), api.DatalinkReports) == ["_Missing.gcs_link: missing"]
    assert structure_problems(_Renamed(), api.DatalinkReports) == [
        "_Renamed.gcs_link: parameter 2 is 'lost_it', not 'lost'"]
    assert structure_problems(_Stricter(), api.DatalinkReports) == [
        "_Stricter.gcs_link: 'lost' needs a default"]
    assert structure_problems(_Greedy(), api.DatalinkReports) == [
        "_Greedy.gcs_link: extra required parameter 'why'"]
    # isinstance on a runtime-checkable Protocol would have passed all three of these
    rt = typing.runtime_checkable(api.DatalinkReports)
    assert all(isinstance(o, rt) for o in (_Renamed(), _Stricter(), _Greedy()))


def test_the_check_rejects_wrong_values_and_a_method_for_a_value():
    class Status:
        mode = "hold"                                # a string, not a FlightMode
        announcements = deque()
        battery_min_v = 10.5
        fence_enabled = True
        fence_breach = None
        armed = False
        landed_state = 1
        home = None
        failsafe = False
        supported_modes = tuple(api.FlightMode)

        def global_position(self):
            return None

        def prearm_failures(self):
            return []

    assert structure_problems(Status(), api.VehicleStatus) == [
        "Status.mode: str 'hold' is not FlightMode"]
    Status.mode = api.FlightMode.HOLD
    assert structure_problems(Status(), api.VehicleStatus) == []
    Status.armed = lambda self: False                # a method where a property is declared
    assert structure_problems(Status(), api.VehicleStatus) == [
        "Status.armed: a method where a value is expected"]


# --- the real vehicle ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def autopilot():
    ap = Autopilot(AutopilotConfig(estimator="truth"), design_schedule())
    yield ap
    ap.hil.close()


VEHICLE_PROTOCOLS = (api.VehicleStatus, api.VehicleCommands, api.GuidedInputs, api.MissionHost,
                     api.DatalinkReports, api.ParameterUser, api.CommanderApi)


@pytest.mark.parametrize("proto", VEHICLE_PROTOCOLS, ids=lambda p: p.__name__)
def test_the_commander_satisfies(autopilot, proto):
    cm = autopilot.commander
    assert isinstance(cm, Commander)
    assert structure_problems(cm, proto) == []


def test_the_autopilot_satisfies_vehicle_host(autopilot):
    # recursively: its commander (CommanderApi), hil socket, estimate source, failures
    assert structure_problems(autopilot, api.VehicleHost) == []


def test_the_autopilot_satisfies_vehicle_host_once_values_are_known(autopilot):
    """The values that start as None (the estimate, the battery's charge) checked again
    once known, with the types the frame handling gives them."""
    ap = autopilot
    assert ap.state is None and ap.battery_fraction is None      # checked as None above
    ap.truth.p = np.zeros(3)                                     # as ODOMETRY sets it
    try:
        ap.state = ap.current_state(1.0)
        ap.battery_fraction = 0.5
        assert ap.state is not None
        assert structure_problems(ap, api.VehicleHost) == []
    finally:
        ap.truth.p, ap.state, ap.battery_fraction = None, None, None


def test_the_face_side_helpers_satisfy_what_the_vehicle_and_telemetry_read(autopilot):
    assert structure_problems(ParamRegistry(), api.ParameterSource) == []
    view = VehicleView(autopilot, autopilot.commander, None, None, None, None)
    assert structure_problems(view, MessageSource) == []
    from autopilot.gcs.router import HilTap
    tap = HilTap(("127.0.0.1", 4560), None, None, set())
    assert structure_problems(tap, api.HilListener) == []


# --- the test doubles ------------------------------------------------------------------------
def _load(relpath: str, name: str):
    """A class from another test directory (those are not packages)."""
    spec = importlib.util.spec_from_file_location(f"_contract_{Path(relpath).stem}",
                                                  TESTS / relpath)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


# (where, class name) -> (the Protocol it stands in for, an instance)
DOUBLES = {
    ("gcs/test_services.py", "FakeCommander"): (api.DatalinkReports, lambda: FakeCommander()),
    ("gcs/test_services.py", "FakeView"): (MessageSource, lambda: FakeView()),
    ("flight/test_failsafe_precision.py", "Float32Registry"):
        (api.ParameterSource,
         lambda: _load("flight/test_failsafe_precision.py", "Float32Registry")()),
}
# Doubles of the vehicle that are not Python objects the face is given: the check is on the
# wire (the ground tools' clients against it), so no Protocol applies.
WIRE_DOUBLES = {
    ("gcs_tools/gcs_fake_vehicle.py", "FakeVehicle"):
        "a MAVLink vehicle over real UDP for the ground tools' clients",
}


@pytest.mark.parametrize("key", sorted(DOUBLES), ids=lambda k: k[1])
def test_each_test_double_satisfies_the_protocol_it_stands_in_for(key):
    proto, make = DOUBLES[key]
    assert structure_problems(make(), proto) == []


def test_every_fake_in_the_tests_is_checked_here():
    """A new Fake* class in tests/ must be listed above (checked, or said why not)."""
    found = set()
    for path in TESTS.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ClassDef) and node.name.startswith("Fake"):
                found.add((path.relative_to(TESTS).as_posix(), node.name))
    listed = {k for k in DOUBLES if k[1].startswith("Fake")} | set(WIRE_DOUBLES)
    assert found == listed


# --- the HIL listener list -----------------------------------------------------------------
def test_the_face_hears_the_hil_link_through_the_autopilots_listener_list(autopilot):
    """The face's tap is on Autopilot.hil_listeners (Autopilot.handle is not replaced): a
    datagram from a stranger never reaches the autopilot (no control step, counted as
    foreign); the plant's is handled by the autopilot first, then cached by the face."""
    from pymavlink.dialects.v20 import all as mavlink

    from autopilot.gcs import GcsConfig, GcsFace
    ap = autopilot
    handle = Autopilot.handle
    face = GcsFace(ap, GcsConfig(gcs_local_port=0, api_local_port=0, gcs_remote_port=9,
                                 api_remote_port=9, persist_params=False))
    try:
        assert ap.hil_listeners == (face.tap,) and ap.handle.__func__ is handle
        plant = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)

        def datagram(t_us):
            frame = [plant.hil_gps_encode(t_us, 3, 502885000, 186773000, 100, 80, 120, 0, 0, 0,
                                          0, 65535, 12),
                     plant.hil_sensor_encode(t_us, 0, 0, -9.81, 0, 0, 0, 0.2, 0, 0.4, 1013.0,
                                             0, 0.1, 20.0, 0x1FFF)]
            return ap.hil.parse(b"".join(m.pack(plant) for m in frame))

        frames, duplicates = ap.frames, ap.duplicates
        ap.hil_datagram(datagram(4000), ("127.0.0.1", 45678))          # not the plant
        assert (ap.frames, face.tap.foreign, face.hil_cache.gps) == (frames, 1, None)
        ap.hil_datagram(datagram(8000), face.tap.plant_addr)
        assert ap.frames == frames + 1 and ap.duplicates == duplicates
        assert ap.gps_fix_type == 3                                   # the autopilot's own
        assert face.hil_cache.gps is not None and face.hil_cache.sensor_bits & 0x1FFF
    finally:
        face.close()
        ap.remove_hil_listener(face.tap)


def test_the_face_imports_the_contract_not_the_vehicle():
    """autopilot/gcs/ sits above the vehicle it drives: it knows the Autopilot and the
    Commander only through autopilot.vehicle_api, and the vehicle never imports the face."""
    root = TESTS.parent / "autopilot"

    def imports(path):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                yield "." * node.level + (node.module or "")
            elif isinstance(node, ast.Import):
                yield from (a.name for a in node.names)

    face = {(p.name, m) for p in (root / "gcs").glob("*.py") for m in imports(p)
            if m in ("..app", "..commander", "autopilot.app", "autopilot.commander")}
    assert face == set()
    vehicle = {(p.name, m) for p in (root / "app.py", root / "commander.py",
                                     root / "vehicle_api.py") for m in imports(p)
               if m.startswith((".gcs", "autopilot.gcs"))}
    assert vehicle == set()
    assert {m for m in imports(root / "gcs" / "face.py")} >= {"..vehicle_api"}
