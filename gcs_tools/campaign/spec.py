"""A campaign's spec: the base flight, the runs, the dispersions, the pass criteria.

A spec is a YAML file (``examples/campaigns/gust_hover_mc.yaml``)::

    campaign:
      name: gust-hover-mc
      seed: 2014                  # every run's seed derives from this and its index
      runs: 200
    flight:
      base: gust-hover            # the paper's §4.5 hover in a held gust, in process
      estimator: truth            # truth | ekf (ekf: flown on the plant's truth until
                                  # the EKF has aligned in the hover, about 8 s: start
                                  # the gust after it)
      duration_s: 17.0            # the gust starts at gust_start_s, 15 s before the end
      gust_start_s: 2.0
      gust_speed_m_s: 4.61        # the paper's 3.5 m/s north and 3 m/s east ...
      gust_toward_deg: 40.6       # ... blowing toward 40.6° (from 220.6°)
      gust_rise_s: 5.0
      wind_speed_m_s: 0.0         # a steady wind under the gust, from wind_from_deg ...
      wind_from_deg: 0.0
      turbulence_w20_m_s: 0.0     # ... and Dryden turbulence (W20; MIL-F-8785C moderate: 15.4)
      position_integral: false    # QS_POS_INT: false flies the paper's design
      design: nominal             # nominal: the controller designed on the base vehicle,
                                  # flown against the dispersed plant; dispersed: redesigned
      sensor_seed: per_run        # per_run: the run's seed; or an integer, the same for all
    dispersions:
      gust_toward_deg: {uniform: [0.0, 360.0]}
      gust_speed_m_s: {uniform: [2.0, 6.0]}
      vehicle.body.mass_kg: {normal: [0.0, 0.05], relative: true}   # mass × (1 + N(0, 0.05²))
    metrics: [max_horizontal_m, final_horizontal_m, max_position_error_m, energy_J]
    pass:
      max_horizontal_m: {max: 0.5}
      crashed: false

Every key is checked before anything runs; a mistake raises :class:`SpecError`
naming the key at fault (``dispersions.gust_speed_m_s.uniform: ...``).

The base flight is ``gust-hover`` (the paper's §4.5 hover, starting in the air at 10 m)
or ``mission``: ``flight.mission`` names a QGroundControl ``.plan`` or QGC WPL 110 file,
flown from the ground at its planned home (upload, arm once the pre-arm checks pass,
Mission mode) until the vehicle has landed and disarmed, or ``duration_s`` (300 s unless
given); there is no gust unless ``gust_speed_m_s`` asks for one.  Each base has its
metrics (``METRICS`` says which); the other's are NaN.

A dispersion draws one number per run: ``uniform: [low, high]`` or ``normal:
[mean, sigma]``, optionally ``clip: [low, high]``.  Or it is a grid, ``grid: [v1,
v2, ...]``: the campaign then flies ``campaign.runs`` runs at every point of the
grids' product (``runs`` is per point), the random dispersions drawn per run.  ``relative: true`` makes it
a factor on the nominal value: ``nominal × (1 + draw)``.  The dispersible names
are the flight's numeric keys (``gust_*``) and any number of the vehicle file,
as ``vehicle.<section>.<key>``.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import UserError

BASES = ("gust-hover", "mission")
MISSION_DURATION_S = 300.0          # base: mission: the longest a run may take by default
ESTIMATORS = ("truth", "ekf")
DESIGNS = ("nominal", "dispersed")
# the flight's numeric keys a dispersion may draw
FLIGHT_NUMBERS = ("gust_speed_m_s", "gust_toward_deg", "gust_rise_s", "gust_start_s",
                  "wind_speed_m_s", "wind_from_deg", "turbulence_w20_m_s")
# every metric a run records (gcs_tools.campaign.flight.metrics), with its unit
METRICS = {
    "max_position_error_m": "largest distance from the hold spot (3-D)",
    "max_horizontal_m": "largest horizontal distance from the spot",
    "max_abs_dz_m": "largest height error",
    "final_horizontal_m": "horizontal offset at the end",
    "final_abs_dz_m": "height error at the end",
    "energy_J": "battery energy used (∫ p_bat dt)",
    "gust_peak_m_s": "largest horizontal wind seen",
    "crashed": "gust-hover: ground contact or a non-finite state; mission: a ground contact "
               "faster than 1 m/s, or a non-finite state",
    "mission_completed": "mission: landed and disarmed within the flight's duration "
                         "(gust-hover: false)",
    "max_tracking_error_m": "mission: largest distance from the controller's reference "
                            "while airborne (gust-hover: NaN)",
    "landed_from_home_n_m": "mission: north of home where the vehicle came to rest (NaN: in "
                            "the air at the end)",
    "landed_from_home_e_m": "mission: east of home where the vehicle came to rest",
    "touchdown_n_m": "north of the first ground contact (NaN: none)",
    "touchdown_e_m": "east of the first ground contact (NaN: none)",
    "settling_time_s": "from the gust's full strength until the horizontal offset stays "
                       "within 5 cm of its value at the end (0: it never left it)",
    "failsafes": "how many failsafes the vehicle announced (its STATUSTEXTs \"Failsafe: "
                 "...\" in the run's gcs.tlog; the row's first_failsafe is the first one's "
                 "text)",
}
BOOLEAN_METRICS = ("crashed", "mission_completed")
DEFAULT_FLIGHT = {
    "base": "gust-hover", "estimator": "truth", "duration_s": 17.0, "gust_start_s": 2.0,
    # the paper's gust (§4.5, Fig. 15): 3.5 m/s north and 3 m/s east, 5 s rise
    "gust_speed_m_s": math.hypot(3.5, 3.0),
    "gust_toward_deg": math.degrees(math.atan2(3.0, 3.5)),
    "gust_rise_s": 5.0, "position_integral": False, "design": "nominal",
    "sensor_seed": "per_run", "vehicle": None,
    # a steady wind (where it comes from, as SIM_WIND_DIR) and Dryden turbulence (W20, the
    # wind 20 ft up, as SIM_WIND_TURB) under the gust; 0: none
    "wind_speed_m_s": 0.0, "wind_from_deg": 0.0, "turbulence_w20_m_s": 0.0,
    # base: mission: a QGroundControl .plan or QGC WPL 110 file, flown from the ground at
    # its planned home (takeoff, the items, its landing); relative to the spec's folder
    "mission": None,
}


class SpecError(UserError):
    """A campaign spec that cannot run: names the file and the key at fault."""

    def __init__(self, source: str, key: str, problem: str):
        super().__init__(f"{source}: {key}: {problem}")
        self.key = key


@dataclass(frozen=True)
class Dispersion:
    name: str                       # "gust_speed_m_s" or "vehicle.body.mass_kg"
    kind: str                       # "uniform" | "normal" | "grid"
    a: float                        # low | mean (grid: unused)
    b: float                        # high | sigma (grid: unused)
    relative: bool = False
    clip: tuple | None = None
    values: tuple = ()              # grid: the values, in order

    def draw(self, rng, nominal: float) -> float:
        x = rng.uniform(self.a, self.b) if self.kind == "uniform" else rng.normal(self.a, self.b)
        return self.apply(x, nominal)

    def apply(self, x: float, nominal: float) -> float:
        """The value for the drawn (or grid) ``x``: relative or absolute, clipped."""
        value = nominal * (1.0 + x) if self.relative else x
        if self.clip is not None:
            value = min(max(value, self.clip[0]), self.clip[1])
        return float(value)


@dataclass(frozen=True)
class Criterion:
    metric: str
    min: float | None = None
    max: float | None = None
    equals: bool | None = None

    def passed(self, value) -> bool:
        if self.equals is not None:
            return bool(value) == self.equals
        v = float(value)
        if math.isnan(v):
            return False
        return (self.min is None or v >= self.min) and (self.max is None or v <= self.max)

    def describe(self) -> str:
        if self.equals is not None:
            return f"{self.metric} is {str(self.equals).lower()}"
        parts = ([f"≥ {self.min:g}"] if self.min is not None else []) + \
                ([f"≤ {self.max:g}"] if self.max is not None else [])
        return f"{self.metric} " + " and ".join(parts)


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    seed: int
    runs: int                       # every run: campaign.runs at each grid point
    flight: dict
    dispersions: tuple
    metrics: tuple
    criteria: tuple
    raw: dict = field(repr=False, compare=False)

    @property
    def grid(self) -> tuple:
        """The grid dispersions, in the spec's (sorted) order."""
        return tuple(d for d in self.dispersions if d.kind == "grid")

    def grid_point(self, index: int) -> dict:
        """Run ``index``'s grid values: runs go through the grid's points in order (the
        last grid name fastest), ``campaign.runs`` at each, one after the other."""
        grid = self.grid
        if not grid:
            return {}
        points = math.prod(len(d.values) for d in grid)
        point = index // (self.runs // points)
        out = {}
        for d in reversed(grid):
            point, k = divmod(point, len(d.values))
            out[d.name] = d.values[k]
        return out

    def digest(self) -> str:
        """The spec's identity: a campaign directory holds the runs of one spec only."""
        return hashlib.sha256(json.dumps(self.raw, sort_keys=True).encode()).hexdigest()

    def passed(self, row: dict) -> bool:
        return all(c.passed(row[c.metric]) for c in self.criteria)


