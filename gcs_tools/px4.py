"""PX4's flight modes as HEARTBEAT.custom_mode carries them (what QGroundControl shows).

``custom_mode`` = main mode << 16 | sub mode << 24; MAV_CMD_DO_SET_MODE takes
param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
"""

from __future__ import annotations

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

# name -> (main, sub), with QGroundControl's names for PX4 modes
MODES = {
    "manual": (MAIN_MANUAL, 0),
    "altitude": (MAIN_ALTCTL, 0),
    "position": (MAIN_POSCTL, 0),
    "acro": (MAIN_ACRO, 0),
    "offboard": (MAIN_OFFBOARD, 0),
    "stabilized": (MAIN_STABILIZED, 0),
    "ready": (MAIN_AUTO, SUB_READY),
    "takeoff": (MAIN_AUTO, SUB_TAKEOFF),
    "hold": (MAIN_AUTO, SUB_LOITER),
    "mission": (MAIN_AUTO, SUB_MISSION),
    "return": (MAIN_AUTO, SUB_RTL),
    "land": (MAIN_AUTO, SUB_LAND),
}
_BY_CODE = {v: k for k, v in MODES.items()}


def encode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def decode(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_name(custom_mode: int) -> str:
    """'position', 'mission', ... or 'custom 0x...' for an unknown code."""
    main, sub = decode(custom_mode)
    name = _BY_CODE.get((main, sub)) or _BY_CODE.get((main, 0) if main != MAIN_AUTO else None)
    return name or f"custom 0x{custom_mode:08x}"
