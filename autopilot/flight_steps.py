"""The steps of the flight logic: one activity each (hover, a path, takeoff, landing here;
the operator's sticks and guided targets in :mod:`autopilot.flight_pilot_steps`), run by
:class:`autopilot.flight.FlightLogic`.

A step reads the flight logic (its reference, phase, parameters, inputs) but changes
none of it: ``start(fl, state, ref)`` and ``update(fl, state, dt)`` return a
:class:`~autopilot.flight_state.StepOutput` (the setpoint, the reference from now on, a
phase event, the ground found) that the flight logic commits; its own progress (the
stage it is in, its profiles) it keeps itself.  ``fl.emit`` (the event log the commander
reads) is the one call with an effect, and the callbacks a step was built with
(``on_mark``, ``on_landed``, ``on_done``) belong to whoever built it.
"""

from __future__ import annotations

import enum
import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from .attitude import heading_of_dcm
from .flight_state import Phase, PhaseEvent, Reference, StepOutput, VehicleState, tilted_frame
from .land_detector import LandDetector, LandState
from .trajectory import (Line, Path, RefPoint, Trajectory, Zone, heading_profile, plan_profile,
                         wrap_pi)

if TYPE_CHECKING:
    from .flight import FlightLogic

log = logging.getLogger(__name__)


# --- what a step returns --------------------------------------------------------------------
def hover_output(fl: "FlightLogic", p_ned, heading: float, v_ned=None,
                 climb: float = 0.0) -> StepOutput:
    """Hover (or hold) at ``p_ned``, r level at ``heading``; the reference is that point."""
    sp = fl.hover_setpoint(p_ned, heading, v_ned, climb)
    return StepOutput(sp, Reference(sp.p_ref_ned, sp.v_ref_ned.copy(), heading, True))


def automatic_output(fl: "FlightLogic", rp: RefPoint) -> StepOutput:
    """Automatic mode on the reference point ``rp``; the reference is ``rp``."""
    return StepOutput(fl.auto_setpoint(rp),
                      Reference(rp.p_ned.copy(), rp.v_ned.copy(), rp.heading_rad, True))


def operator_output(fl: "FlightLogic", R_ir, z_ref: float, climb: float,
                    v_z_ref: float | None = None) -> StepOutput:
    """Operator mode with r at ``R_ir``; the reference is only a height (not valid
    horizontally: the next step starts from the estimate)."""
    return StepOutput(fl.operator_setpoint(R_ir, z_ref, climb, v_z_ref),
                      Reference(np.array([0.0, 0.0, z_ref]), np.zeros(3), heading_of_dcm(R_ir),
                                False))


def motors_off(fl: "FlightLogic", event: PhaseEvent | None = None,
               ground_z_ned: float | None = None) -> StepOutput:
    """No setpoint (motors off), the reference unchanged."""
    return StepOutput(None, fl.ref, event, ground_z_ned)


# --- steps ---------------------------------------------------------------------------------
class Step:
    """One activity of the upper level; :meth:`update` gives this frame's output."""
    name = "step"

    def __init__(self):
        self.done = False
        self.started = False

    def start(self, fl: "FlightLogic", state: VehicleState, ref: Reference) -> StepOutput:
        """Begin from the reference ``ref`` (the last one); the output's ``ref`` is where
        the step starts (the estimate if ``ref`` is not valid), its ``event`` a phase
        transition the start asks for (a takeoff, a landing)."""
        return StepOutput(None, ref)

    def update(self, fl: "FlightLogic", state: VehicleState, dt: float) -> StepOutput:
        raise NotImplementedError


class _Turn:
    """r turned on the spot from ψ0 to ψ1 by a jerk-limited profile."""

    def __init__(self, fl, psi0: float, psi1: float, t0: float):
        rate = fl.yaw_rate_auto_rad_s()
        self.prof, self.sign = heading_profile(psi0, psi1, rate, 2.0 * rate, 8.0 * rate)
        self.psi0, self.t0 = psi0, t0

    def heading(self, t: float) -> float:
        s, _, _ = self.prof.sample(t - self.t0)
        return wrap_pi(self.psi0 + self.sign * s)

    def finished(self, t: float) -> bool:
        return t - self.t0 >= self.prof.duration_s


class FollowStage(enum.Enum):
    """Where a :class:`FollowStep` is: brake → plan → turn → follow → end (hold the end)."""
    INIT = "init"
    BRAKE = "brake"
    PLAN = "plan"
    TURN = "turn"
    FOLLOW = "follow"
    END = "end"


# the stages under module names: an Enum member read from its class costs 80 ns, and
# FollowStep.update tests up to four of them every frame
_INIT, _BRAKE, _PLAN, _TURN, _FOLLOW, _END = FollowStage


