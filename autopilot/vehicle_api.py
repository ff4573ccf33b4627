"""The contract between the MAVLink face (``autopilot/gcs``) and the flight logic.

The ground-station services never touch the controller directly: they call a
:class:`Commander` (arm, modes, takeoff, setpoints) and read and write the
:class:`MissionStore`; the flight logic reads missions from the same store
and reports progress back through it.  Both sides can be tested alone.

Flight modes are named by :class:`FlightMode`; the MAVLink face maps them to
the identity's encoding (PX4 main/sub modes by default) and to the standard
modes.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable


class FlightMode(enum.Enum):
    """The vehicle's modes (paper: operator = sticks set r; automatic = missions)."""
    ALTITUDE = "altitude"     # operator mode: sticks set r's tilt and yaw rate, throttle climb rate
    POSITION = "position"     # operator mode, releasing the sticks brakes to a hover on the spot
    MISSION = "mission"       # automatic mode: the mission as a trajectory
    HOLD = "hold"             # hover on the spot (paper §4.1 position hold)
    RETURN = "return"         # climb to the return altitude, fly home, land
    LAND = "land"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"     # guided setpoints (SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET)


class Result(enum.Enum):
    """Outcome of a command, mapped to MAV_RESULT by the command service."""
    ACCEPTED = "accepted"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    IN_PROGRESS = "in_progress"


@dataclass(frozen=True)
class Outcome:
    result: Result
    reason: str = ""          # for STATUSTEXT when refused

    @property
    def ok(self) -> bool:
        return self.result in (Result.ACCEPTED, Result.IN_PROGRESS)


ACCEPTED = Outcome(Result.ACCEPTED)


class MissionType(enum.IntEnum):
    MISSION = 0               # MAV_MISSION_TYPE_MISSION
    FENCE = 1                 # MAV_MISSION_TYPE_FENCE
    RALLY = 2                 # MAV_MISSION_TYPE_RALLY


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, as uploaded (x, y: lat/lon in degE7 for global frames)."""
    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    mission_type: int = 0


@dataclass
class MissionStore:
    """Mission, fence and rally lists; the current item and progress events."""
    mission: list = field(default_factory=list)
    fence: list = field(default_factory=list)
    rally: list = field(default_factory=list)
    current: int = 0
    # Listeners set by the MAVLink face: called as (seq) when an item is reached
    # and when the current item changes (MISSION_ITEM_REACHED, MISSION_CURRENT).
    on_reached: list = field(default_factory=list)
    on_current: list = field(default_factory=list)
    version: int = 0          # bumps on every change (flight logic re-plans)

    def items(self, kind: MissionType) -> list:
        return {MissionType.MISSION: self.mission, MissionType.FENCE: self.fence,
                MissionType.RALLY: self.rally}[MissionType(kind)]

    def replace(self, kind: MissionType, items: list) -> None:
        """Install a complete, validated list (a failed upload never calls this)."""
        kind = MissionType(kind)
        if kind is MissionType.MISSION:
            self.mission = list(items)
            self.set_current(0)
        elif kind is MissionType.FENCE:
            self.fence = list(items)
        else:
            self.rally = list(items)
        self.version += 1

    def set_current(self, seq: int) -> None:
        self.current = seq
        for cb in self.on_current:
            cb(seq)

    def reached(self, seq: int) -> None:
        for cb in self.on_reached:
            cb(seq)


Listener = Callable[..., None]
