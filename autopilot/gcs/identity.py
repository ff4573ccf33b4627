"""Who the autopilot says it is, and how it encodes its flight modes.

Two identities (``--identity``):

``px4`` (default)
    HEARTBEAT ``autopilot = MAV_AUTOPILOT_PX4``, ``type = MAV_TYPE_QUADROTOR``,
    modes in PX4's ``custom_mode`` layout (main mode in bits 16-23, sub mode in
    bits 24-31).  QGroundControl then loads its PX4 plugin (mode menu,
    takeoff/land/RTL actions), MAVSDK and pymavlink's ``mode_string_v10``
    name the modes.  It does **not** mean the vehicle is PX4: parameters are
    ours (PX4 names only where a tool reads a PX4 name for a concept we have),
    and AUTOPILOT_VERSION carries our own version.  Parameter values are
    encoded byte-wise (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``),
    which is what MAVSDK and QGroundControl decode for a PX4 autopilot.
``generic``
    ``autopilot = MAV_AUTOPILOT_GENERIC``; ``custom_mode`` numbers follow the
    table pymavlink and MAVProxy use for a generic quadrotor (ArduCopter's
    numbers: 2 altitude, 3 mission, 4 offboard/guided, 5 hold/loiter, 6
    return, 8 position, 9 land; takeoff, which that table lacks, is 128), so
    those tools name and set the modes; parameter values are C-cast
    (``PARAM_ENCODE_C_CAST``).  QGroundControl's generic plugin shows modes
    from the standard modes protocol but offers fewer actions.

The operator mode of the paper is ALTITUDE/POSITION, its automatic mode is
MISSION (see :class:`autopilot.vehicle_api.FlightMode`).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import FlightMode

# PX4 custom main modes and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 2, 3, 4, 6
PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL, PX4_SUB_LAND = 2, 3, 4, 5, 6

_F = mavlink
_MANUAL_FLAGS = _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO_FLAGS = (_F.MAV_MODE_FLAG_AUTO_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
               | _F.MAV_MODE_FLAG_STABILIZE_ENABLED)
_GUIDED_FLAGS = _F.MAV_MODE_FLAG_GUIDED_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED

# FlightMode -> (base_mode flags without CUSTOM_MODE_ENABLED/ARMED, PX4 main, PX4 sub)
_PX4 = {
    FlightMode.ALTITUDE: (_MANUAL_FLAGS, PX4_MAIN_ALTCTL, 0),
    FlightMode.POSITION: (_MANUAL_FLAGS, PX4_MAIN_POSCTL, 0),
    FlightMode.MISSION: (_AUTO_FLAGS, PX4_MAIN_AUTO, PX4_SUB_MISSION),
    FlightMode.HOLD: (_AUTO_FLAGS, PX4_MAIN_AUTO, PX4_SUB_LOITER),
    FlightMode.RETURN: (_AUTO_FLAGS, PX4_MAIN_AUTO, PX4_SUB_RTL),
    FlightMode.LAND: (_AUTO_FLAGS, PX4_MAIN_AUTO, PX4_SUB_LAND),
    FlightMode.TAKEOFF: (_AUTO_FLAGS, PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
    FlightMode.OFFBOARD: (_GUIDED_FLAGS, PX4_MAIN_OFFBOARD, 0),
}

# Generic identity: the numbers pymavlink/MAVProxy name for a generic quadrotor
_GENERIC = {
    FlightMode.ALTITUDE: 2, FlightMode.MISSION: 3, FlightMode.OFFBOARD: 4,
    FlightMode.HOLD: 5, FlightMode.RETURN: 6, FlightMode.POSITION: 8,
    FlightMode.LAND: 9, FlightMode.TAKEOFF: 128,
}

# The standard modes protocol (MAV_STANDARD_MODE); HOLD (an automatic hover on the
# spot) and OFFBOARD have no standard counterpart.
STANDARD_MODE = {
    FlightMode.POSITION: _F.MAV_STANDARD_MODE_POSITION_HOLD,
    FlightMode.ALTITUDE: _F.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    FlightMode.MISSION: _F.MAV_STANDARD_MODE_MISSION,
    FlightMode.RETURN: _F.MAV_STANDARD_MODE_SAFE_RECOVERY,
    FlightMode.LAND: _F.MAV_STANDARD_MODE_LAND,
    FlightMode.TAKEOFF: _F.MAV_STANDARD_MODE_TAKEOFF,
    FlightMode.HOLD: _F.MAV_STANDARD_MODE_NON_STANDARD,
    FlightMode.OFFBOARD: _F.MAV_STANDARD_MODE_NON_STANDARD,
}
MODE_FROM_STANDARD = {v: k for k, v in STANDARD_MODE.items()
                      if v != _F.MAV_STANDARD_MODE_NON_STANDARD}

# Names shown by the standard modes protocol (AVAILABLE_MODES.mode_name)
MODE_NAME = {
    FlightMode.ALTITUDE: "Altitude", FlightMode.POSITION: "Position",
    FlightMode.MISSION: "Mission", FlightMode.HOLD: "Hold", FlightMode.RETURN: "Return",
    FlightMode.LAND: "Land", FlightMode.TAKEOFF: "Takeoff", FlightMode.OFFBOARD: "Offboard",
}

MODE_ORDER = (FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.MISSION, FlightMode.HOLD,
              FlightMode.RETURN, FlightMode.LAND, FlightMode.TAKEOFF, FlightMode.OFFBOARD)


def px4_custom_mode(main: int, sub: int) -> int:
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


@dataclass(frozen=True)
class Identity:
    """The HEARTBEAT identity and the matching mode and parameter encodings."""
    name: str = "px4"
    mav_type: int = mavlink.MAV_TYPE_QUADROTOR

    def __post_init__(self):
        if self.name not in ("px4", "generic"):
            raise ValueError(f"identity must be 'px4' or 'generic', got {self.name!r}")

    @property
    def autopilot(self) -> int:
        return mavlink.MAV_AUTOPILOT_PX4 if self.name == "px4" else mavlink.MAV_AUTOPILOT_GENERIC

    @property
    def param_bytewise(self) -> bool:
        """PARAM_VALUE/PARAM_SET integer encoding: byte-wise (px4) or C cast (generic)."""
        return self.name == "px4"

    @property
    def param_capability(self) -> int:
        return (mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.param_bytewise
                else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)

    # --- modes -----------------------------------------------------------------------------
    def custom_mode(self, mode: FlightMode) -> int:
        if self.name == "px4":
            _, main, sub = _PX4[mode]
            return px4_custom_mode(main, sub)
        return _GENERIC[mode]

    def base_mode(self, mode: FlightMode, armed: bool) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _PX4[mode][0]
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def mode_from_custom(self, custom_mode: int) -> FlightMode | None:
        """The mode a HEARTBEAT/SET_MODE ``custom_mode`` names, or None."""
        if self.name == "px4":
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            for mode, (_, m, s) in _PX4.items():
                if m == main and (s == sub or (m != PX4_MAIN_AUTO and sub == 0)):
                    return mode
            if main == PX4_MAIN_AUTO and sub == 0:      # plain AUTO: PX4 treats it as mission
                return FlightMode.MISSION
            return None
        for mode, number in _GENERIC.items():
            if number == custom_mode:
                return mode
        return None

    def mode_from_do_set_mode(self, base_mode: float, p2: float, p3: float) -> FlightMode | None:
        """MAV_CMD_DO_SET_MODE: param1 base mode, param2 custom (PX4: main) mode,
        param3 (PX4) sub mode.  Values are validated finite integers by the caller."""
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.name == "px4":
            return self.mode_from_custom(px4_custom_mode(int(p2), int(p3)))
        return self.mode_from_custom(int(p2))
