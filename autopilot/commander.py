"""The Commander: the one door through which the MAVLink face commands the vehicle.

It owns the flight mode, the pre-arm checks and the announcements
(STATUSTEXT); it drives :class:`autopilot.flight.FlightLogic` and reports the
vehicle's status (mode, armed, landed state, home, battery, health) for the
telemetry services.  All times are the plant's simulated time.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from .flight import Phase
from .vehicle_api import ACCEPTED, FlightMode, MissionStore, Outcome, Result

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6371000.0   # as the plant's GPS model and PX4

# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)
# MAV_SEVERITY
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6


class Commander:
    """Mode management and commands on top of an :class:`autopilot.app.Autopilot`."""

    def __init__(self, autopilot, params=None):
        self.ap = autopilot
        self.flight = autopilot.flight
        self.missions = MissionStore()
        self.params = params            # the parameter registry (MAVLink face), optional
        self.mode = FlightMode.HOLD
        self.announcements: deque = deque(maxlen=64)     # (severity, text)
        self.home = None                # (lat_deg, lon_deg, alt_m) and NED origin
        self.battery_min_v = 10.5       # pre-arm threshold (a parameter when registered)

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

    def on_ground(self) -> bool:
        st = self.state
        if st is None:
            return True
        return self.landed_state == LANDED_ON_GROUND or (
            abs(st.v_ned[2]) < 0.3 and st.p_ned[2] > self.flight.ground_z_ned - 0.3)

    def prearm_failures(self) -> list[str]:
        """Every reason the vehicle may not arm now (each becomes a STATUSTEXT)."""
        reasons = []
        ap = self.ap
        if ap.state is None or not ap.source.ready():
            reasons += ap.source.health_reasons() or ["estimator not converged"]
        if ap.v_bus < self.battery_min_v:
            reasons.append(f"battery {ap.v_bus:.2f} V below {self.battery_min_v:.2f} V")
        st = ap.state
        if st is not None and (np.linalg.norm(st.v_ned) > 0.5 or np.linalg.norm(st.w_b) > 0.5):
            reasons.append("vehicle is moving")
        return reasons

    def global_position(self):
        """(lat_deg, lon_deg, alt_msl_m) of the estimate, or None before home is known."""
        st = self.state
        if st is None or self.home is None:
            return None
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(st.p_ned[0] / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(st.p_ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return lat, lon, alt0 - st.p_ned[2]

    # --- commands ---------------------------------------------------------------------------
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
        self.announce(SEV_INFO, "Armed")
        return ACCEPTED

    def disarm(self, force: bool = False) -> Outcome:
        if not self.armed:
            return ACCEPTED
        if not force and not self.on_ground():
            return self.refuse("Disarm denied: vehicle in the air (use force)")
        self.flight.disarm()
        self.ap.controller.reset()
        self.announce(SEV_INFO, "Disarmed")
        return ACCEPTED

    def takeoff(self, alt_m: float | None = None) -> Outcome:
        if alt_m is not None and not (math.isfinite(alt_m) and 0.5 <= alt_m <= 500.0):
            return self.refuse(f"Takeoff denied: altitude {alt_m!r} m outside [0.5, 500]")
        if not self.armed:
            out = self.arm()
            if not out.ok:
                return out
        if not self.on_ground():
            return self.refuse("Takeoff denied: already flying")
        self.flight.takeoff(self.state, alt_m)
        self.set_mode_name(FlightMode.TAKEOFF)
        return ACCEPTED

    def land(self) -> Outcome:
        if not self.armed or self.on_ground():
            return self.refuse("Land denied: not flying")
        self.flight.land(self.state)
        self.set_mode_name(FlightMode.LAND)
        return ACCEPTED

    def hold(self) -> Outcome:
        if not self.armed or self.state is None:
            self.set_mode_name(FlightMode.HOLD)
            return ACCEPTED
        if not self.on_ground():
            self.flight.hold(self.state)
        self.set_mode_name(FlightMode.HOLD)
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> Outcome:
        """Switch flight mode (the MAVLink face decodes the identity's encoding)."""
        if mode is FlightMode.HOLD:
            return self.hold()
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.TAKEOFF:
            return self.takeoff()
        return Outcome(Result.UNSUPPORTED, f"mode {mode.value} not available yet")

    def set_mode_name(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.announce(SEV_INFO, f"Mode: {mode.value}")

    # --- per frame ---------------------------------------------------------------------------
    def update(self) -> None:
        """Called after every control step: follow phase changes made by the flight logic."""
        if self.home is None:
            self.home = self.ap.home()
        phase = self.flight.phase
        if phase is Phase.HOLD and self.mode is FlightMode.TAKEOFF:
            self.set_mode_name(FlightMode.HOLD)
        if phase is Phase.DISARMED and self.mode is FlightMode.LAND:
            self.announce(SEV_INFO, "Landed, disarmed")
            self.set_mode_name(FlightMode.HOLD)
