"""The Commander: the one door through which the MAVLink face commands the vehicle.

It owns the flight mode, the pre-arm checks, the failsafes and the
announcements (STATUSTEXT); it drives :class:`autopilot.flight.FlightLogic`
with programs of steps (a mission, a return, a hold, ...) and reports the
vehicle's status (mode, armed, landed state, home) for the telemetry
services.  All times are the plant's simulated time (the last frame's).

Modes and what flies them::

    HOLD      brake, hover on the spot (paper §4.1)         HoldStep
    ALTITUDE  operator mode: sticks set r (paper §4.2)       OperatorStep
    POSITION  operator mode; cyclic released: brake, hover   OperatorStep(position)
    MISSION   automatic mode: the mission (paper §4.3)       MissionRunner.program
    RETURN    climb to RTL_RETURN_ALT, fly home, land        mission.return_steps
    LAND      descend, touchdown, auto-disarm                LandStep
    TAKEOFF   vertical climb, then HOLD                      TakeoffStep
    OFFBOARD  guided setpoints; setpoint loss → HOLD         OffboardStep

Every method the MAVLink face calls returns an :class:`Outcome`; a refusal
carries its reason, which is also announced.  What the face may call and read
is :class:`autopilot.vehicle_api.CommanderApi` (checked member by member by
``tests/gcs/test_vehicle_contracts.py``).

Its size (about 750 lines) is that whole surface: every command's admission rule
(when it is refused and why) sits here, side by side, so that one file says what the
vehicle accepts in each state.  What the rules rely on lives in its own module: the
datalink state machine (:mod:`.datalink`), the failsafes (:mod:`.failsafe`), the
geofence (:mod:`.geofence`), missions and Return (:mod:`.mission`), the flight logic
and its steps (:mod:`.flight`).
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from .datalink import DatalinkWatch
from .failsafe import Action, FailsafeInputs, FailsafeMonitor, nav_action
from .flight import (HoldStep, LandStep, OffboardStep, OffboardTarget, OperatorStep, Phase,
                     Sticks, FollowStep)
from .flight_params import ParamView
from .geo import EARTH_RADIUS_M, global_from_ned, ned_from_global
from .geofence import FenceError, Geofence
from .mission import MissionError, MissionRunner, return_steps, validate
from .trajectory import Trajectory, change_distance, plan_profile, polyline_path
from .vehicle_api import ACCEPTED, FlightMode, MissionStore, Outcome, Result

log = logging.getLogger(__name__)

__all__ = ["Commander", "EARTH_RADIUS_M"]

# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)
# MAV_SEVERITY
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6

OPERATOR_MODES = (FlightMode.ALTITUDE, FlightMode.POSITION)


class Commander:
    """Mode management, commands and failsafes on top of an :class:`autopilot.app.Autopilot`."""

    def __init__(self, autopilot, params: ParamView | None = None):
        """``params``: the user parameters, the same view the flight logic reads (default:
        ``autopilot.flight.param``); the MAVLink face installs its registry behind it with
        :meth:`use_parameters`."""
        self.ap = autopilot
        self.flight = autopilot.flight
        self.missions = MissionStore()
        self._params = params if params is not None else autopilot.flight.param
        self.mode = FlightMode.HOLD
        self.announcements: deque = deque(maxlen=64)     # (severity, text)
        self.origin = None                # (lat_deg, lon_deg, alt_m) of the NED origin
        self.battery_min_v = 10.5       # pre-arm: bus voltage
        self.runner = MissionRunner(self.missions, lambda: self.origin, self.announce, self.param)
        self.failsafes = FailsafeMonitor(self.param)
        self.failsafe_action = Action.NONE     # the active failsafe's (until the pilot acts)
        self.datalink = DatalinkWatch()      # the GCS heartbeat link (PX4's dataLinkCheck)
        self._takeoff_alt_m: float | None = None   # TAKEOFF mode chosen disarmed: its altitude
        self._ground_armed_since: float | None = None   # COM_DISARM_PRFLT's timer
        self.fence_enabled = True
        self._fence: Geofence | None = None
        self._fence_key = None
        self.fence_breach: str | None = None
        self._mission_list = self.missions.mission

    # --- parameters -------------------------------------------------------------------------
    @property
    def params(self):
        """The parameter registry (MAVLink face); ``get(name)``; None: defaults."""
        return self._params.registry

    def use_parameters(self, registry) -> None:
        """Read the user parameters from ``registry`` (the MAVLink face's, which it builds
        after the vehicle), for the Commander and the flight logic alike."""
        self._params.use_registry(registry)

    def param(self, name: str) -> float:
        return self._params.get(name)

    def set_param_override(self, name: str, value: float) -> None:
        """Tests and scenarios: a value that wins over the registry."""
        self._params.override(name, value)        # KeyError for an unknown name

    # --- announcements -------------------------------------------------------------------
    def announce(self, severity: int, text: str) -> None:
        self.announcements.append((severity, text))
        log.info("%s", text)

    def refuse(self, text: str, result: Result = Result.DENIED) -> Outcome:
        self.announce(SEV_CRITICAL if "Arming" in text else SEV_WARNING, text)
        return Outcome(result, text)

    # --- status ---------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.flight.armed

    @property
    def state(self):
        return self.ap.state

    def now(self) -> float:
        st = self.ap.state
        return st.t_s if st is not None else self.flight.t_s

    @property
    def landed_state(self) -> int:
        phase = self.flight.phase
        if phase in (Phase.DISARMED, Phase.ARMED):
            return LANDED_ON_GROUND
        if phase is Phase.TAKEOFF:
            return LANDED_TAKEOFF
        if phase is Phase.LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    @property
    def in_air(self) -> bool:
        return self.flight.in_air

    # the modes this Commander can enter (the MAVLink face's AVAILABLE_MODES)
    supported_modes = tuple(FlightMode)

    @property
    def gcs_seen(self) -> bool:
        return self.datalink.seen

    @property
    def gcs_lost(self) -> bool:
        return self.datalink.lost

    @property
    def failsafe(self) -> bool:
        """A failsafe action is in force (HEARTBEAT system status CRITICAL)."""
        return self.failsafe_action > Action.WARN

    def mission_state(self) -> tuple[int, int]:
        """(MISSION_STATE, mission mode) for MISSION_CURRENT: mode 1 in MISSION, 2 suspended."""
        n = len(self.missions.mission)
        if n == 0:
            return 1, 0                                   # MISSION_STATE_NO_MISSION
        if self.runner.finished:
            return 5, 1 if self.mode is FlightMode.MISSION else 2   # COMPLETE
        if self.mode is FlightMode.MISSION and self.armed:
            return 3, 1                                   # ACTIVE
        if self.runner.started:
            return 4, 2                                   # PAUSED
        return 2, 2                                       # NOT_STARTED

    def change_speed(self, speed_m_s: float | None) -> Outcome:
        """MAV_CMD_DO_CHANGE_SPEED (ground speed): the cruise speed of the trajectories
        planned from now on (the current segment keeps its profile); None: back to
        MPC_XY_CRUISE."""
        if speed_m_s is not None:
            if not (math.isfinite(speed_m_s) and speed_m_s > 0):
                return Outcome(Result.DENIED, f"speed {speed_m_s!r} m/s must be positive")
            cap = self.param("MPC_XY_VEL_MAX")
            if speed_m_s > cap:
                self.announce(SEV_WARNING, f"Speed {speed_m_s:g} m/s capped at {cap:g} m/s "
                                           f"(MPC_XY_VEL_MAX, the gain schedule's grid)")
        self.runner.cruise = speed_m_s
        return ACCEPTED

    def set_home(self, lat_deg: float | None = None, lon_deg: float | None = None,
                 alt_m: float | None = None) -> Outcome:
        """MAV_CMD_DO_SET_HOME: the point Return flies to and lands on (None: here).
        A manual home stays across arming (as PX4's); the NED origin does not move."""
        st = self.state
        if lat_deg is None:
            if st is None:
                return Outcome(Result.TEMPORARILY_REJECTED, "no position yet")
            p = st.p_ned.copy()
        else:
            if self.origin is None:
                return Outcome(Result.TEMPORARILY_REJECTED, "home not known yet")
            if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_m)):
                return Outcome(Result.DENIED, "set home: position must be finite")
            p = ned_from_global(lat_deg, lon_deg, alt_m, self.origin)
        self.flight.set_home(p)
        self.announce(SEV_INFO, "Home set")
        return ACCEPTED

    @property
    def home(self):
        """(lat, lon, alt MSL) of home, or None before the origin is known: where the
        vehicle was armed, or what DO_SET_HOME set (kept across arming).  Return lands
        there; HOME_POSITION reports it and ``relative_alt`` is measured from it.  It is
        not the NED origin (``origin``), which stays where the estimator put it."""
        if self.origin is None:
            return None
        return global_from_ned(self.flight.home_ned, self.origin)

    def on_ground(self) -> bool:
        st = self.state
        if st is None:
            return True
        return self.landed_state == LANDED_ON_GROUND or (
            abs(st.v_ned[2]) < 0.3 and st.p_ned[2] > self.flight.ground_z_ned - 0.3)

    def global_position(self):
        """(lat_deg, lon_deg, alt_msl_m) of the estimate, or None before home is known."""
        st = self.state
        if st is None or self.origin is None:
            return None
        return global_from_ned(st.p_ned, self.origin)

    # --- pre-arm -------------------------------------------------------------------------------
    def prearm_failures(self) -> list[str]:
        """Every reason the vehicle may not arm now (each becomes a STATUSTEXT)."""
        reasons = []
        ap = self.ap
        if ap.state is None or not ap.source.ready():
            reasons += ap.source.health_reasons() or ["estimator not converged"]
        if ap.v_bus < self.battery_min_v:
            reasons.append(f"battery {ap.v_bus:.2f} V below {self.battery_min_v:.2f} V")
        frac = ap.battery_fraction
        need = max(self.param("COM_ARM_BAT_MIN"), self.param("BAT_LOW_THR"))
        if frac is not None and frac < need:
            reasons.append(f"battery {frac:.0%} below {need:.0%}")
        st = ap.state
        if st is not None and (np.linalg.norm(st.v_ned) > 0.5 or np.linalg.norm(st.w_b) > 0.5):
            reasons.append("vehicle is moving")
        if np.max(np.abs(ap.omega)) > 50.0:
            reasons.append("rotors are turning: not on the ground")
        fix = ap.gps_fix_type
        if fix is not None and fix < 3:
            reasons.append(f"no 3D GPS fix (fix type {fix})")
        if st is not None and self.fence_enabled:
            why = self._fence_check(st.p_ned)
            if why:
                reasons.append(f"outside the geofence ({why})")
        if self.failsafes.active("battery_critical"):
            reasons.append("battery critical")
        if self.mode is FlightMode.MISSION:
            try:
                validate(self.missions.mission, self.origin)
            except MissionError as exc:
                reasons.append(f"mission: {exc}")
        if self.mode in OPERATOR_MODES and not self._sticks_fresh():
            reasons.append("no manual control input")
        return reasons

    # --- commands (the MAVLink face) -------------------------------------------------------------
    def arm(self, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        if not force:
            failures = self.prearm_failures()
            if failures:
                for reason in failures:
                    self.announce(SEV_CRITICAL, f"Arming denied: {reason}")
                return Outcome(Result.DENIED, f"Arming denied: {failures[0]}")
        if self.state is None:
            return self.refuse("Arming denied: no state estimate", Result.TEMPORARILY_REJECTED)
        self.flight.arm(self.state)
        self.failsafe_action = Action.NONE
        self.announce(SEV_INFO, "Armed")
        self._datalink_on_arm()
        # arming in a mode that flies from the ground starts it (PX4: mission on arm)
        if self.mode is FlightMode.MISSION:
            self._start_mission_program()
        elif self.mode in OPERATOR_MODES:
            self.flight.run([OperatorStep(self.mode is FlightMode.POSITION)], self.mode.value)
        elif self.mode is FlightMode.OFFBOARD and self._offboard_fresh():
            self.flight.run([OffboardStep()], "offboard")
        elif self.mode is FlightMode.TAKEOFF:
            # PX4: arming in Takeoff mode takes off (the mode was chosen while disarmed)
            self.flight.takeoff(self.state, self._takeoff_alt_m
                                if self._takeoff_alt_m is not None
                                else self.param("MIS_TAKEOFF_ALT"))
        return ACCEPTED

    def disarm(self, force: bool = False) -> Outcome:
        if not self.armed:
            return ACCEPTED
        if not force and not self.on_ground():
            return self.refuse("Disarm denied: vehicle in the air (use force)")
        self.flight.disarm()
        self.ap.controller.reset()
        self.failsafe_action = Action.NONE      # on the ground: no failsafe left acting
        self.announce(SEV_INFO, "Disarmed")
        return ACCEPTED

    def takeoff(self, alt_m: float | None = None) -> Outcome:
        if alt_m is not None and math.isnan(alt_m):
            alt_m = None
        if alt_m is not None and not (math.isfinite(alt_m) and 0.5 <= alt_m <= 500.0):
            return self.refuse(f"Takeoff denied: altitude {alt_m!r} m outside [0.5, 500]")
        if self.armed and not self.on_ground():
            return self.refuse("Takeoff denied: already flying")
        alt = self.param("MIS_TAKEOFF_ALT") if alt_m is None else alt_m
        if not self.armed:
            # PX4: NAV_TAKEOFF (or the Takeoff mode) does not arm; it selects Takeoff and
            # the vehicle climbs when it is armed
            self._user()
            self._takeoff_alt_m = alt
            self.set_mode_name(FlightMode.TAKEOFF)
            self.announce(SEV_INFO, f"Takeoff to {alt:g} m when armed")
            return ACCEPTED
        self._user()
        self.flight.takeoff(self.state, alt)
        self.set_mode_name(FlightMode.TAKEOFF)
        return ACCEPTED

    def land(self) -> Outcome:
        if not self.armed or not self.in_air:
            return self.refuse("Land denied: not flying")
        self._user()
        self._land()
        return ACCEPTED

    def hold(self) -> Outcome:
        self._user()
        self._hold()
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> Outcome:
        """Switch flight mode (the MAVLink face decodes the identity's encoding)."""
        mode = FlightMode(mode)
        if mode is FlightMode.HOLD:
            return self.hold()
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.TAKEOFF:
            return self.takeoff()
        if mode is FlightMode.MISSION:
            return self.start_mission()
        if mode is FlightMode.RETURN:
            return self.return_to_launch()
        if mode in OPERATOR_MODES:
            if not self._sticks_fresh():
                return self.refuse(f"Mode {mode.value} denied: no manual control input")
            self._user()
            if self.armed:
                self.flight.run([OperatorStep(mode is FlightMode.POSITION)], mode.value)
            self.set_mode_name(mode)
            return ACCEPTED
        if mode is FlightMode.OFFBOARD:
            if not self._offboard_fresh():
                return self.refuse("Mode offboard denied: no offboard setpoints")
            self._user()
            if self.armed:
                self.flight.run([OffboardStep()], "offboard")
            self.set_mode_name(mode)
            return ACCEPTED
        return Outcome(Result.UNSUPPORTED, f"mode {mode.value} not available")

    def start_mission(self, first: int | None = None) -> Outcome:
        """MISSION mode from item ``first`` (default: the current one)."""
        items = self.missions.mission
        if items is not self._mission_list:         # uploaded since: a fresh start
            self._mission_list = items
            self.runner.reset()
        try:
            validate(items, self.origin)
        except MissionError as exc:
            return self.refuse(f"Mission denied: {exc}")
        if first is not None:
            if not (0 <= int(first) < len(items)):
                return self.refuse(f"Mission denied: item {first} outside 0..{len(items) - 1}")
            self.missions.set_current(int(first))
        if self.missions.current >= len(items):
            self.runner.reset()
            self.missions.set_current(0)
        self._user()
        self.set_mode_name(FlightMode.MISSION)
        if self.armed:
            self._start_mission_program()
        return ACCEPTED

    def pause_mission(self) -> Outcome:
        """Hold where it is; MISSION (or start_mission) resumes from the current item."""
        return self.hold()

    def return_to_launch(self) -> Outcome:
        if not self.armed or not self.in_air:
            return self.refuse("Return denied: not flying")
        self._user()
        self._return()
        return ACCEPTED

    def manual_control(self, x: float, y: float, z: float, r: float) -> Outcome:
        """MANUAL_CONTROL axes, ±1000: x pitch (+ forward), y roll (+ right), z thrust 0..1000
        (500 centre: hold height), r yaw (+ right)."""
        vals = (x, y, z, r)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            return Outcome(Result.DENIED, "manual control: axes must be finite")
        c = lambda v, lo=-1.0: min(max(v / 1000.0, lo), 1.0)   # noqa: E731
        self.flight.sticks = Sticks(c(x), c(y), c(z, 0.0), c(r), self.now())
        return ACCEPTED

    def set_position_target(self, p_ned=None, v_ned=None, yaw: float | None = None,
                            yaw_rate: float | None = None) -> Outcome:
        """Guided target (SET_POSITION_TARGET_LOCAL_NED): position and/or velocity (NED from
        home, m and m/s), yaw (rad) or yaw rate (rad/s); None = not given."""
        try:
            p = None if p_ned is None else _finite3(p_ned)
            v = None if v_ned is None else _finite3(v_ned)
        except ValueError as exc:
            return Outcome(Result.DENIED, str(exc))
        yaw = None if yaw is None or not math.isfinite(yaw) else float(yaw)
        yaw_rate = None if yaw_rate is None or not math.isfinite(yaw_rate) else float(yaw_rate)
        if p is None and v is None and yaw is None and yaw_rate is None:
            return Outcome(Result.DENIED, "offboard: empty setpoint")
        self.flight.offboard = OffboardTarget("posvel", p, v, yaw, yaw_rate, t_s=self.now())
        return ACCEPTED

    def set_global_position_target(self, lat_deg: float, lon_deg: float, alt_m: float,
                                   v_ned=None, yaw: float | None = None,
                                   yaw_rate: float | None = None,
                                   relative_alt: bool = True) -> Outcome:
        """SET_POSITION_TARGET_GLOBAL_INT: ``alt_m`` above home (``relative_alt``) or MSL."""
        if self.origin is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "offboard: home not known yet")
        if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_m)):
            return Outcome(Result.DENIED, "offboard: position must be finite")
        alt_msl = self.home[2] + alt_m if relative_alt else alt_m
        return self.set_position_target(ned_from_global(lat_deg, lon_deg, alt_msl, self.origin),
                                        v_ned, yaw, yaw_rate)

    def set_attitude_target(self, q, body_rates=None, thrust: float = 0.5) -> Outcome:
        """SET_ATTITUDE_TARGET: r's attitude ``q`` (NED, scalar first) and a thrust in [0, 1]
        that sets the climb rate (0.5 holds height by the z integral, 1 full climb);
        the body rates are not used (the LQR aligns b with r)."""
        try:
            q = np.asarray(q, float).reshape(4)
        except ValueError:
            return Outcome(Result.DENIED, "attitude target: q must have 4 entries")
        n = float(np.linalg.norm(q))
        if not (np.all(np.isfinite(q)) and n > 0.5) or not math.isfinite(thrust):
            return Outcome(Result.DENIED, "attitude target: q and thrust must be finite")
        q = q / n
        # E123 is singular at ±90° pitch: refuse tilts beyond 45°
        tilt = math.degrees(math.acos(min(1.0, abs(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)))))
        if tilt > 45.0:
            return Outcome(Result.DENIED, f"attitude target: tilt {tilt:.0f} deg beyond 45")
        self.flight.offboard = OffboardTarget("attitude", q_ned_b=q, thrust=float(thrust),
                                              t_s=self.now())
        return ACCEPTED

    def reposition(self, lat_deg: float, lon_deg: float, alt_m: float,
                   yaw: float | None = None, relative_alt: bool = False) -> Outcome:
        """MAV_CMD_DO_REPOSITION: fly there and hold (NaN keeps the current coordinate;
        ``alt_m`` MSL unless ``relative_alt``; ``yaw`` rad)."""
        if not self.armed or not self.in_air:
            return self.refuse("Reposition denied: not flying")
        if self.origin is None:
            return self.refuse("Reposition denied: home not known", Result.TEMPORARILY_REJECTED)
        st = self.state
        cur = global_from_ned(st.p_ned, self.origin)
        lat = lat_deg if math.isfinite(lat_deg) else cur[0]
        lon = lon_deg if math.isfinite(lon_deg) else cur[1]
        alt = (self.home[2] + alt_m if relative_alt else alt_m) if math.isfinite(alt_m) else cur[2]
        target = ned_from_global(lat, lon, alt, self.origin)
        heading = yaw if yaw is not None and math.isfinite(yaw) else None
        self._user()

        def build(fl, p0, psi, t0):
            if np.linalg.norm(target - p0) < 0.05:
                return None
            path, _, _ = polyline_path([p0, target])
            # DO_CHANGE_SPEED's ground speed applies to the repositions after it too
            zones = path.zones(fl.caps(cruise=self.runner.cruise))
            return Trajectory(path, plan_profile(zones, fl.limits()), t0, psi, zones)

        self.flight.run([FollowStep(build, "reposition", acc_rad_m=0.5),
                         HoldStep(heading_rad=heading)], "reposition")
        self.set_mode_name(FlightMode.HOLD)
        return ACCEPTED

    def gcs_link(self, seen: bool, lost: bool = False, keepalive: bool = False) -> None:
        """The MAVLink face reports the ground-station link: ``seen=True`` on every GCS
        heartbeat (the commander times COM_DL_LOSS_T on the plant's clock; only a
        heartbeat regains a lost link), ``keepalive=True`` with it while the face still
        hears the link on the wall clock, ``lost=True`` when the face has itself judged
        the link lost."""
        dl = self.datalink
        if seen and keepalive:
            dl.keepalive(self.now())
        elif seen and dl.heartbeat(self.now()):
            self.announce(SEV_INFO, "Ground station link regained")
        if lost and dl.report_lost():
            self._datalink_lost_announce()

    def _datalink_lost_announce(self) -> None:
        # the failsafe (in the air) announces its action; on the ground only the state
        if not (self.armed and self.in_air):
            self.announce(SEV_WARNING, "Ground station link lost (on the ground: no action)")

    def _datalink_on_arm(self) -> None:
        """Arming is allowed without a ground station, and says so.  A link that was lost
        on the ground is forgotten: this flight's datalink failsafe watches only a ground
        station heard from now on (a GCS that came and went before is not a loss)."""
        dl = self.datalink
        if dl.seen and not dl.lost:
            return
        if dl.lost:
            dl.forget()
        act = nav_action(self.param("NAV_DLL_ACT"))
        self.announce(SEV_WARNING if act is not Action.NONE else SEV_INFO,
                      "Armed without a ground station link: the datalink failsafe "
                      f"(NAV_DLL_ACT {act.name.lower()}) watches a ground station from its "
                      "first heartbeat")

    def fence_enable(self, enabled: bool) -> Outcome:
        """MAV_CMD_DO_FENCE_ENABLE."""
        self.fence_enabled = bool(enabled)
        self.announce(SEV_INFO, f"Geofence {'enabled' if enabled else 'disabled'}")
        return ACCEPTED

    def set_mode_name(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.announce(SEV_INFO, f"Mode: {mode.value}")

    # --- internals: modes --------------------------------------------------------------------
    def _user(self) -> None:
        """A pilot's command: the active failsafe gives way."""
        self.failsafe_action = Action.NONE

    def _hold(self) -> None:
        if self.armed and self.in_air:
            self.flight.run([HoldStep()], "hold")
        elif self.armed:
            self.flight.run([], "hold")             # on the ground: stop whatever was to fly
        self.set_mode_name(FlightMode.HOLD)

    def _land(self, blind: bool = False) -> None:
        self.flight.run([LandStep(blind=blind)], "land")
        self.set_mode_name(FlightMode.LAND)

    def _return(self, direct: bool = False) -> None:
        self.flight.run(return_steps(self.flight, self.param, direct=direct), "return")
        self.set_mode_name(FlightMode.RETURN)

    def _start_mission_program(self) -> None:
        self._mission_list = self.missions.mission
        self.flight.run(self.runner.program(self.flight), "mission")

    def _sticks_fresh(self) -> bool:
        s = self.flight.sticks
        return s is not None and self.now() - s.t_s <= self.param("COM_RC_LOSS_T")

    def _offboard_fresh(self) -> bool:
        o = self.flight.offboard
        return o is not None and self.now() - o.t_s <= self.param("COM_OF_LOSS_T")

    def _fence_check(self, p_ned) -> str | None:
        key = (self.missions.version, self.origin)
        if key != self._fence_key:
            self._fence_key = key
            try:
                self._fence = Geofence.from_items(self.missions.fence, self.origin) \
                    if self.missions.fence else Geofence()
            except FenceError as exc:
                self.announce(SEV_WARNING, f"Geofence ignored: {exc}")
                self._fence = Geofence()
        return self._fence.breach(p_ned, self.param("GF_MAX_HOR_DIST"),
                                  self.param("GF_MAX_VER_DIST"), self.flight.home_ned)

    # reaction time allowed between the breach prediction and the brake's start: one
    # 10 Hz telemetry period of margin over the one-frame failsafe latency
    FENCE_REACTION_S = 0.1

    def _fence_predict(self, st) -> str | None:
        """The fence check on where the vehicle would stop: the position plus the
        jerk-limited stopping distance along the horizontal velocity (MPC_ACC_HOR,
        MPC_JERK_AUTO, the brake's profile) and FENCE_REACTION_S of flight, so the action
        starts before the boundary and the vehicle stops near it instead of beyond."""
        why = self._fence_check(st.p_ned)
        if why is not None or not (self.armed and self.in_air):
            return why
        if self._fence.empty and self.param("GF_MAX_HOR_DIST") <= 0.0:
            return None          # the stop point differs only horizontally: nothing to cross
        vn, ve = np.asarray(st.v_ned, float).tolist()[:2]
        speed = math.hypot(vn, ve)
        if speed < 0.1:
            return None
        d = change_distance(speed, 0.0, self.flight.limits()) + speed * self.FENCE_REACTION_S
        pn, pe, pd = np.asarray(st.p_ned, float).tolist()
        ahead = self._fence_check((pn + vn / speed * d, pe + ve / speed * d, pd))
        return None if ahead is None else f"{ahead} within the stopping distance {d:.1f} m"

    def _apply_failsafe(self, fired) -> None:
        act = fired.action
        self.announce(SEV_CRITICAL if act >= Action.RETURN else SEV_WARNING, fired.text)
        if act is Action.WARN or act is Action.NONE:
            return
        if act <= self.failsafe_action:
            log.info("failsafe %s: %s already active", fired.name, self.failsafe_action.name)
            return
        if act in (Action.HOLD, Action.RETURN) and self.flight.phase is Phase.LAND:
            log.info("failsafe %s: already landing", fired.name)     # landing beats both
            return
        self.failsafe_action = act
        if act is Action.HOLD:
            self._hold()
        elif act is Action.RETURN:
            self._return(direct=fired.name == "geofence")
        elif act is Action.LAND:
            self._land()
        elif act is Action.LAND_BLIND:
            self._land(blind=True)
        elif act is Action.TERMINATE:
            self.flight.disarm()
            self.ap.controller.reset()
            self.announce(SEV_CRITICAL, "Flight terminated: motors off")

    def _disarm_preflight(self, t: float) -> None:
        """COM_DISARM_PRFLT (PX4's meaning): armed on the ground this long without taking
        off: disarm.  The timer runs while the flight logic is armed and on the ground with
        nothing to fly (Phase.ARMED); a takeoff, a mission or an operator mode stops it."""
        if self.flight.phase is not Phase.ARMED:
            self._ground_armed_since = None
            return
        if self._ground_armed_since is None:
            self._ground_armed_since = t
            return
        limit = self.param("COM_DISARM_PRFLT")
        if limit > 0 and t - self._ground_armed_since >= limit:
            self.flight.disarm()
            self.ap.controller.reset()
            self._ground_armed_since = None
            self.announce(SEV_INFO, f"Disarmed: no takeoff within {limit:g} s of arming "
                                    "(COM_DISARM_PRFLT)")

    def sensor_gap(self, gap_s: float, estimate_ok: bool) -> None:
        """Sensor frames were missing for ``gap_s`` (the autopilot saw a time step): said
        at once; in the air, Hold on a good estimate, else descend in place without
        position feedback.  A more severe failsafe already in force stays."""
        if not (self.armed and self.in_air):
            self.announce(SEV_WARNING, f"Sensor frames missing for {gap_s:.2f} s")
            return
        act = Action.HOLD if estimate_ok else Action.LAND_BLIND
        what = "holding" if estimate_ok else "no good estimate, descending"
        self.announce(SEV_CRITICAL, f"Sensor frames missing for {gap_s:.2f} s: {what}")
        # what the integrators learnt before the gap (wind, the hold's ∫p) says nothing of
        # a vehicle that fell meanwhile: they start empty (a 3 s gap: ∫z wound up over a
        # 13 m fall and the hold overshot the climb back)
        self.ap.controller.reset()
        if act <= self.failsafe_action:
            return
        self.failsafe_action = act
        if act is Action.HOLD:
            self._hold()
        else:
            self._land(blind=True)

    # disarmed on the ground, home follows a vehicle carried farther than this (PX4 moves
    # it beyond twice the position accuracy: eph ≈ 0.6 m, epv ≈ 0.3 m with the default GPS)
    HOME_FOLLOW_XY_M = 1.0
    HOME_FOLLOW_Z_M = 0.5

    def _home_follows_on_the_ground(self) -> None:
        fl, st = self.flight, self.state
        if self.origin is None or st is None or self.armed or fl.home_manual:
            return
        if self.landed_state != LANDED_ON_GROUND:
            return
        d = np.asarray(st.p_ned, float) - fl.home_ned
        if math.hypot(d[0], d[1]) > self.HOME_FOLLOW_XY_M or abs(d[2]) > self.HOME_FOLLOW_Z_M:
            fl.stand_at(st.p_ned)

    # --- per frame ---------------------------------------------------------------------------
    def update(self) -> None:
        """Called after every control step: events of the flight logic, failsafes."""
        if self.origin is None:
            self.origin = self.ap.home()
            st = self.state
            if self.origin is not None and st is not None and not self.armed:
                self.flight.stand_at(st.p_ned)      # home where the vehicle stands (PX4)
        self._home_follows_on_the_ground()
        fl = self.flight
        # events from the steps
        while fl.events:
            _, name = fl.events.popleft()
            if name == "takeoff_done" and self.mode is FlightMode.TAKEOFF:
                self.set_mode_name(FlightMode.HOLD)
            elif name == "landed":
                self.announce(SEV_INFO, "Landed")
            elif name == "auto_disarmed":
                self.ap.controller.reset()
                if self.failsafe_action is not Action.TERMINATE:
                    self.failsafe_action = Action.NONE   # landed: HEARTBEAT not CRITICAL
                self.announce(SEV_INFO, "Disarmed (landed)")
                if self.mode is not FlightMode.MISSION:
                    self.set_mode_name(FlightMode.HOLD)
        if fl.phase is Phase.TAKEOFF and fl.program_name == "takeoff" \
                and self.mode is FlightMode.HOLD:
            self.set_mode_name(FlightMode.TAKEOFF)        # the app's --takeoff start
        # a new mission: forget the old one's progress; uploaded while flying one: hold
        # (rather than jump to its item 0)
        if self.missions.mission is not self._mission_list:
            self._mission_list = self.missions.mission
            self.runner.reset()
            if self.mode is FlightMode.MISSION and self.armed and self.in_air:
                self.announce(SEV_WARNING, "Mission changed in flight: holding")
                self._hold()
        st = self.state
        if st is None:
            return
        t = st.t_s
        if self.datalink.update(t, self.param("COM_DL_LOSS_T")):
            self._datalink_lost_announce()
        self._disarm_preflight(t)
        self.fence_breach = self._fence_predict(st) if self.fence_enabled else None
        sticks, of = fl.sticks, fl.offboard
        ap = self.ap
        inputs = FailsafeInputs(
            t_s=t, armed=self.armed, in_air=self.in_air,
            operator_mode=self.mode in OPERATOR_MODES,
            offboard_mode=self.mode is FlightMode.OFFBOARD,
            # the datalink's state machine judges the time-out (autopilot.datalink)
            gcs_seen=self.datalink.seen, gcs_last_s=None, gcs_lost=self.datalink.lost,
            manual_last_s=None if sticks is None else sticks.t_s,
            offboard_last_s=None if of is None else of.t_s,
            battery_fraction=ap.battery_fraction,
            fence_breach=self.fence_breach,
            gps_seen=ap.gps_fix_type is not None,
            gps_ok=(ap.gps_fix_type or 0) >= 3,
            gps_last_s=ap.gps_t_s)
        for fired in self.failsafes.update(inputs):
            self._apply_failsafe(fired)
        for name in self.failsafes.cleared:
            # "regained" for the GCS link only on a heartbeat (gcs_link), never because
            # the failsafe's condition cleared on landing
            if name in ("gps", "geofence", "manual"):
                self.announce(SEV_INFO, {"gps": "GPS fix regained",
                                         "geofence": "Back inside the geofence",
                                         "manual": "Manual control regained"}[name])


def _finite3(v) -> np.ndarray:
    a = np.asarray(v, float).reshape(3)
    if not np.all(np.isfinite(a)):
        raise ValueError("offboard: values must be finite")
    return a
