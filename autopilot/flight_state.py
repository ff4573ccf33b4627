"""What the flight logic's parts hand each other: its phases and their transitions, the
estimate it flies on, the reference, the pilot's and the guided inputs, its constants and
what a step returns.

The phase changes only by one of these transitions; :func:`next_phase` looks the pair
(phase, event) up in :data:`TRANSITIONS` and raises :class:`PhaseError` for any other
pair, so a step that asks for a transition the diagram does not draw fails loudly
instead of leaving the vehicle in a phase nobody planned for::

    DISARMED ──arm───────────▶ ARMED          on the ground, motors off
    DISARMED ──start_in_air──▶ AIRBORNE       the app's start in the air (hold where it is)
    ARMED ──takeoff──────────▶ TAKEOFF        a TakeoffStep starts on the ground
    TAKEOFF ──at_altitude────▶ AIRBORNE       the takeoff's climb ended
    ARMED ──lift_off─────────▶ AIRBORNE       throttle up in an operator mode, or offboard
    ARMED ──land─────────────▶ LAND           a LandStep starts (on the ground too: it
    TAKEOFF ──land───────────▶ LAND           descends until touchdown is detected)
    AIRBORNE ──land──────────▶ LAND
    LAND ──resume────────────▶ AIRBORNE       a landing left for another step
    TAKEOFF ──touchdown──────▶ ARMED          landed (land detector, or the operator's
    AIRBORNE ──touchdown─────▶ ARMED          throttle down): motors off, the program
    LAND ──touchdown─────────▶ ARMED          goes on (auto-disarm)
    (any phase) ──disarm─────▶ DISARMED       a command, a failsafe or the auto-disarm

Phase is not the step: a Hold, a Path or an Offboard step flies in whatever phase it
finds (a Return started on the ground climbs in ARMED), and TAKEOFF lasts until the
takeoff's climb ends, whatever the program does meanwhile.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
import numpy as np

from .attitude import yaw_from_quat
from .control import Setpoint, yaw_frame


class Phase(enum.Enum):
    DISARMED = "disarmed"
    ARMED = "armed"              # on the ground, motors off
    TAKEOFF = "takeoff"
    AIRBORNE = "airborne"
    LAND = "land"


class PhaseEvent(enum.Enum):
    """The events of the phase diagram (the module docstring), named as it names them."""
    ARM = "arm"
    START_IN_AIR = "start_in_air"
    TAKEOFF = "takeoff"
    AT_ALTITUDE = "at_altitude"
    LIFT_OFF = "lift_off"
    LAND = "land"
    RESUME = "resume"
    TOUCHDOWN = "touchdown"
    DISARM = "disarm"


_P, _E = Phase, PhaseEvent
TRANSITIONS: dict[tuple[Phase, PhaseEvent], Phase] = {
    (_P.DISARMED, _E.ARM): _P.ARMED,
    (_P.DISARMED, _E.START_IN_AIR): _P.AIRBORNE,
    (_P.ARMED, _E.TAKEOFF): _P.TAKEOFF,
    (_P.TAKEOFF, _E.AT_ALTITUDE): _P.AIRBORNE,
    (_P.ARMED, _E.LIFT_OFF): _P.AIRBORNE,
    (_P.ARMED, _E.LAND): _P.LAND,
    (_P.TAKEOFF, _E.LAND): _P.LAND,
    (_P.AIRBORNE, _E.LAND): _P.LAND,
    (_P.LAND, _E.RESUME): _P.AIRBORNE,
    (_P.TAKEOFF, _E.TOUCHDOWN): _P.ARMED,
    (_P.AIRBORNE, _E.TOUCHDOWN): _P.ARMED,
    (_P.LAND, _E.TOUCHDOWN): _P.ARMED,
    **{(phase, _E.DISARM): _P.DISARMED for phase in Phase},
}
del _P, _E


class PhaseError(RuntimeError):
    """A transition the phase diagram does not draw: a defect of the flight logic."""


def next_phase(phase: Phase, event: PhaseEvent) -> Phase:
    """The phase ``event`` leads to from ``phase``; :class:`PhaseError` if the diagram has
    no such arrow."""
    try:
        return TRANSITIONS[(phase, event)]
    except KeyError:
        raise PhaseError(f"no transition {event.value!r} from phase {phase.name}") from None


@dataclass(frozen=True)
class FlightConstants:
    """Fixed design values of the flight logic: thresholds and rates chosen with the
    controller, not user parameters (those are :mod:`autopilot.flight_params`, read
    through ``FlightLogic.param("NAME")``)."""
    takeoff_alt_m: float = 2.5            # used when no altitude and no MIS_TAKEOFF_ALT
    touchdown_speed_m_s: float = 0.2      # |v| below this with the reference below ...
    touchdown_time_s: float = 1.0         # ... for this long: landed
    touchdown_gap_m: float = 0.3          # reference this far below the vehicle: blocked
    gear_height_m: float = 0.1            # CoM above the ground at rest (the landing gear)
    wp_slew_m_s2: float = 2.0             # working-point slew rate
    stick_tau_s: float = 0.08             # operator cyclic: first-order filter on r's tilt
    climb_slew_m_s2: float = 2.0          # operator/offboard climb-rate command slew
    settle_timeout_s: float = 10.0        # a stop point not reached in this long: go on
    rate_step_rad: float = 0.006          # R_ir change per frame above this (1.5 rad/s at
                                          # 250 Hz) is a step of the reference, not a rate
    feed_tilt_rate: bool = True           # ω_{r/i} of r's tilt changes too (FlightLogic._finish)


@dataclass
class VehicleState:
    """The estimate the controller flies on (NED from home, body FRD)."""
    t_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    q_ned_b: np.ndarray
    w_b: np.ndarray
    omega_rad_s: np.ndarray

    def sim_vector(self) -> np.ndarray:
        """The 18-entry state vector the design's mappings take."""
        return np.concatenate([self.p_ned, self.v_ned, self.q_ned_b, self.w_b,
                               self.omega_rad_s, [1.0]])

    @property
    def yaw_rad(self) -> float:
        q0, q1, q2, q3 = self.q_ned_b
        return yaw_from_quat(q0, q1, q2, q3)