class FollowStep(Step):
    """Automatic mode along a trajectory built when the step starts.

    ``build(fl, p0, heading0, t0)`` returns a :class:`Trajectory` from ``p0``
    (or None: nothing to fly).  Before following, the vehicle brakes if the
    reference is moving and r turns on the spot to the path's first heading.
    After the profile ends the step holds the end point (hover) until the
    vehicle is within ``acc_rad_m`` horizontally and ``alt_rad_m`` vertically
    (or ``settle_timeout_s``).  ``on_mark(k)`` is called as the reference passes
    the path's mark k (waypoints flown through) and, for the last mark, when
    the step completes.
    """
    name = "path"

    def __init__(self, build, name: str = "path", on_mark=None, acc_rad_m: float | None = None,
                 alt_rad_m: float | None = None, turn_first: bool = True,
                 fixed_heading: float | None = None):
        super().__init__()
        self.build = build
        self.name = name
        self.on_mark = on_mark
        self.acc_rad_m, self.alt_rad_m = acc_rad_m, alt_rad_m
        self.turn_first = turn_first
        self.fixed_heading = fixed_heading
        self.traj: Trajectory | None = None
        self.stage = _INIT
        self._marks_done = 0
        self._turn = None
        self._brake = None
        self._settle_t0 = None
        self._hold_heading = None

    def start(self, fl, state, ref):
        ref = fl.start_point(state, ref)
        self._brake = fl.brake_trajectory(ref.p_ned.copy(), ref.v_ned.copy(), ref.heading_rad,
                                          state.t_s)
        self.stage = _BRAKE if self._brake is not None else _PLAN
        return StepOutput(None, ref)

    def _plan(self, fl, state, p_ref, heading_ref: float) -> None:
        self.traj = self.build(fl, p_ref.copy(), heading_ref, state.t_s)
        if self.traj is None or self.traj.path.length_m < 1e-6:
            self.stage = _END
            self._hold_heading = heading_ref
            self.traj = None
            return
        if self.fixed_heading is not None:
            self.traj.fixed_heading = self.fixed_heading
        target = self.traj.first_heading() if self.fixed_heading is None else self.fixed_heading
        if self.turn_first and abs(wrap_pi(target - heading_ref)) > math.radians(0.5):
            self._turn = _Turn(fl, heading_ref, target, state.t_s)
            self.stage = _TURN
        else:
            self.traj.t_start_s = state.t_s
            self.stage = _FOLLOW

    def update(self, fl, state, dt):
        t = state.t_s
        # the point the step stands on: the last reference, then where the brake or the
        # profile ended
        p_ref = fl.ref.p_ned
        if self.stage is _BRAKE:
            rp = self._brake.sample(t)
            if not rp.done:
                return automatic_output(fl, rp)
            p_ref = rp.p_ned.copy()
            self.stage = _PLAN
        if self.stage is _PLAN:
            self._plan(fl, state, p_ref, fl.ref.heading_rad)
        if self.stage is _TURN:
            if not self._turn.finished(t):
                return hover_output(fl, p_ref, self._turn.heading(t))
            self.traj.t_start_s = t
            self.stage = _FOLLOW
        if self.stage is _FOLLOW:
            rp = self.traj.sample(t)
            marks = self.traj.path.marks
            while self._marks_done < len(marks) - 1 and rp.s_m >= marks[self._marks_done] - 1e-6:
                if self.on_mark:
                    self.on_mark(self._marks_done)
                self._marks_done += 1
            if not rp.done:
                return automatic_output(fl, rp)
            self.stage = _END
            self._hold_heading = rp.heading_rad
            self._settle_t0 = t
            p_ref = rp.p_ned.copy()
        # END: hold the end point until the vehicle is there
        if self._settle_t0 is None:
            self._settle_t0 = t
        out = hover_output(fl, p_ref, self._hold_heading)
        acc = self.acc_rad_m if self.acc_rad_m is not None else fl.param("NAV_ACC_RAD")
        alt = self.alt_rad_m if self.alt_rad_m is not None else fl.param("NAV_MC_ALT_RAD")
        e = state.p_ned - p_ref
        arrived = math.hypot(e[0], e[1]) <= acc and abs(e[2]) <= alt
        if arrived or t - self._settle_t0 >= fl.constants.settle_timeout_s:
            if not arrived:
                log.warning("%s: end point not reached within %.0f s (%.2f m off); going on",
                            self.name, fl.constants.settle_timeout_s, float(np.linalg.norm(e)))
            if self.on_mark and self.traj is not None:
                while self._marks_done < len(self.traj.path.marks):
                    self.on_mark(self._marks_done)
                    self._marks_done += 1
            self.done = True
        return out