def load_spec(path: str | Path) -> CampaignSpec:
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SpecError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError(source, "<yaml>", f"not valid YAML: {exc}") from None
    return spec_from_mapping(data, source)


def _mapping(value, source, key, allowed=None, required=()) -> dict:
    if not isinstance(value, dict):
        raise SpecError(source, key or "<top level>", f"must be a mapping, got {type(value).__name__}")
    if allowed is not None:
        for k in value:
            if k not in allowed:
                raise SpecError(source, f"{key}.{k}" if key else str(k),
                                f"unknown key (expected one of: {', '.join(allowed)})")
    for k in required:
        if k not in value:
            raise SpecError(source, f"{key}.{k}" if key else str(k), "missing")
    return value


def _number(value, source, key, low=-math.inf, high=math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(source, key, f"must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and low <= v <= high):
        raise SpecError(source, key, f"{value!r} is outside [{low:g}, {high:g}]")
    return v


def _integer(value, source, key, low=None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(source, key, f"must be an integer, got {value!r}")
    if low is not None and value < low:
        raise SpecError(source, key, f"must be at least {low}, got {value}")
    return value


def _choice(value, source, key, choices) -> str:
    if value not in choices:
        raise SpecError(source, key, f"{value!r} is not one of {', '.join(choices)}")
    return value


def _pair(value, source, key) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise SpecError(source, key, f"must be a list of two numbers, got {value!r}")
    return (_number(value[0], source, f"{key}[0]"), _number(value[1], source, f"{key}[1]"))


def vehicle_numbers(path: str | Path | None) -> dict:
    """The vehicle file's scalar numbers, by ``vehicle.<section>.<key>`` (the dispersible
    names): read as YAML only; the plant checks the dispersed file when it loads it."""
    from sitl.model import DEFAULT_VEHICLE
    return dict(_vehicle_numbers(str(path or DEFAULT_VEHICLE)))


@functools.lru_cache(maxsize=8)
def _vehicle_numbers(path: str) -> dict:
    data = yaml.safe_load(Path(path).read_text())
    out = {}

    def walk(prefix, node):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(node, (int, float)) and not isinstance(node, bool):
            out[prefix] = float(node)
    walk("vehicle", data)
    return out


def _mission_file(value, source: str) -> str:
    """The mission file's absolute path, read once to refuse a bad one before anything runs."""
    from ..planfile import MissionFileError, read_plan_file
    if not isinstance(value, str) or not value:
        raise SpecError(source, "flight.mission", "base: mission needs a mission file "
                        "(a .plan or QGC WPL 110 file)")
    path = Path(value)
    if not path.is_absolute():
        path = Path(source).resolve().parent / path
    try:
        plan = read_plan_file(path)
    except MissionFileError as exc:
        raise SpecError(source, "flight.mission", str(exc)) from None
    if not plan.mission:
        raise SpecError(source, "flight.mission", f"{value}: no mission items")
    if plan.home is None:
        raise SpecError(source, "flight.mission", f"{value}: no planned home (the flight "
                        "starts there)")
    return str(path)


def spec_from_mapping(data, source: str = "<spec>") -> CampaignSpec:
    raw = copy.deepcopy(data)
    top = _mapping(data, source, "", ("campaign", "flight", "dispersions", "metrics", "pass"),
                   ("campaign", "flight"))
    c = _mapping(top["campaign"], source, "campaign", ("name", "seed", "runs"),
                 ("seed", "runs"))
    name = str(c.get("name", Path(source).stem))
    seed = _integer(c["seed"], source, "campaign.seed", 0)
    runs = _integer(c["runs"], source, "campaign.runs", 1)

    f_in = _mapping(top["flight"], source, "flight", tuple(DEFAULT_FLIGHT), ("base",))
    flight = dict(DEFAULT_FLIGHT, **f_in)
    if flight["base"] == "mission":
        # a mission's own defaults: no gust unless asked for, and time to fly it
        flight["gust_speed_m_s"] = f_in.get("gust_speed_m_s", 0.0)
        flight["duration_s"] = f_in.get("duration_s", MISSION_DURATION_S)
    _choice(flight["base"], source, "flight.base", BASES)
    _choice(flight["estimator"], source, "flight.estimator", ESTIMATORS)
    _choice(flight["design"], source, "flight.design", DESIGNS)
    flight["duration_s"] = _number(flight["duration_s"], source, "flight.duration_s", 0.1, 3600.0)
    flight["gust_start_s"] = _number(flight["gust_start_s"], source, "flight.gust_start_s",
                                     0.0, flight["duration_s"])
    flight["gust_speed_m_s"] = _number(flight["gust_speed_m_s"], source,
                                       "flight.gust_speed_m_s", 0.0, 30.0)
    flight["gust_toward_deg"] = _number(flight["gust_toward_deg"], source,
                                        "flight.gust_toward_deg", -360.0, 720.0)
    flight["gust_rise_s"] = _number(flight["gust_rise_s"], source, "flight.gust_rise_s",
                                    0.01, 600.0)
    # the ranges of the plant's SIM_WIND_* parameters
    flight["wind_speed_m_s"] = _number(flight["wind_speed_m_s"], source,
                                       "flight.wind_speed_m_s", 0.0, 50.0)
    flight["wind_from_deg"] = _number(flight["wind_from_deg"], source, "flight.wind_from_deg",
                                      -360.0, 360.0)
    flight["turbulence_w20_m_s"] = _number(flight["turbulence_w20_m_s"], source,
                                           "flight.turbulence_w20_m_s", 0.0, 30.0)
    if not isinstance(flight["position_integral"], bool):
        raise SpecError(source, "flight.position_integral", "must be true or false")
    if flight["sensor_seed"] != "per_run":
        _integer(flight["sensor_seed"], source, "flight.sensor_seed", 0)
    if flight["base"] == "mission":
        flight["mission"] = _mission_file(flight["mission"], source)
        raw["flight"]["mission"] = flight["mission"]
    elif flight["mission"] is not None:
        raise SpecError(source, "flight.mission", "a mission file needs base: mission")
    if flight["vehicle"] is not None:
        vpath = Path(flight["vehicle"])
        if not vpath.is_absolute():
            vpath = Path(source).resolve().parent / vpath
        if not vpath.is_file():
            raise SpecError(source, "flight.vehicle", f"no such file: {flight['vehicle']}")
        flight["vehicle"] = str(vpath)
        raw["flight"]["vehicle"] = str(vpath)

    numbers = None
    dispersions = []
    d_in = _mapping(top.get("dispersions") or {}, source, "dispersions")
    for dname in sorted(d_in):
        key = f"dispersions.{dname}"
        if dname.startswith("vehicle."):
            if numbers is None:
                numbers = vehicle_numbers(flight["vehicle"])
            if dname not in numbers:
                raise SpecError(source, key, "not a number of the vehicle file (names are "
                                "vehicle.<section>.<key>, e.g. vehicle.body.mass_kg)")
        elif dname not in FLIGHT_NUMBERS:
            raise SpecError(source, key, "not dispersible (a flight number: "
                            f"{', '.join(FLIGHT_NUMBERS)}, or vehicle.<section>.<key>)")
        d = _mapping(d_in[dname], source, key, ("uniform", "normal", "grid", "relative",
                                                "clip"))
        kinds = [k for k in ("uniform", "normal", "grid") if k in d]
        if len(kinds) != 1:
            raise SpecError(source, key, "needs exactly one of uniform: [low, high], "
                            "normal: [mean, sigma] or grid: [v1, v2, ...]")
        kind = kinds[0]
        if kind == "grid":
            g = d["grid"]
            if not isinstance(g, list) or not g:
                raise SpecError(source, f"{key}.grid", "must be a non-empty list of numbers")
            values = tuple(_number(v, source, f"{key}.grid[{i}]") for i, v in enumerate(g))
            relative = d.get("relative", False)
            if not isinstance(relative, bool):
                raise SpecError(source, f"{key}.relative", "must be true or false")
            if "clip" in d:
                raise SpecError(source, f"{key}.clip", "a grid's values are given: no clip")
            dispersions.append(Dispersion(dname, "grid", 0.0, 0.0, relative, None, values))
            continue
        a, b = _pair(d[kind], source, f"{key}.{kind}")
        if kind == "uniform" and not a <= b:
            raise SpecError(source, f"{key}.uniform", f"low {a:g} is above high {b:g}")
        if kind == "normal" and b < 0.0:
            raise SpecError(source, f"{key}.normal", f"sigma {b:g} is negative")
        relative = d.get("relative", False)
        if not isinstance(relative, bool):
            raise SpecError(source, f"{key}.relative", "must be true or false")
        clip = _pair(d["clip"], source, f"{key}.clip") if "clip" in d else None
        if clip is not None and not clip[0] <= clip[1]:
            raise SpecError(source, f"{key}.clip", f"low {clip[0]:g} is above high {clip[1]:g}")
        dispersions.append(Dispersion(dname, kind, a, b, relative, clip))

    m_in = top.get("metrics", list(METRICS))
    if not isinstance(m_in, list) or not m_in:
        raise SpecError(source, "metrics", "must be a non-empty list of metric names")
    for i, m in enumerate(m_in):
        if m not in METRICS:
            raise SpecError(source, f"metrics[{i}]", f"unknown metric {m!r} (known: "
                            f"{', '.join(METRICS)})")

    criteria = []
    p_in = _mapping(top.get("pass") or {}, source, "pass")
    for mname, rule in p_in.items():
        key = f"pass.{mname}"
        if mname not in METRICS:
            raise SpecError(source, key, f"unknown metric (known: {', '.join(METRICS)})")
        if mname in BOOLEAN_METRICS:
            if not isinstance(rule, bool):
                raise SpecError(source, key, "a yes/no metric: true or false")
            criteria.append(Criterion(mname, equals=rule))
            continue
        r = _mapping(rule, source, key, ("min", "max"))
        if not r:
            raise SpecError(source, key, "needs min: and/or max:")
        lo = _number(r["min"], source, f"{key}.min") if "min" in r else None
        hi = _number(r["max"], source, f"{key}.max") if "max" in r else None
        if lo is not None and hi is not None and lo > hi:
            raise SpecError(source, key, f"min {lo:g} is above max {hi:g}")
        criteria.append(Criterion(mname, min=lo, max=hi))
    points = math.prod(len(d.values) for d in dispersions if d.kind == "grid")
    return CampaignSpec(name, seed, runs * points, flight, tuple(dispersions), tuple(m_in),
                        tuple(criteria), raw)
