"""QGroundControl parameter files (``.params``), typed by MAV_PARAM_TYPE.

The format QGroundControl writes and reads (also Mission Planner's "QGC" flavour)::

    # Onboard parameters for Vehicle 1
    #
    # Stack: PX4 Pro
    # Vehicle: Multi-Rotor
    # Version: 1.0.0
    # Git Revision: ...
    #
    # Vehicle-Id Component-Id Name Value Type
    1	1	MPC_XY_VEL_MAX	12.000000000000000000	9
    1	1	SYS_AUTOSTART	4001	6

One tab-separated line per parameter; ``#`` starts a comment.  Integers are
written as integers, REAL32 values with 18 decimals as QGroundControl does
(every float32 reads back exactly), or in shortest exact form when 18 decimals
would not be exact (very small numbers).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, UINT64, INT64, REAL32, REAL64 = range(1, 11)
TYPE_NAMES = {UINT8: "UINT8", INT8: "INT8", UINT16: "UINT16", INT16: "INT16", UINT32: "UINT32",
              INT32: "INT32", UINT64: "UINT64", INT64: "INT64", REAL32: "REAL32",
              REAL64: "REAL64"}
INT_RANGES = {UINT8: (0, 2**8 - 1), INT8: (-2**7, 2**7 - 1), UINT16: (0, 2**16 - 1),
              INT16: (-2**15, 2**15 - 1), UINT32: (0, 2**32 - 1), INT32: (-2**31, 2**31 - 1),
              UINT64: (0, 2**64 - 1), INT64: (-2**63, 2**63 - 1)}
HEADER = "# Vehicle-Id Component-Id Name Value Type"


class ParamFileError(ValueError):
    """A parameter file or value that cannot be used; names the file, line and field."""


@dataclass(frozen=True)
class Param:
    system: int
    component: int
    name: str
    value: int | float
    ptype: int


def f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def value_text(value, ptype: int) -> str:
    """How a value is written in the file."""
    if ptype in INT_RANGES:
        return str(int(value))
    v = f32(value) if ptype == REAL32 else float(value)
    if math.isnan(v) or math.isinf(v):
        return repr(v)
    text = f"{v:.18f}"
    same = (lambda a, b: f32(a) == f32(b)) if ptype == REAL32 else (lambda a, b: a == b)
    if same(float(text), v):
        return text
    for digits in range(6, 18):
        text = f"{v:.{digits}g}"
        if same(float(text), v):
            return text
    return repr(v)


def parse_value(text: str, ptype: int, where: str = "value"):
    """A value of MAV_PARAM_TYPE ``ptype`` from text (ParamFileError if it does not fit)."""
    text = text.strip()
    if ptype in INT_RANGES:
        try:
            number = int(text)
        except ValueError:
            try:
                f = float(text)
            except ValueError:
                raise ParamFileError(f"{where}: {text!r} is not a number") from None
            if not f.is_integer():
                raise ParamFileError(f"{where}: {text!r} is not an integer, and the "
                                     f"parameter is {TYPE_NAMES[ptype]}") from None
            number = int(f)
        lo, hi = INT_RANGES[ptype]
        if not lo <= number <= hi:
            raise ParamFileError(f"{where}: {number} outside the {TYPE_NAMES[ptype]} range "
                                 f"[{lo}, {hi}]")
        return number
    if ptype in (REAL32, REAL64):
        try:
            v = float(text)
        except ValueError:
            raise ParamFileError(f"{where}: {text!r} is not a number") from None
        if ptype == REAL32:
            try:
                v = f32(v)
            except OverflowError:
                raise ParamFileError(f"{where}: {text} does not fit a 32-bit float") from None
        return v
    raise ParamFileError(f"{where}: unknown MAV_PARAM_TYPE {ptype}")


def parse_params(text: str, source: str = "<params>") -> list[Param]:
    """Every parameter line of a QGroundControl ``.params`` file."""
    out = []
    seen = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        fields = [f.strip() for f in fields]
        where = f"{source}: line {lineno}"
        if len(fields) != 5:
            raise ParamFileError(f"{where}: expected 5 tab-separated fields (Vehicle-Id "
                                 f"Component-Id Name Value Type), found {len(fields)}")
        sys_text, comp_text, name, value_text_, type_text = fields
        ids = []
        for label, t, hi in (("Vehicle-Id", sys_text, 255), ("Component-Id", comp_text, 255)):
            if not t.isdigit() or not 0 <= int(t) <= hi:
                raise ParamFileError(f"{where}: {label} {t!r} is not a number 0..{hi}")
            ids.append(int(t))
        if not name or len(name) > 16 or not name.isprintable() or " " in name:
            raise ParamFileError(f"{where}: {name!r} is not a parameter name (1..16 "
                                 "printable characters)")
        if not type_text.isdigit() or int(type_text) not in TYPE_NAMES:
            raise ParamFileError(f"{where}: Type {type_text!r} is not a MAV_PARAM_TYPE "
                                 "(1..10)")
        ptype = int(type_text)
        value = parse_value(value_text_, ptype, f"{where}: {name}")
        key = (ids[1], name)
        if key in seen:
            raise ParamFileError(f"{where}: {name} of component {ids[1]} already set on line "
                                 f"{seen[key]}")
        seen[key] = lineno
        out.append(Param(ids[0], ids[1], name, value, ptype))
    return out


def read_params_file(path) -> list[Param]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParamFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamFileError(f"{path}: cannot read it: {exc}") from None
    return parse_params(text, str(path))


def format_params(params: list[Param], system_id: int, stack: str = "", vehicle: str = "",
                  version: str = "", git: str = "") -> str:
    """The file QGroundControl writes: header, then components and names sorted."""
    lines = [f"# Onboard parameters for Vehicle {system_id}", "#",
             f"# Stack: {stack}", f"# Vehicle: {vehicle}", f"# Version: {version}",
             f"# Git Revision: {git}", "#", HEADER]
    for p in sorted(params, key=lambda p: (p.component, p.name)):
        lines.append("\t".join((str(p.system), str(p.component), p.name,
                                value_text(p.value, p.ptype), str(p.ptype))))
    return "\n".join(lines) + "\n"