class HoldStep(Step):
    """Hover at a point (paper §4.1): brake first if moving, then turn to ``heading_rad``
    if given, then hold for ``duration_s`` (forever by default)."""
    name = "hold"

    def __init__(self, duration_s: float = math.inf, heading_rad: float | None = None,
                 p_ned=None, name: str = "hold"):
        super().__init__()
        self.duration_s = duration_s
        self.heading_rad = heading_rad
        self.p_hold = None if p_ned is None else np.asarray(p_ned, float)
        self.name = name
        self._brake = None
        self._turn = None
        self._t_hold = None
        self._reanchor_until = -math.inf

    def start(self, fl, state, ref):
        ref = fl.start_point(state, ref)
        if self.p_hold is None:
            p0 = ref.p_ned.copy()
            self._brake = fl.brake_trajectory(p0, ref.v_ned.copy(), ref.heading_rad, state.t_s)
            if self._brake is None:
                self.p_hold = p0.copy()
        return StepOutput(None, ref)

    REANCHOR_S = 2.0      # after a reset the hold point follows the estimate this long

    def follow_reset(self, fl, d) -> None:
        """An estimator reset by ``d``: the hold point moves with it (braking: the moved
        reference becomes the hold point), then for REANCHOR_S follows the estimate
        itself: a reset puts the estimate on one GPS fix (0.3 m white noise), and the
        filter's settling over the next fixes is not a motion to fly (it tilted the
        vehicle 4.4° before; velocity feedback still holds it)."""
        if self._brake is not None:
            self._brake = None
            self.p_hold = fl.ref.p_ned.copy()
        elif self.p_hold is not None:
            self.p_hold = self.p_hold + d
        self._reanchor_until = fl.t_s + self.REANCHOR_S

    def update(self, fl, state, dt):
        t = state.t_s
        if self._brake is not None:
            rp = self._brake.sample(t)
            if not rp.done:
                return automatic_output(fl, rp)
            self.p_hold = rp.p_ned.copy()
            self._brake = None
        if t < self._reanchor_until and self.p_hold is not None:
            self.p_hold = state.p_ned.copy()
        if self._turn is None and self._t_hold is None:
            if self.heading_rad is not None and abs(wrap_pi(self.heading_rad
                                                            - fl.ref.heading_rad)) > 1e-3:
                self._turn = _Turn(fl, fl.ref.heading_rad, self.heading_rad, t)
            else:
                self._t_hold = t
        heading = fl.ref.heading_rad
        if self._turn is not None:
            heading = self._turn.heading(t)
            if self._turn.finished(t):
                self._turn = None
                self._t_hold = t
        if self._t_hold is not None and t - self._t_hold >= self.duration_s:
            self.done = True
        return hover_output(fl, self.p_hold, heading)


class TakeoffStep(Step):
    """Vertical climb from the ground (or from where it is) to ``alt_m`` above the ground."""
    name = "takeoff"

    def __init__(self, alt_m: float, on_done=None):
        super().__init__()
        self.alt_m = alt_m
        self.on_done = on_done
        self.follow = None

    def start(self, fl, state, ref):
        event = ground = None
        if fl.phase is Phase.ARMED:                # on the ground: the ground is here
            event, ground = PhaseEvent.TAKEOFF, float(state.p_ned[2])
            ref = Reference(state.p_ned.copy(), np.zeros(3), state.yaw_rad, True)
        target_z = (fl.ground_z_ned if ground is None else ground) - self.alt_m

        def build(fl_, p0, psi, t0):
            if p0[2] <= target_z + 0.05:
                return None
            end = np.array([p0[0], p0[1], target_z])
            caps = fl_.caps(climb=fl_.param("MPC_TKO_SPEED"))
            return fl_.trajectory(Path([Line(p0, end)]), caps, t0, psi)

        self.follow = FollowStep(build, "takeoff", fixed_heading=ref.heading_rad,
                                 turn_first=False, alt_rad_m=0.3, acc_rad_m=math.inf)
        out = self.follow.start(fl, state, ref)
        out.event, out.ground_z_ned = event, ground
        return out

    def update(self, fl, state, dt):
        out = self.follow.update(fl, state, dt)
        if self.follow.done:
            fl.emit("takeoff_done")
            if self.on_done:
                self.on_done()
            self.done = True
            if fl.phase is Phase.TAKEOFF:
                out.event = PhaseEvent.AT_ALTITUDE
        return out


