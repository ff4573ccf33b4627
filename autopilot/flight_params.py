"""The flight modes' user parameters, under PX4's names so users' habits carry over.

These are what a user sets (PARAM_SET, a .params file) and the flight logic reads as
``fl.param("NAME")``; its fixed design values are not parameters and live elsewhere
(:class:`autopilot.flight_state.FlightConstants`, read as ``fl.constants.name``).

One record per parameter (name, default, range, unit, description, integer or
not): the MAVLink face registers :data:`FLIGHT_PARAMS` in its parameter
service; the flight logic reads the values through :class:`ParamView`, which
falls back to these defaults when no registry is attached.  A name that is not
here is an error (a misspelled key must not silently read a default).

Where a default differs from PX4's it says why; most of them keep the
reference inside the controller's working-point grid (V ≤ 3 m/s,
|V_z| ≤ 1 m/s, docs/model.md §8) and away from the vortex ring state (descent
≪ 2 v_h, Eq. (20)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .vehicle_api import ParameterSource


@dataclass(frozen=True)
class FlightParam:
    """One user parameter: its PX4 name, default, range [lo, hi], unit and meaning."""
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    doc: str
    integer: bool = False


# failsafe actions (PX4's NAV_DLL_ACT / NAV_RCL_ACT / GF_ACTION encodings)
ACT_DISABLED, ACT_HOLD, ACT_RETURN, ACT_LAND, ACT_TERMINATE = 0, 1, 2, 3, 5
GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_TERMINATE, GF_LAND = 0, 1, 2, 3, 4, 5

FLIGHT_PARAMS = (
    # --- takeoff, landing, return ---
    FlightParam("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m", "default takeoff altitude above the "
                "ground"),
    FlightParam("MPC_TKO_SPEED", 1.0, 0.2, 1.0, "m/s", "takeoff climb rate (PX4 1.5; the "
                "schedule's grid ends at 1 m/s climb)"),
    FlightParam("MPC_LAND_SPEED", 0.5, 0.2, 1.0, "m/s", "final landing descent rate "
                "(PX4 0.7)"),
    FlightParam("MPC_LAND_ALT1", 2.0, 0.5, 20.0, "m", "below this height above the ground "
                "the descent slows to MPC_LAND_SPEED"),
    FlightParam("COM_DISARM_LAND", 1.0, 0.0, 20.0, "s", "disarm this long after touchdown is "
                "detected (0: at once)"),
    FlightParam("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s", "disarm when armed this long on "
                "the ground without taking off (PX4's meaning and default; -1 or 0: never)"),
    FlightParam("RTL_RETURN_ALT", 10.0, 2.0, 150.0, "m", "return altitude above home (PX4 60; "
                "at 1 m/s climb a high default makes every return slow)"),
    FlightParam("RTL_MIN_DIST", 2.0, 0.0, 100.0, "m", "closer to home than this, return lands "
                "without climbing"),
    # --- automatic mode: speeds and limits ---
    FlightParam("MPC_XY_CRUISE", 2.0, 0.1, 3.0, "m/s", "horizontal cruise speed in missions "
                "(PX4 5; capped by the schedule's grid, V ≤ 3 m/s)"),
    FlightParam("MPC_XY_VEL_MAX", 3.0, 0.5, 3.0, "m/s", "largest horizontal speed of any "
                "reference (DO_CHANGE_SPEED, offboard)"),
    FlightParam("MPC_Z_VEL_MAX_UP", 1.0, 0.2, 1.0, "m/s", "largest climb rate (the grid's)"),
    FlightParam("MPC_Z_VEL_MAX_DN", 1.0, 0.2, 1.0, "m/s", "largest descent rate: far from the "
                "vortex ring state at −2 v_h (Eq. (20)); PX4 1.5"),
    FlightParam("MPC_ACC_HOR", 1.5, 0.2, 4.0, "m/s^2", "acceleration along paths (PX4 3)"),
    FlightParam("MPC_JERK_AUTO", 3.0, 0.5, 20.0, "m/s^3", "jerk along paths (PX4 4)"),
    FlightParam("MPC_ACC_LAT", 1.5, 0.2, 4.0, "m/s^2", "centripetal acceleration in corner "
                "blends, orbits and helices"),
    FlightParam("MPC_YAWRAUTO_MAX", 45.0, 5.0, 180.0, "deg/s", "yaw rate of the reference "
                "frame when it turns on the spot"),
    FlightParam("NAV_ACC_RAD", 2.0, 0.05, 50.0, "m", "default acceptance radius of a "
                "waypoint (PX4 10); also the corner-blend distance"),
    FlightParam("NAV_MC_ALT_RAD", 0.8, 0.05, 10.0, "m", "vertical acceptance of a waypoint"),
    FlightParam("NAV_LOITER_RAD", 5.0, 0.5, 100.0, "m", "radius of NAV_LOITER_TURNS with no "
                "radius given"),
    # --- operator mode ---
    FlightParam("MPC_MAN_TILT_MAX", 35.0, 1.0, 45.0, "deg", "tilt of the reference frame at "
                "full cyclic stick (≤ 45°, far from the E123 singularity at 90°)"),
    FlightParam("QS_OP_ZINT", 1, 0, 1, "-", "operator mode: integral action on z (1, docs/model.md "
                "§8); 0 holds the integrator at zero, like the paper's first design"),
    FlightParam("QS_POS_INT", 1, 0, 1, "-", "integral action on position where a point is "
                "held (Hold, Position with the sticks centred, the end of a leg, a loiter, "
                "the final descent): 1 holds the spot in a steady wind; 0 is the paper's "
                "hover design (a steady wind leaves an offset), as `quadsitl scenario` flies"),
    FlightParam("QS_MIX_PRIO", 1, 0, 1, "-", "motor commands beyond 0..V_bus: 1 keeps "
                "the attitude part (the collective gives way first, then yaw), so a vehicle "
                "caught from a fall keeps its attitude control; 0 clips each motor, the "
                "paper's law, as `quadsitl scenario` flies", integer=True),
    FlightParam("MPC_MAN_Y_MAX", 90.0, 5.0, 360.0, "deg/s", "yaw rate at full yaw stick "
                "(PX4 150)"),
    FlightParam("MAN_DEADZONE", 0.02, 0.0, 0.3, "-", "cyclic stick deadzone (fraction of "
                "full): inside it the stick is released (POSITION brakes)"),
    FlightParam("MPC_HOLD_DZ", 0.1, 0.0, 0.5, "-", "throttle and yaw stick deadzone around "
                "centre"),
    # --- failsafes ---
    FlightParam("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "ground-station heartbeat loss "
                "timeout"),
    FlightParam("NAV_DLL_ACT", ACT_RETURN, 0, 5, "-", "GCS loss action: 0 off, 1 hold, "
                "2 return, 3 land, 5 terminate (PX4 default 0)", integer=True),
    FlightParam("COM_RC_LOSS_T", 0.5, 0.1, 35.0, "s", "manual-control loss timeout"),
    FlightParam("NAV_RCL_ACT", ACT_RETURN, 0, 5, "-", "manual-control loss action: 0 off, "
                "1 hold, 2 return, 3 land, 5 terminate", integer=True),
    FlightParam("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s", "offboard setpoint loss timeout; then "
                "Hold"),
    FlightParam("BAT_LOW_THR", 0.15, 0.12, 0.5, "-", "battery fraction: low"),
    FlightParam("BAT_CRIT_THR", 0.07, 0.05, 0.5, "-", "battery fraction: critical"),
    FlightParam("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "-", "battery fraction: emergency, land "
                "immediately (PX4's name, default and meaning)"),
    FlightParam("COM_LOW_BAT_ACT", 3, 0, 3, "-", "battery action: 0 warn, 2 land at "
                "critical, 3 return at low and land at critical; 2 and 3 land at emergency "
                "(PX4 default 0; PX4's 3 returns at critical)",
                integer=True),
    FlightParam("GF_ACTION", GF_HOLD, 0, 5, "-", "geofence breach action: 0 none, 1 warn, "
                "2 hold, 3 return, 4 terminate, 5 land", integer=True),
    FlightParam("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "largest horizontal distance "
                "from home (0: off)"),
    FlightParam("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "largest height above home "
                "(0: off)"),
    FlightParam("COM_POS_FS_DELAY", 1.0, 0.2, 60.0, "s", "GPS fix loss timeout; then land "
                "in place without position feedback"),
    FlightParam("COM_ARM_BAT_MIN", 0.2, 0.0, 0.9, "-", "pre-arm: battery fraction needed to "
                "arm (PX4 checks the low threshold)"),
)
BY_NAME = {p.name: p for p in FLIGHT_PARAMS}
DEFAULTS = {p.name: p.default for p in FLIGHT_PARAMS}


class ParamView:
    """Reads the user parameters from the MAVLink face's registry, or the defaults.

    ``registry`` is a :class:`~autopilot.vehicle_api.ParameterSource`; a registry that does
    not know a name (KeyError, or None returned), or a value that is not finite, falls back
    to the default; a value outside the record's range is clamped to it (the parameter service
    should have refused it).  Overrides (tests, scenarios: :meth:`override`) win over
    both.  The flight logic reads about ten values a frame, so each resolved value is
    kept until the registry says a value changed, an override is set or the registry is
    replaced.
    """

    def __init__(self, registry: ParameterSource | None = None, overrides: dict | None = None):
        self._overrides = dict(overrides or {})
        self._resolved: dict[str, float] = {}
        self.registry: ParameterSource | None = None
        if registry is not None:
            self.use_registry(registry)

    def use_registry(self, registry: ParameterSource) -> None:
        """Read the user's values from ``registry`` from now on."""
        self.registry = registry
        self._resolved.clear()
        registry.on_change(self._changed)

    def override(self, name: str, value: float) -> None:
        """A value that wins over the registry's (KeyError for an unknown name)."""
        BY_NAME[name]
        self._overrides[name] = float(value)
        self._resolved.clear()

    def _changed(self, name: str, value) -> None:
        self._resolved.pop(name, None)

    def get(self, name: str) -> float:
        value = self._resolved.get(name)
        if value is None:
            value = self._resolved[name] = self._resolve(name)
        return value

    def _resolve(self, name: str) -> float:
        rec = BY_NAME[name]                        # KeyError: not a flight parameter
        value = self._overrides.get(name)
        if value is None and self.registry is not None:
            try:
                value = self.registry.get(name)
            except (KeyError, LookupError):
                value = None
        if value is None:
            return rec.default
        value = float(value)
        if not math.isfinite(value):
            return rec.default
        return min(max(value, rec.lo), rec.hi)

    def __call__(self, name: str) -> float:
        return self.get(name)
