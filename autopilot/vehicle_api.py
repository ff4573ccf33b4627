"""The contract between the MAVLink face (``autopilot/gcs``) and the vehicle.

The ground-station services never touch the controller directly.  What they
may ask of the vehicle is written down here as :class:`typing.Protocol` s, one
per concern, and nothing else:

=========================  ===========================================  ======================
Protocol                   what the face uses it for                    who reads it
=========================  ===========================================  ======================
:class:`VehicleStatus`     mode, arming, landed state, home, failsafe,  telemetry, heartbeat,
                           fence, pre-arm checks, the announcements     modes, face
:class:`VehicleCommands`   COMMAND_LONG/INT and the mode switches        face, modes
:class:`GuidedInputs`      MANUAL_CONTROL and the offboard setpoints     guided
:class:`MissionHost`       the :class:`MissionStore`, MISSION_CURRENT    missions, face
:class:`DatalinkReports`   the ground-station link as the face hears it  heartbeat
:class:`ParameterUser`     the face's parameter registry                 face
:class:`CommanderApi`      all of the above: the Commander               face
:class:`VehicleHost`       the Autopilot: sensors, estimate, outputs,    face, telemetry,
                           the HIL link and its listeners                router, guided
=========================  ===========================================  ======================

:class:`autopilot.commander.Commander` and :class:`autopilot.app.Autopilot`
satisfy them (``tests/gcs/test_vehicle_contracts.py`` checks every member
and signature, and the test doubles against the Protocol they stand in for),
so a renamed method fails that test instead of silently switching a feature
off.  The face receives the vehicle in its constructor and calls members of
these Protocols directly; it does not probe for optional ones.

The flight logic reads missions from the same :class:`MissionStore` and
reports progress back through it.  Flight modes are named by
:class:`FlightMode`; the MAVLink face maps them to the identity's encoding
(PX4 main/sub modes by default) and to the standard modes.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence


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


# --- what the face may ask of the vehicle ----------------------------------------------------
# Members are written as the Commander and the Autopilot define them; a read-only value
# is a property here (an implementation may use a plain attribute), a value the face
# writes is an attribute.

class ParameterSource(Protocol):
    """The parameter registry as the vehicle reads it (:class:`autopilot.gcs.params.ParamRegistry`)."""

    def get(self, name: str) -> Any:
        """The value of ``name`` (KeyError or None: not known here)."""

    def on_change(self, callback: Callable[[str, Any], None]) -> None:
        """Call ``callback(name, value)`` after every change of a value held here: the
        flight logic keeps the values it has read until then (:class:`ParamView`)."""


class VehicleStatus(Protocol):
    """The vehicle's status as telemetry, the heartbeat and the mode service report it."""

    mode: FlightMode                       # the current flight mode
    announcements: deque                   # (MAV_SEVERITY, text): the face drains it into STATUSTEXT
    battery_min_v: float                   # pre-arm bus voltage, written by the face (QS_ARM_VBAT_MIN)
    fence_enabled: bool                    # MAV_CMD_DO_FENCE_ENABLE's state (SYS_STATUS enabled bit)
    fence_breach: str | None               # the breach being acted on, None: inside

    @property
    def armed(self) -> bool: ...

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE."""

    @property
    def home(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_msl_m) of home, None before it is known."""

    @property
    def failsafe(self) -> bool:
        """A failsafe action is in force (HEARTBEAT system_status CRITICAL)."""

    @property
    def supported_modes(self) -> Sequence[FlightMode]:
        """The modes the vehicle can enter (AVAILABLE_MODES)."""

    def global_position(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_msl_m) of the estimate, None before home is known."""

    def prearm_failures(self) -> list[str]:
        """Every reason arming would be refused now (empty: it would pass)."""


class VehicleCommands(Protocol):
    """Commands from the ground (COMMAND_LONG/INT, SET_MODE); each answers an Outcome."""

    def arm(self, force: bool = False) -> Outcome: ...

    def disarm(self, force: bool = False) -> Outcome: ...

    def takeoff(self, alt_m: float | None = None) -> Outcome:
        """Climb to ``alt_m`` above the ground (None: MIS_TAKEOFF_ALT)."""

    def land(self) -> Outcome: ...

    def hold(self) -> Outcome: ...

    def set_mode(self, mode: FlightMode) -> Outcome:
        """Enter ``mode``; every :class:`FlightMode` in ``supported_modes`` is handled here."""

    def start_mission(self, first: int | None = None) -> Outcome: ...

    def return_to_launch(self) -> Outcome: ...

    def change_speed(self, speed_m_s: float | None) -> Outcome:
        """MAV_CMD_DO_CHANGE_SPEED (None: back to the default cruise speed)."""

    def set_home(self, lat_deg: float | None = None, lon_deg: float | None = None,
                 alt_m: float | None = None) -> Outcome:
        """MAV_CMD_DO_SET_HOME (None: where the vehicle is)."""

    def fence_enable(self, enabled: bool) -> Outcome: ...

    def reposition(self, lat_deg: float, lon_deg: float, alt_m: float,
                   yaw: float | None = None, relative_alt: bool = False) -> Outcome:
        """MAV_CMD_DO_REPOSITION (NaN keeps the current coordinate)."""


class GuidedInputs(Protocol):
    """Sticks and offboard setpoints, decoded at the wire (:mod:`autopilot.gcs.guided`)."""

    def manual_control(self, x: float, y: float, z: float, r: float) -> Outcome:
        """MANUAL_CONTROL's axes as sent (x, y, r in [-1000, 1000], z 0..1000)."""

    def set_position_target(self, p_ned=None, v_ned=None, yaw: float | None = None,
                            yaw_rate: float | None = None) -> Outcome:
        """NED from home, m, m/s, rad, rad/s; None for what the type mask ignores."""

    def set_global_position_target(self, lat_deg: float, lon_deg: float, alt_m: float,
                                   v_ned=None, yaw: float | None = None,
                                   yaw_rate: float | None = None,
                                   relative_alt: bool = True) -> Outcome: ...

    def set_attitude_target(self, q, body_rates=None, thrust: float = 0.5) -> Outcome: ...