class LandStep(Step):
    """Descend and land: fast to MPC_LAND_ALT1 above the ground, then MPC_LAND_SPEED;
    touchdown by the land detector (:mod:`autopilot.land_detector`); motors off,
    disarm after COM_DISARM_LAND.  ``blind``: no horizontal position feedback (operator
    mode with level r), for a lost GPS."""
    name = "land"

    def __init__(self, blind: bool = False, on_landed=None):
        super().__init__()
        self.blind = blind
        self.on_landed = on_landed
        self._brake = None
        self._prof = None
        self._t0 = None
        self._z0 = None
        self._xy = None
        self._heading = 0.0
        self._since = None
        self._landed_t = None
        self.detector = LandDetector()

    def start(self, fl, state, ref):
        ref = fl.start_point(state, ref)        # valid from here on
        p0 = ref.p_ned.copy()
        self._heading = ref.heading_rad
        if self.blind:
            p0 = state.p_ned.copy()
        else:
            self._brake = fl.brake_trajectory(p0, ref.v_ned.copy(), self._heading, state.t_s)
        self._xy = p0[:2].copy()
        self._z0 = float(p0[2])
        return StepOutput(None, ref, PhaseEvent.LAND)

    def _plan(self, fl, t):
        ground = fl.ground_z_ned
        alt1 = ground - fl.param("MPC_LAND_ALT1")
        fast, slow = fl.param("MPC_Z_VEL_MAX_DN"), fl.param("MPC_LAND_SPEED")
        z_end = ground + 3.0                   # below the ground: touchdown comes first
        zones = []
        if self._z0 < alt1:
            zones.append(Zone(alt1 - self._z0, fast))
        zones.append(Zone(z_end - max(self._z0, alt1), slow))
        self._prof = plan_profile(zones, fl.vertical_limits())
        self._t0 = t

    def follow_reset(self, fl, d) -> None:
        """An estimator reset by ``d``: the landing point and descent move with it."""
        if self._brake is not None:
            self._brake = None                   # descend from the moved reference
            self._xy = fl.ref.p_ned[:2].copy()
            self._z0 = float(fl.ref.p_ned[2])
        else:
            self._xy = self._xy + d[:2]
            self._z0 += float(d[2])

    def _touchdown(self, fl, state, v_ref_down: float, dt: float) -> bool:
        """The land detector (autopilot.land_detector): thrust, specific force and v_z,
        horizontal speed only with GPS; without rotor speeds, hover thrust or an
        accelerometer, the old rule (stopped while the reference goes on down)."""
        t = state.t_s
        omega_sq = float(np.sum(np.asarray(state.omega_rad_s) ** 2))
        if fl.hover_thrust is not None and omega_sq > 0.0 and fl.specific_force_b is not None:
            v = state.v_ned
            if (self.detector.state is LandState.AIRBORNE
                    and abs(v[2]) >= self.detector.p.z_vel_max_m_s):
                # clearly moving down, so in the air: the thrust reference goes on learning
                # (a descent through the air changes the thrust per ΣΩ² as a wind does)
                fl.hover_thrust.update(dt, omega_sq, float(fl.specific_force_b[2]))
            st = self.detector.update(
                t, descending=v_ref_down > 0.0, thrust_ratio=fl.hover_thrust.ratio(omega_sq),
                specific_force_z_b=float(fl.specific_force_b[2]), v_z_m_s=float(v[2]),
                v_xy_m_s=None if self.blind else math.hypot(v[0], v[1]),
                rate_rad_s=float(np.linalg.norm(state.w_b)))
            return st is LandState.LANDED
        speed = float(np.linalg.norm(state.v_ned))
        z_ref = self._z0 + self._prof.sample(t - self._t0)[0]
        if z_ref - state.p_ned[2] > fl.constants.touchdown_gap_m and \
                speed < fl.constants.touchdown_speed_m_s:
            if self._since is None:
                self._since = t
            return t - self._since >= fl.constants.touchdown_time_s
        self._since = None
        return False

    def update(self, fl, state, dt):
        t = state.t_s
        if self._landed_t is not None:
            if t - self._landed_t >= fl.param("COM_DISARM_LAND"):
                fl.emit("auto_disarmed")
                self.done = True
                return motors_off(fl, PhaseEvent.DISARM)
            return motors_off(fl)
        if self._brake is not None:
            rp = self._brake.sample(t)
            if not rp.done:
                return automatic_output(fl, rp)
            self._xy = rp.p_ned[:2].copy()
            self._z0 = float(rp.p_ned[2])
            self._brake = None
        if self._prof is None:
            self._plan(fl, t)
        s, v, a = self._prof.sample(t - self._t0)
        z_ref = self._z0 + s
        p_ref = np.array([self._xy[0], self._xy[1], z_ref])
        v_ref = np.array([0.0, 0.0, v])
        if self._touchdown(fl, state, v, dt):
            self._landed_t = t
            fl.emit("landed")
            if self.on_landed:
                self.on_landed()
            return motors_off(fl, PhaseEvent.TOUCHDOWN, float(state.p_ned[2]))
        if self.blind:
            return operator_output(fl, tilted_frame(self._heading), z_ref, -v, v_z_ref=v)
        return automatic_output(fl, RefPoint(p_ref, v_ref, np.array([0.0, 0.0, a]), self._heading,
                                      s, v, False))
