"""The vehicle file: Table 1 of the paper plus the documented assumptions (docs/model.md §6, §9).

Every field carries its unit and allowed range; :func:`load_vehicle` rejects
unknown keys, wrong types, missing values and out-of-range values with a
message naming the key, the value, the range and the file.  A user copies
``sitl/vehicles/zawiski2014.yaml`` to make another vehicle.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from .schema import ConfigError, choice, flag, from_mapping, param, section

VEHICLES_DIR = Path(__file__).resolve().parent.parent / "vehicles"
DEFAULT_VEHICLE = VEHICLES_DIR / "zawiski2014.yaml"

VARIANTS = ("extended", "no_gyro", "simple_thrust")
THRUST_MODELS = ("bet", "quadratic")


@dataclass(frozen=True)
class ModelTerms:
    """The model terms in force (docs/model.md §2 variants, as independent switches).

    rotor_momentum: rotor spin momentum h_rot (gyroscopics, E2, motor reaction torque);
    off, the body feels -Σ s_j Q_j and I_w Ω̇ = G_m - Q (ref. [12]).
    thrust_model: "bet" (blade elements with momentum theory, §3) or "quadratic"
    (T = k_T Ω², Q = k_Q Ω², refs [5-9]); k_T, k_Q in N s², N m s² (0: matched to the
    BET rotor at hover).  flapping (§4), h_force (§3.8, with its H·v_ip power term),
    body_drag (§2 D_b), battery_sag (§5 R_bat; off: V_bus = V_oc), ground_contact (§9).
    """
    rotor_momentum: bool = True
    thrust_model: str = "bet"
    k_T_N_s2: float = 0.0
    k_Q_N_m_s2: float = 0.0
    flapping: bool = True
    h_force: bool = True
    body_drag: bool = True
    battery_sag: bool = True
    ground_contact: bool = True

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


# The named presets: the paper's model and the two of its Fig. 14 comparison (§2).
PRESETS = {
    "extended": ModelTerms(),
    "no_gyro": ModelTerms(rotor_momentum=False),
    "simple_thrust": ModelTerms(rotor_momentum=False, thrust_model="quadratic",
                                flapping=False, h_force=False),
}
SWITCHES = ("rotor_momentum", "thrust_model", "flapping", "h_force", "body_drag",
            "battery_sag", "ground_contact")


@dataclass(frozen=True)
class ModelOptions:
    variant: str = choice(VARIANTS, "preset of the model terms below: extended (the paper's "
                                    "model), no_gyro (rotor momentum off, ref. [12]), "
                                    "simple_thrust (no_gyro with T = kT Ω², Q = kQ Ω², no "
                                    "flapping, no H force; refs [5-9])", default="extended")
    configuration: str = choice(("+", "x"), "rotor layout", default="+")
    lateral_flapping: bool = flag("keep the direct lateral flapping term b1s "
                                  "(docs/model.md §4.2 d)", default=True)
    # Each switch left out takes the preset's value; one given overrides it.
    rotor_momentum: bool = flag("rotor spin momentum: gyroscopics, exact spin equation, "
                                "motor reaction torque", default=None)
    thrust_model: str = choice(THRUST_MODELS, "bet: blade elements with momentum theory; "
                                              "quadratic: T = kT Ω², Q = kQ Ω²", default=None)
    k_T_N_s2: float = param("N s^2", 0.0, 1.0, "quadratic thrust coefficient (0: matched to "
                                               "the BET rotor at hover)", default=0.0)
    k_Q_N_m_s2: float = param("N m s^2", 0.0, 1.0, "quadratic torque coefficient (0: matched "
                                                   "to the BET rotor at hover)", default=0.0)
    flapping: bool = flag("blade flapping: tilted thrust and hub moment (§4)", default=None)
    h_force: bool = flag("in-plane H force (rotor drag, §3.8)", default=None)
    body_drag: bool = flag("body drag D_b (§2)", default=None)
    battery_sag: bool = flag("battery internal resistance (§5); off: V_bus = V_oc(SoC)",
                             default=None)
    ground_contact: bool = flag("ground contact (§9)", default=None)


def resolve_terms(options: ModelOptions, variant: str | None = None,
                  source: str = "<memory>") -> ModelTerms:
    """The terms in force: the preset (``variant`` or the file's), then each switch given.

    Raises :class:`ConfigError` naming the switches of an invalid combination.
    """
    preset = variant or options.variant
    if preset not in PRESETS:
        raise ConfigError(source, "model.variant", f"unknown preset {preset!r}; choose one of "
                                                   f"{', '.join(PRESETS)}")
    given = {name: getattr(options, name) for name in SWITCHES
             if getattr(options, name) is not None}
    terms = dataclasses.replace(PRESETS[preset], **given,
                                k_T_N_s2=options.k_T_N_s2, k_Q_N_m_s2=options.k_Q_N_m_s2)
    quadratic = terms.thrust_model == "quadratic"
    why = f" (preset {preset!r}" + (f", switches given: {', '.join(given)})" if given else ")")
    for name in ("flapping", "h_force"):
        if quadratic and getattr(terms, name):
            raise ConfigError(source, f"model.{name}",
                              f"{name} needs the rotor inflow of thrust_model 'bet'; it cannot "
                              f"be on with thrust_model 'quadratic'{why}")
    for name in ("k_T_N_s2", "k_Q_N_m_s2"):
        if not quadratic and getattr(terms, name) > 0.0:
            raise ConfigError(source, f"model.{name}",
                              f"{name} applies only to thrust_model 'quadratic'{why}")
    return terms


@dataclass(frozen=True)
class Body:
    mass_kg: float = param("kg", 0.0, 1000.0, "vehicle mass", lo_open=True)
    inertia_kg_m2: tuple = param("kg m^2", 0.0, 1000.0,
                                 "principal inertia (Jxx, Jyy, Jzz), rotors frozen", length=3,
                                 lo_open=True)
    arm_length_m: float = param("m", 0.0, 10.0, "CoM to rotor hub, in the rotor plane",
                                lo_open=True)
    hub_height_m: float = param("m", -1.0, 1.0, "height of the hubs above the CoM")
    drag_area_m2: tuple = param("m^2", 0.0, 100.0, "body drag area Cd*A along (x, y, z) body",
                                length=3)


@dataclass(frozen=True)
class Rotor:
    radius_m: float = param("m", 0.0, 5.0, "rotor radius", lo_open=True)
    blades: int = param("-", 1, 8, "number of blades", integer=True)
    chord_m: float = param("m", 0.0, 1.0, "blade chord", lo_open=True)
    lift_slope_per_rad: float = param("1/rad", 0.0, 10.0, "blade section lift slope",
                                      lo_open=True)
    profile_drag_coeff: float = param("-", 0.0, 1.0, "blade profile drag coefficient Cd0")
    pitch_075_rad: float = param("rad", -1.0, 1.0, "blade pitch at 75 % radius (from zero lift)")
    twist_rad: float = param("rad", -1.0, 1.0, "linear blade twist, tip minus root")
    induced_power_factor: float = param("-", 1.0, 2.0, "kappa, measured induced power factor")
    k_mu: float = param("-", 0.0, 10.0, "profile power advance-ratio factor K_mu")
    spin_inertia_kg_m2: float = param("kg m^2", 0.0, 1.0,
                                      "I_w, spin-axis inertia of one rotor with motor bell",
                                      lo_open=True)
    blade_flap_inertia_kg_m2: float = param("kg m^2", 0.0, 1.0,
                                            "I_b, flap inertia of one blade", lo_open=True)
    hinge_offset_ratio: float = param("-", 0.0, 0.3, "e/R, effective flapping hinge offset")
    omega_min_rad_s: float = param("rad/s", 1.0, 200.0,
                                   "below it the loads are evaluated here and scaled by "
                                   "(Omega/Omega_min)^2 [N]", default=20.0)


@dataclass(frozen=True)
class Motor:
    kv_rad_s_V: float = param("rad/s/V", 0.0, 1e4, "speed constant K_V", lo_open=True)
    kq_A_N_m: float = param("A/(N m)", 0.0, 1e4, "torque constant K_Q", lo_open=True)
    resistance_ohm: float = param("ohm", 0.0, 100.0, "winding resistance R_m", lo_open=True)
    no_load_current_A: float = param("A", 0.0, 100.0, "no-load current i0")
    friction_fade_rad_s: float = param("rad/s", 0.0, 1000.0,
                                       "i0 fades linearly to zero below this speed",
                                       default=10.0, lo_open=True)


@dataclass(frozen=True)
class Esc:
    current_limit_A: float = param("A", 0.0, 1000.0, "per-motor current limit", lo_open=True)
    efficiency: float = param("-", 0.0, 1.0, "ESC efficiency", lo_open=True)
    regenerative: bool = flag("allow negative motor current (active braking)", default=False)


@dataclass(frozen=True)
class Battery:
    cells: int = param("-", 1, 24, "cells in series", integer=True)
    capacity_Ah: float = param("A h", 0.0, 1000.0, "capacity", lo_open=True)
    resistance_ohm: float = param("ohm", 0.0, 10.0, "pack internal resistance")
    soc_table: tuple = param("-", 0.0, 1.0, "state of charge breakpoints, increasing", length=0)
    cell_ocv_V: tuple = param("V", 0.0, 10.0, "open-circuit cell voltage at each breakpoint",
                              length=0)
    initial_soc: float = param("-", 0.0, 1.0, "state of charge at start", default=1.0)


@dataclass(frozen=True)
class Ground:
    gear_points_b_m: tuple = param("m", -10.0, 10.0,
                                   "landing-gear contact points, body FRD, flattened "
                                   "(x1, y1, z1, x2, ...)", length=0)
    stiffness_N_m: float = param("N/m", 0.0, 1e9, "normal stiffness per leg", lo_open=True)
    damping_N_s_m: float = param("N s/m", 0.0, 1e7, "normal damping per leg")
    friction_coeff: float = param("-", 0.0, 5.0, "Coulomb friction coefficient")
    substeps: int = param("-", 1, 100, "integration substeps while in contact", integer=True,
                          default=10)
    hull_points_b_m: tuple = param("m", -10.0, 10.0,
                                   "airframe points that touch the ground when the vehicle "
                                   "is not upright (hubs, top), body FRD, flattened; same "
                                   "contact law as the gear", length=0, default=())


@dataclass(frozen=True)
class Environment:
    gravity_m_s2: float = param("m/s^2", 0.0, 100.0, "gravity", default=9.81, lo_open=True)


@dataclass(frozen=True)
class Imu:
    accel_noise_density: float = param("m/s^2/sqrt(Hz)", 0.0, 1.0, "", default=2.0e-3)
    accel_bias_walk: float = param("m/s^3/sqrt(Hz)", 0.0, 1.0, "", default=3.0e-3)
    accel_initial_bias: float = param("m/s^2", 0.0, 5.0, "uniform in [-b, b] per axis",
                                      default=0.05)
    accel_resolution: float = param("m/s^2", 0.0, 1.0, "quantization step", default=1e-3)
    accel_range: float = param("m/s^2", 1.0, 2000.0, "full scale", default=156.9)
    gyro_noise_density: float = param("rad/s/sqrt(Hz)", 0.0, 1.0, "", default=1.0e-4)
    gyro_bias_walk: float = param("rad/s^2/sqrt(Hz)", 0.0, 1.0, "", default=4.0e-5)
    gyro_initial_bias: float = param("rad/s", 0.0, 1.0, "uniform in [-b, b] per axis",
                                     default=0.003)
    gyro_resolution: float = param("rad/s", 0.0, 1.0, "quantization step", default=1e-4)
    gyro_range: float = param("rad/s", 1.0, 100.0, "full scale", default=34.9)


@dataclass(frozen=True)
class Magnetometer:
    field_G: float = param("G", 0.0, 10.0, "field strength", default=0.5)
    inclination_deg: float = param("deg", -90.0, 90.0, "", default=60.0)
    declination_deg: float = param("deg", -180.0, 180.0, "", default=0.0)
    noise_G: float = param("G", 0.0, 1.0, "1 sigma per sample", default=0.005)
    resolution_G: float = param("G", 0.0, 1.0, "quantization step", default=1e-4)
    rate_hz: float = param("Hz", 0.0, 1000.0, "update rate (fields_updated)", default=50.0,
                           lo_open=True)


@dataclass(frozen=True)
class Barometer:
    noise_Pa: float = param("Pa", 0.0, 100.0, "1 sigma per sample", default=1.5)
    drift_walk_Pa: float = param("Pa/sqrt(s)", 0.0, 100.0, "", default=0.1)
    resolution_Pa: float = param("Pa", 0.0, 100.0, "quantization step", default=0.01)
    rate_hz: float = param("Hz", 0.0, 1000.0, "update rate (fields_updated)", default=50.0,
                           lo_open=True)


@dataclass(frozen=True)
class Gps:
    rate_hz: float = param("Hz", 0.0, 100.0, "", default=10.0, lo_open=True)
    horizontal_noise_m: float = param("m", 0.0, 100.0, "white, 1 sigma", default=0.3)
    vertical_noise_m: float = param("m", 0.0, 100.0, "white, 1 sigma", default=0.5)
    velocity_noise_m_s: float = param("m/s", 0.0, 10.0, "white, 1 sigma", default=0.05)
    horizontal_wander_m: float = param("m", 0.0, 100.0, "Gauss-Markov, 1 sigma", default=0.5)
    vertical_wander_m: float = param("m", 0.0, 100.0, "Gauss-Markov, 1 sigma", default=1.0)
    wander_time_s: float = param("s", 0.0, 1e5, "correlation time", default=60.0,
                                 lo_open=True)
    latency_s: float = param("s", 0.0, 2.0, "", default=0.1)
    satellites: int = param("-", 0, 50, "", default=10, integer=True)


@dataclass(frozen=True)
class RotorSpeedSensor:
    noise_fraction: float = param("-", 0.0, 1.0, "1 sigma, fraction of Omega", default=0.01)


@dataclass(frozen=True)
class Sensors:
    imu: Imu = section(Imu)
    magnetometer: Magnetometer = section(Magnetometer)
    barometer: Barometer = section(Barometer)
    gps: Gps = section(Gps)
    rotor_speed: RotorSpeedSensor = section(RotorSpeedSensor)


@dataclass(frozen=True)
class Vehicle:
    name: str
    body: Body
    rotor: Rotor
    motor: Motor
    esc: Esc
    battery: Battery
    ground: Ground
    model: ModelOptions = section(ModelOptions)
    environment: Environment = section(Environment)
    sensors: Sensors = section(Sensors)
    source: str = "<memory>"
    digest: str = ""


# The name, source and digest are not physics; the rest comes from the schema.
_SECTIONS = ("model", "body", "rotor", "motor", "esc", "battery", "ground", "environment",
             "sensors")


def _section_types() -> dict[str, type]:
    import typing
    hints = typing.get_type_hints(Vehicle)
    return {name: hints[name] for name in _SECTIONS}


def vehicle_from_mapping(data, source: str = "<memory>", digest: str = "") -> Vehicle:
    """Validate a parsed vehicle mapping (see :func:`load_vehicle`)."""
    if not isinstance(data, dict):
        raise ConfigError(source, "<top>", f"expected a mapping of sections, got {data!r}")
    types = _section_types()
    known = ("name",) + _SECTIONS
    kwargs = {}
    for key, value in data.items():
        if key == "name":
            if not isinstance(value, str) or not value:
                raise ConfigError(source, key, f"expected a non-empty string, got {value!r}")
            kwargs[key] = value
        elif key in types:
            if not isinstance(value, dict):
                raise ConfigError(source, key, f"expected a mapping (section), got {value!r}")
            kwargs[key] = from_mapping(types[key], value, source, key)
        else:
            raise ConfigError(source, str(key), "unknown key (the vehicle file has: "
                                                f"{', '.join(known)})")
    for key in ("name", "body", "rotor", "motor", "esc", "battery", "ground"):
        if key not in kwargs:
            raise ConfigError(source, key, "missing required section")
    vehicle = Vehicle(**kwargs, source=source, digest=digest)
    _check_consistency(vehicle)
    resolve_terms(vehicle.model, source=source)      # an invalid combination fails here
    return vehicle


def _check_consistency(v: Vehicle) -> None:
    """Cross-field checks that a single range cannot express."""
    b = v.battery
    if len(b.soc_table) < 2 or len(b.soc_table) != len(b.cell_ocv_V):
        raise ConfigError(v.source, "battery.cell_ocv_V",
                          f"needs one voltage per soc_table entry (>= 2); got "
                          f"{len(b.cell_ocv_V)} voltages for {len(b.soc_table)} breakpoints")
    if any(b2 <= b1 for b1, b2 in zip(b.soc_table, b.soc_table[1:])):
        raise ConfigError(v.source, "battery.soc_table",
                          f"breakpoints must increase strictly, got {list(b.soc_table)}")
    pts = v.ground.gear_points_b_m
    if len(pts) < 9 or len(pts) % 3:
        raise ConfigError(v.source, "ground.gear_points_b_m",
                          f"expected at least 3 points as x, y, z triples, got {len(pts)} numbers")
    if len(v.ground.hull_points_b_m) % 3:
        raise ConfigError(v.source, "ground.hull_points_b_m",
                          f"expected x, y, z triples, got {len(v.ground.hull_points_b_m)} numbers")
    if v.rotor.hinge_offset_ratio >= 1.0:
        raise ConfigError(v.source, "rotor.hinge_offset_ratio", "must be below 1")
    r = v.rotor
    sigma = r.blades * r.chord_m / (math.pi * r.radius_m)
    if sigma >= 1.0:
        raise ConfigError(v.source, "rotor.chord_m",
                          f"solidity {sigma:.3f} >= 1: blades wider than the disk")


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle file; ``None`` gives the paper's vehicle."""
    path = Path(path) if path is not None else DEFAULT_VEHICLE
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(source, "<yaml>", f"not valid YAML: {exc}") from None
    digest = hashlib.sha256(text.encode()).hexdigest()
    return vehicle_from_mapping(data, source, digest)