class MissionHost(Protocol):
    """The mission lists the face transfers and the progress it reports."""

    missions: MissionStore

    def mission_state(self) -> tuple[int, int]:
        """(MISSION_STATE, mission mode) for MISSION_CURRENT."""


class DatalinkReports(Protocol):
    """The ground-station link as the face hears it (:mod:`autopilot.gcs.heartbeat`)."""

    def gcs_link(self, seen: bool, lost: bool = False, keepalive: bool = False) -> None:
        """``seen``: a GCS heartbeat (with ``keepalive``: the link still alive on the wall
        clock); ``lost``: the face judged the link lost.  The vehicle's failsafes act."""


class ParameterUser(Protocol):
    """The vehicle reads its user parameters from the face's registry."""

    def use_parameters(self, registry: ParameterSource) -> None:
        """Read parameters from ``registry`` from now on.  Not a constructor argument:
        the face builds the registry (its file, its link counters) after the vehicle."""


class CommanderApi(VehicleStatus, VehicleCommands, GuidedInputs, MissionHost, DatalinkReports,
                   ParameterUser, Protocol):
    """Everything the MAVLink face asks of the Commander."""


class EstimatedState(Protocol):
    """The state estimate the face reports (:class:`autopilot.flight.VehicleState`)."""

    t_s: float
    p_ned: Any                             # m, NED from the origin (3,)
    v_ned: Any                             # m/s (3,)
    q_ned_b: Any                           # body FRD to NED, scalar first (4,)
    w_b: Any                               # rad/s, body FRD (3,)


class EstimateSource(Protocol):
    def ready(self) -> bool:
        """The estimate is usable (converged)."""


class SensorFailureReport(Protocol):
    def failed(self, sensor: str) -> bool:
        """``sensor`` ("accel", "gyro", "mag", "baro", "gps") is failed in the plant."""


class HilSender(Protocol):
    """The autopilot's HIL socket: the face sends to the plant through it."""

    def send(self, msg, addr) -> bytes: ...

    def sendto(self, data: bytes, addr) -> None: ...


class HilListener(Protocol):
    """A listener on the HIL link (:meth:`VehicleHost.add_hil_listener`)."""

    def accepts(self, addr) -> bool:
        """False: the datagram from ``addr`` is dropped before the autopilot sees it."""

    def on_hil(self, msgs: list) -> None:
        """The datagram's messages, after the autopilot has handled them."""


class VehicleHost(Protocol):
    """The Autopilot as the face sees it."""

    system_id: int
    commander: CommanderApi
    notices: list                          # start-up problems the user must see (str)
    plant_addr: tuple
    hil: HilSender
    state: EstimatedState | None           # the last control step's estimate
    source: EstimateSource
    use_truth: bool                        # the estimate is the plant's truth (ODOMETRY)
    last_frame_us: int                     # plant time of the last frame (-1: none yet)
    frames: int
    sensor_gaps: int
    v_bus: float                           # V
    battery_fraction: float | None         # the fuel gauge's charge, 0..1
    sensor_failures: SensorFailureReport
    omega: Any                             # rotor speeds, rad/s (4,)
    u: Any                                 # the last motor voltages, V (4,)

    def degraded(self) -> bool:
        """Just after a sensor gap (SYS_STATUS reports AHRS and controls unhealthy)."""

    def home(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_msl_m) of the NED origin, once known."""

    def add_hil_listener(self, listener: HilListener) -> None: ...
