"""The upper level of the controller: turns the flight state into a :class:`Setpoint`.

It decides the reference frame's orientation, the working point and the
reference position/velocity; the LQR below (:mod:`autopilot.control`) does
the rest.  Phases::

    DISARMED ──arm──▶ ARMED (on the ground, motors idle)
                         └─takeoff(alt)─▶ TAKEOFF (reference climbs at takeoff speed)
                                             └─reached─▶ HOLD (position hold, paper §4.1)
    any airborne ──land──▶ LAND (reference descends) ──touchdown──▶ DISARMED

Everything runs on the plant's simulated time passed in by the caller.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

import numpy as np

from .control import Setpoint, yaw_frame

log = logging.getLogger(__name__)


class Phase(enum.Enum):
    DISARMED = "disarmed"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    LAND = "land"


@dataclass(frozen=True)
class FlightParams:
    takeoff_alt_m: float = 2.0
    takeoff_speed_m_s: float = 1.0
    land_speed_m_s: float = 0.7
    touchdown_speed_m_s: float = 0.2      # |v_z| below this near the ground ...
    touchdown_time_s: float = 1.0         # ... for this long: landed, disarm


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
        return math.atan2(2.0 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)


class FlightLogic:
    """Phases and references; one :meth:`update` per control frame."""

    def __init__(self, params: FlightParams = FlightParams()):
        self.params = params
        self.phase = Phase.DISARMED
        self.setpoint = Setpoint()
        self.target_alt_m = params.takeoff_alt_m
        self._touchdown_since = None
        self.ground_z_ned = 0.0

    @property
    def armed(self) -> bool:
        return self.phase is not Phase.DISARMED

    # --- commands ------------------------------------------------------------------------
    def arm(self, state: VehicleState) -> None:
        if self.phase is Phase.DISARMED:
            self.phase = Phase.ARMED
            self.ground_z_ned = float(state.p_ned[2])
            log.info("armed at t=%.3f s", state.t_s)

    def disarm(self) -> None:
        self.phase = Phase.DISARMED
        log.info("disarmed")

    def takeoff(self, state: VehicleState, alt_m: float | None = None) -> None:
        if self.phase is Phase.DISARMED:
            self.arm(state)
        self.target_alt_m = self.params.takeoff_alt_m if alt_m is None else alt_m
        sp = self.setpoint
        sp.mode = "hover"
        sp.R_ir = yaw_frame(state.yaw_rad)
        sp.p_ref_ned = state.p_ned.copy()
        sp.v_ref_ned = np.zeros(3)
        self.phase = Phase.TAKEOFF
        log.info("takeoff to %.1f m at t=%.3f s", self.target_alt_m, state.t_s)

    def hold(self, state: VehicleState, heading_rad: float | None = None) -> None:
        """Hold the position found now and a heading (default: the current one), paper §4.1."""
        if self.phase is Phase.DISARMED:
            self.phase = Phase.ARMED
        sp = self.setpoint
        sp.mode = "hover"
        sp.R_ir = yaw_frame(state.yaw_rad if heading_rad is None else heading_rad)
        sp.p_ref_ned = state.p_ned.copy()
        sp.v_ref_ned = np.zeros(3)
        self.phase = Phase.HOLD

    def land(self, state: VehicleState) -> None:
        if self.phase in (Phase.TAKEOFF, Phase.HOLD):
            self.setpoint.p_ref_ned = state.p_ned.copy()
            self.phase = Phase.LAND
            self._touchdown_since = None

    # --- per frame -----------------------------------------------------------------------
    def update(self, state: VehicleState, dt: float) -> Setpoint | None:
        """The setpoint for this frame, or None for motors off."""
        p = self.params
        sp = self.setpoint
        if self.phase in (Phase.DISARMED, Phase.ARMED):
            return None
        if self.phase is Phase.TAKEOFF:
            target_z = self.ground_z_ned - self.target_alt_m
            if sp.p_ref_ned[2] > target_z:
                sp.p_ref_ned[2] = max(target_z, sp.p_ref_ned[2] - p.takeoff_speed_m_s * dt)
                sp.v_ref_ned = np.array([0.0, 0.0, -p.takeoff_speed_m_s])
            else:
                sp.v_ref_ned = np.zeros(3)
                if abs(state.p_ned[2] - target_z) < 0.1:
                    self.phase = Phase.HOLD
                    log.info("takeoff complete at t=%.3f s", state.t_s)
        elif self.phase is Phase.LAND:
            sp.p_ref_ned[2] += p.land_speed_m_s * dt
            sp.v_ref_ned = np.array([0.0, 0.0, p.land_speed_m_s])
            near_ground = state.p_ned[2] > self.ground_z_ned - 0.3
            if near_ground and abs(state.v_ned[2]) < p.touchdown_speed_m_s:
                if self._touchdown_since is None:
                    self._touchdown_since = state.t_s
                elif state.t_s - self._touchdown_since >= p.touchdown_time_s:
                    log.info("touchdown at t=%.3f s", state.t_s)
                    self.disarm()
                    return None
            else:
                self._touchdown_since = None
        return sp