@dataclass
class Reference:
    """The last commanded reference (NED): where the next step starts."""
    p_ned: np.ndarray
    v_ned: np.ndarray
    heading_rad: float = 0.0
    valid: bool = False          # horizontally meaningful (not after operator mode)


@dataclass
class Sticks:
    """Manual control, normalised: pitch/roll/yaw in [−1, 1] (+ = nose down / right /
    nose right), throttle in [0, 1] (0.5 centre); ``t_s`` when received (sim time)."""
    pitch: float = 0.0
    roll: float = 0.0
    throttle: float = 0.5
    yaw: float = 0.0
    t_s: float = -math.inf


@dataclass
class OffboardTarget:
    kind: str                                   # "posvel" or "attitude"
    p_ned: np.ndarray | None = None
    v_ned: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    q_ned_b: np.ndarray | None = None
    thrust: float = 0.5
    t_s: float = -math.inf


class StepOutput:
    """What a step's ``start`` or ``update`` hands the flight logic, which commits it:

    - ``setpoint``: this frame's setpoint, None for motors off (always None from ``start``);
    - ``ref``: the reference from now on (where the next frame, or the next step, starts);
    - ``event``: the phase transition the step asks for, None for none;
    - ``ground_z_ned``: where the ground was found (takeoff, lift-off, touchdown), None:
      unchanged.

    A new one each frame, filled in by the step that returns it (a ``__slots__`` class:
    one is made every frame, at a third of a NamedTuple's cost).
    """
    __slots__ = ("setpoint", "ref", "event", "ground_z_ned")

    def __init__(self, setpoint: Setpoint | None, ref: Reference,
                 event: PhaseEvent | None = None, ground_z_ned: float | None = None):
        self.setpoint = setpoint
        self.ref = ref
        self.event = event
        self.ground_z_ned = ground_z_ned


def tilted_frame(heading: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """R_ir = R3(ψ)ᵀ R2(pitch)ᵀ R1(roll)ᵀ (yaw, then pitch, then roll; + pitch = nose up)."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return yaw_frame(heading) @ Ry @ Rx
