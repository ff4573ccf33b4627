"""One record per parameter: unit, bounds and description drive loading and validation.

A configuration section is a frozen dataclass whose fields are declared with
:func:`param` (a scalar or fixed-length vector with unit and range),
:func:`choice` (one of a set of strings) or :func:`section` (a nested
dataclass).  :func:`from_mapping` turns a YAML mapping into such a dataclass
and rejects, naming the key, the value, the allowed range and the file:

- a key that the section does not declare (a misspelled key is never ignored),
- a value of the wrong type or length,
- a missing required value,
- a value outside its range.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import MISSING
from typing import Any, Mapping

from ..errors import ConfigError

_REQUIRED = MISSING


def param(unit: str, lo: float = -math.inf, hi: float = math.inf, doc: str = "",
          default: Any = _REQUIRED, length: int | None = None, integer: bool = False,
          lo_open: bool = False):
    """A numeric parameter (or a vector of ``length`` numbers) with unit and range.

    ``lo_open`` makes the lower bound exclusive (a mass must be > 0).
    """
    meta = {"kind": "param", "unit": unit, "lo": lo, "hi": hi, "doc": doc,
            "length": length, "integer": integer, "lo_open": lo_open}
    if default is _REQUIRED:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def choice(options: tuple[str, ...], doc: str = "", default: Any = _REQUIRED):
    """A string parameter that must be one of ``options``."""
    meta = {"kind": "choice", "options": options, "doc": doc}
    if default is _REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def flag(doc: str = "", default: Any = _REQUIRED):
    """A boolean parameter."""
    meta = {"kind": "flag", "doc": doc}
    if default is _REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(cls: type, doc: str = "", required: bool = False):
    """A nested configuration section; optional sections default to ``cls()``."""
    meta = {"kind": "section", "doc": doc}
    if required:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default_factory=cls, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    lo, hi = meta["lo"], meta["hi"]
    left = "(" if meta["lo_open"] or lo == -math.inf else "["
    right = ")" if hi == math.inf else "]"
    return f"{left}{lo:g}, {hi:g}{right} {meta['unit']}".rstrip()


def _check_number(value: Any, meta: Mapping[str, Any], source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (YAML reads an exponent without a sign as text: write 3.1e+5)"
            except ValueError:
                pass
        raise ConfigError(source, key, f"expected a number in {_range_text(meta)}, "
                                       f"got {value!r} ({type(value).__name__}){hint}")
    if meta["integer"] and float(value) != int(value):
        raise ConfigError(source, key, f"expected an integer, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(source, key, f"value {value!r} is not finite")
    lo, hi = meta["lo"], meta["hi"]
    below = number <= lo if meta["lo_open"] else number < lo
    if below or number > hi:
        raise ConfigError(source, key, f"value {value!r} is outside the allowed range "
                                       f"{_range_text(meta)}")
    return int(value) if meta["integer"] else number


def _convert(value: Any, fld: dataclasses.Field, source: str, key: str) -> Any:
    meta = fld.metadata
    kind = meta.get("kind")
    if kind == "choice":
        if value not in meta["options"]:
            raise ConfigError(source, key, f"value {value!r} is not one of "
                                           f"{', '.join(repr(o) for o in meta['options'])}")
        return value
    if kind == "flag":
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    length = meta["length"]
    if length is None:
        return _check_number(value, meta, source, key)
    if not isinstance(value, (list, tuple)) or (length > 0 and len(value) != length):
        want = f"a list of {length} numbers" if length > 0 else "a list of numbers"
        raise ConfigError(source, key, f"expected {want} in {_range_text(meta)}, got {value!r}")
    return tuple(_check_number(v, meta, source, f"{key}[{i}]") for i, v in enumerate(value))


_TYPE_CACHE: dict[type, dict[str, Any]] = {}


def from_mapping(cls: type, data: Mapping[str, Any], source: str, prefix: str = ""):
    """Build the frozen dataclass ``cls`` from ``data``, validating every key."""
    if cls not in _TYPE_CACHE:
        _TYPE_CACHE[cls] = typing.get_type_hints(cls)
    hints = _TYPE_CACHE[cls]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix or "<top>", f"expected a mapping, got {data!r}")
    kwargs = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        fld = fields.get(key)
        if fld is None:
            known = ", ".join(sorted(fields))
            raise ConfigError(source, path, f"unknown key (this section has: {known})")
        if fld.metadata.get("kind") == "section":
            if not isinstance(value, Mapping):
                raise ConfigError(source, path, f"expected a mapping (section), got {value!r}")
            kwargs[key] = from_mapping(hints[key], value, source, path)
        else:
            kwargs[key] = _convert(value, fld, source, path)
    for name, fld in fields.items():
        if name not in kwargs and fld.default is MISSING and fld.default_factory is MISSING:
            path = f"{prefix}.{name}" if prefix else name
            meta = fld.metadata
            what = _range_text(meta) if meta.get("kind") == "param" else meta.get("kind", "")
            raise ConfigError(source, path, f"missing required value ({what})")
    return cls(**kwargs)


def to_mapping(obj: Any) -> dict[str, Any]:
    """The inverse of :func:`from_mapping`: plain dicts, lists and scalars."""
    out = {}
    for fld in dataclasses.fields(obj):
        value = getattr(obj, fld.name)
        if dataclasses.is_dataclass(value):
            out[fld.name] = to_mapping(value)
        elif isinstance(value, tuple):
            out[fld.name] = list(value)
        else:
            out[fld.name] = value
    return out


def describe(cls: type, prefix: str = "") -> list[dict[str, Any]]:
    """Every parameter of ``cls`` with its unit, range and description (for docs and PARAM)."""
    hints = typing.get_type_hints(cls)
    rows = []
    for fld in dataclasses.fields(cls):
        path = f"{prefix}.{fld.name}" if prefix else fld.name
        meta = dict(fld.metadata)
        if meta.get("kind") == "section":
            rows += describe(hints[fld.name], path)
        else:
            rows.append({"key": path, **meta})
    return rows
