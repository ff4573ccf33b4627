"""The upper level of the controller: turns sticks, missions and commands into a :class:`Setpoint`.

It decides the reference frame's orientation R_ir (and its rate), the working
point (speed along h, climb rate) and the reference position/velocity; the
LQR below (:mod:`autopilot.control`) does the rest (paper §3.2)::

    commander ──program (iterator of steps)──▶ FlightLogic ──Setpoint──▶ LqrController
                                                  │ step.update(state, dt)
        Hold      hover at a point (paper §4.1), r turned on the spot by a jerk-limited profile
        Path      automatic mode along a Trajectory (paper §4.3): r yawed along the path and
                  tilted by the reference acceleration, working point = (speed along h, climb)
        Takeoff   a vertical Path from the ground
        Land      descent (fast, then MPC_LAND_SPEED), touchdown detection, auto-disarm;
                  "blind" (GPS lost): operator mode, level r, no horizontal feedback
        Operator  sticks set r's tilt and yaw rate, throttle a climb rate (paper §4.2);
                  POSITION flavour: cyclic released → brake along a profile, then hover
        Offboard  guided position/velocity targets (accel-limited reference) or attitude

Phases::

    DISARMED ──arm──▶ ARMED (on the ground, motors off)
                         └─takeoff─▶ TAKEOFF ──at altitude──▶ AIRBORNE ──land──▶ LAND
                                                                  touchdown ──▶ DISARMED

Every step starts from the last reference (position, velocity, heading) when it
is valid, so consecutive steps join without a bump; after operator mode the
horizontal reference is not valid and the next step starts from the estimate.
Working points are clamped to the schedule's grid and slewed (no bumps), and
ω_{r/i} is the finite difference of successive R_ir (a step in R_ir is a step,
not a rate).  Everything runs on the plant's simulated time passed in.
"""

from __future__ import annotations

import enum
import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .control import Setpoint, yaw_frame
from .flight_params import ParamView
from .land_detector import LandDetector, LandState
from .trajectory import (G_M_S2, Line, MotionLimits, Path, ProfileError, RefPoint, SpeedCaps,
                         Trajectory, Zone, change_distance, heading_profile, plan_profile,
                         wrap_pi)

log = logging.getLogger(__name__)

V_GRID = (0.0, 3.0)          # working-point grid of the schedule (autopilot.schedule)
VZ_GRID = (-1.0, 1.0)


class Phase(enum.Enum):
    DISARMED = "disarmed"
    ARMED = "armed"              # on the ground, motors off
    TAKEOFF = "takeoff"
    AIRBORNE = "airborne"
    HOLD = "airborne"            # alias kept for callers of the first version
    LAND = "land"


@dataclass(frozen=True)
class FlightParams:
    """Constants of the flight logic that are not user parameters (see flight_params)."""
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
    feed_tilt_rate: bool = True           # ω_{r/i} of r's tilt changes too (see _finish)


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


def tilted_frame(heading: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """R_ir = R3(ψ)ᵀ R2(pitch)ᵀ R1(roll)ᵀ (yaw, then pitch, then roll; + pitch = nose up)."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return yaw_frame(heading) @ Ry @ Rx


# --- steps ---------------------------------------------------------------------------------
class Step:
    """One activity of the upper level; :meth:`update` gives this frame's setpoint."""
    name = "step"

    def __init__(self):
        self.done = False
        self.started = False

    def start(self, fl: "FlightLogic", state: VehicleState) -> None:
        pass

    def update(self, fl: "FlightLogic", state: VehicleState, dt: float) -> Setpoint | None:
        raise NotImplementedError


class _Turn:
    """r turned on the spot from ψ0 to ψ1 by a jerk-limited profile."""

    def __init__(self, fl, psi0: float, psi1: float, t0: float):
        rate = math.radians(fl.param("MPC_YAWRAUTO_MAX"))
        self.prof, self.sign = heading_profile(psi0, psi1, rate, 2.0 * rate, 8.0 * rate)
        self.psi0, self.t0 = psi0, t0

    def heading(self, t: float) -> float:
        s, _, _ = self.prof.sample(t - self.t0)
        return wrap_pi(self.psi0 + self.sign * s)

    def finished(self, t: float) -> bool:
        return t - self.t0 >= self.prof.duration_s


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
        self.stage = "init"
        self._marks_done = 0
        self._turn = None
        self._brake = None
        self._settle_t0 = None
        self._hold_heading = None

    def start(self, fl, state):
        p0, v0 = fl.start_point(state)
        self._brake = fl.brake_trajectory(p0, v0, fl.ref.heading_rad, state.t_s)
        self.stage = "brake" if self._brake is not None else "plan"

    def _plan(self, fl, state):
        p0 = fl.ref.p_ned.copy()
        self.traj = self.build(fl, p0, fl.ref.heading_rad, state.t_s)
        if self.traj is None or self.traj.path.length_m < 1e-6:
            self.stage = "end"
            self._hold_heading = fl.ref.heading_rad
            self.traj = None
            return
        if self.fixed_heading is not None:
            self.traj.fixed_heading = self.fixed_heading
        target = self.traj.first_heading() if self.fixed_heading is None else self.fixed_heading
        if self.turn_first and abs(wrap_pi(target - fl.ref.heading_rad)) > math.radians(0.5):
            self._turn = _Turn(fl, fl.ref.heading_rad, target, state.t_s)
            self.stage = "turn"
        else:
            self.traj.t_start_s = state.t_s
            self.stage = "follow"

    def update(self, fl, state, dt):
        t = state.t_s
        if self.stage == "brake":
            rp = self._brake.sample(t)
            if not rp.done:
                return fl.auto_setpoint(rp)
            fl.ref.p_ned, fl.ref.v_ned = rp.p_ned.copy(), np.zeros(3)
            self.stage = "plan"
        if self.stage == "plan":
            self._plan(fl, state)
        if self.stage == "turn":
            if not self._turn.finished(t):
                return fl.hover_setpoint(fl.ref.p_ned, self._turn.heading(t))
            self.traj.t_start_s = t
            self.stage = "follow"
        if self.stage == "follow":
            rp = self.traj.sample(t)
            marks = self.traj.path.marks
            while self._marks_done < len(marks) - 1 and rp.s_m >= marks[self._marks_done] - 1e-6:
                if self.on_mark:
                    self.on_mark(self._marks_done)
                self._marks_done += 1
            if not rp.done:
                return fl.auto_setpoint(rp)
            self.stage = "end"
            self._hold_heading = rp.heading_rad
            self._settle_t0 = t
            fl.ref.p_ned, fl.ref.v_ned = rp.p_ned.copy(), np.zeros(3)
        # end: hold the end point until the vehicle is there
        if self._settle_t0 is None:
            self._settle_t0 = t
        sp = fl.hover_setpoint(fl.ref.p_ned, self._hold_heading)
        acc = self.acc_rad_m if self.acc_rad_m is not None else fl.param("NAV_ACC_RAD")
        alt = self.alt_rad_m if self.alt_rad_m is not None else fl.param("NAV_MC_ALT_RAD")
        e = state.p_ned - fl.ref.p_ned
        arrived = math.hypot(e[0], e[1]) <= acc and abs(e[2]) <= alt
        if arrived or t - self._settle_t0 >= fl.params.settle_timeout_s:
            if not arrived:
                log.warning("%s: end point not reached within %.0f s (%.2f m off); going on",
                            self.name, fl.params.settle_timeout_s, float(np.linalg.norm(e)))
            if self.on_mark and self.traj is not None:
                while self._marks_done < len(self.traj.path.marks):
                    self.on_mark(self._marks_done)
                    self._marks_done += 1
            self.done = True
        return sp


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

    def start(self, fl, state):
        p0, v0 = fl.start_point(state)
        if self.p_hold is None:
            self._brake = fl.brake_trajectory(p0, v0, fl.ref.heading_rad, state.t_s)
            if self._brake is None:
                self.p_hold = p0.copy()
        fl.ref.valid = True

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
                return fl.auto_setpoint(rp)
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
        return fl.hover_setpoint(self.p_hold, heading)


class TakeoffStep(Step):
    """Vertical climb from the ground (or from where it is) to ``alt_m`` above the ground."""
    name = "takeoff"

    def __init__(self, alt_m: float, on_done=None):
        super().__init__()
        self.alt_m = alt_m
        self.on_done = on_done
        self.follow = None

    def start(self, fl, state):
        on_ground = fl.phase is Phase.ARMED
        if on_ground:
            fl.ground_z_ned = float(state.p_ned[2])
            fl.ref = Reference(state.p_ned.copy(), np.zeros(3), state.yaw_rad, True)
            fl.phase = Phase.TAKEOFF
        target_z = fl.ground_z_ned - self.alt_m
        heading = fl.ref.heading_rad

        def build(fl_, p0, psi, t0):
            if p0[2] <= target_z + 0.05:
                return None
            end = np.array([p0[0], p0[1], target_z])
            caps = fl_.caps(climb=fl_.param("MPC_TKO_SPEED"))
            return fl_.trajectory(Path([Line(p0, end)]), caps, t0, psi)

        self.follow = FollowStep(build, "takeoff", fixed_heading=heading, turn_first=False,
                                 alt_rad_m=0.3, acc_rad_m=math.inf)
        self.follow.start(fl, state)

    def update(self, fl, state, dt):
        sp = self.follow.update(fl, state, dt)
        if self.follow.done:
            if fl.phase is Phase.TAKEOFF:
                fl.phase = Phase.AIRBORNE
            fl.emit("takeoff_done")
            if self.on_done:
                self.on_done()
            self.done = True
        return sp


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

    def start(self, fl, state):
        fl.phase = Phase.LAND
        p0, v0 = fl.start_point(state)
        if self.blind:
            p0 = state.p_ned.copy()
            self._heading = fl.ref.heading_rad if fl.ref.valid else state.yaw_rad
        else:
            self._heading = fl.ref.heading_rad
            self._brake = fl.brake_trajectory(p0, v0, self._heading, state.t_s)
        self._xy = p0[:2].copy()
        self._z0 = float(p0[2])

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

    def _touchdown(self, fl, state, v_ref_down: float) -> bool:
        """The land detector (autopilot.land_detector): thrust, specific force and v_z,
        horizontal speed only with GPS; without rotor speeds, hover thrust or an
        accelerometer, the old rule (stopped while the reference goes on down)."""
        t = state.t_s
        omega_sq = float(np.sum(np.asarray(state.omega_rad_s) ** 2))
        if fl.hover_omega_sq and omega_sq > 0.0 and fl.specific_force_b is not None:
            v = state.v_ned
            st = self.detector.update(
                t, descending=v_ref_down > 0.0, thrust_ratio=omega_sq / fl.hover_omega_sq,
                specific_force_z_b=float(fl.specific_force_b[2]), v_z_m_s=float(v[2]),
                v_xy_m_s=None if self.blind else math.hypot(v[0], v[1]),
                rate_rad_s=float(np.linalg.norm(state.w_b)))
            return st is LandState.LANDED
        speed = float(np.linalg.norm(state.v_ned))
        z_ref = self._z0 + self._prof.sample(t - self._t0)[0]
        if z_ref - state.p_ned[2] > fl.params.touchdown_gap_m and \
                speed < fl.params.touchdown_speed_m_s:
            if self._since is None:
                self._since = t
            return t - self._since >= fl.params.touchdown_time_s
        self._since = None
        return False

    def update(self, fl, state, dt):
        t = state.t_s
        if self._landed_t is not None:
            if t - self._landed_t >= fl.param("COM_DISARM_LAND"):
                fl.disarm()
                fl.emit("auto_disarmed")
                self.done = True
            return None
        if self._brake is not None:
            rp = self._brake.sample(t)
            if not rp.done:
                return fl.auto_setpoint(rp)
            self._xy = rp.p_ned[:2].copy()
            self._z0 = float(rp.p_ned[2])
            self._brake = None
        if self._prof is None:
            self._plan(fl, t)
        s, v, a = self._prof.sample(t - self._t0)
        z_ref = self._z0 + s
        p_ref = np.array([self._xy[0], self._xy[1], z_ref])
        v_ref = np.array([0.0, 0.0, v])
        if self._touchdown(fl, state, v):
            self._landed_t = t
            fl.ground_z_ned = float(state.p_ned[2])
            fl.emit("landed")
            if self.on_landed:
                self.on_landed()
            fl.motors_off_on_ground()
            return None
        if self.blind:
            return fl.operator_setpoint(tilted_frame(self._heading), z_ref, -v, v_z_ref=v)
        return fl.auto_setpoint(RefPoint(p_ref, v_ref, np.array([0.0, 0.0, a]), self._heading,
                                         s, v, False))


class OperatorStep(Step):
    """The paper's operator mode (§3.2, §4.2): the cyclic stick sets r's pitch and roll,
    the yaw stick r's yaw rate, the throttle a climb rate (centre: hold height, the z
    integral).  POSITION flavour (the paper's "stop"): with the cyclic released the
    reference brakes along a jerk-limited profile and then hovers on the spot."""
    name = "operator"

    def __init__(self, position: bool = False):
        super().__init__()
        self.position = position
        self.name = "position" if position else "altitude"
        self.sub = "manual"
        self.pitch = self.roll = 0.0
        self.heading = 0.0
        self.z_ref = 0.0
        self.climb = 0.0
        self._brake = None
        self._p_hold = None
        self._down_since = None
        self._landed_t = None
        self.thrust_ff = 0.0

    def start(self, fl, state):
        self.heading = fl.ref.heading_rad if fl.ref.valid else state.yaw_rad
        self.z_ref = float(state.p_ned[2])
        self.climb = 0.0

    def _climb_cmd(self, fl, sticks):
        dz = fl.param("MPC_HOLD_DZ")
        u = 2.0 * (sticks.throttle - 0.5)
        if abs(u) <= dz:
            return 0.0
        u = (abs(u) - dz) / (1.0 - dz) * math.copysign(1.0, u)
        return u * (fl.param("MPC_Z_VEL_MAX_UP") if u > 0 else fl.param("MPC_Z_VEL_MAX_DN"))

    def update(self, fl, state, dt):
        t = state.t_s
        sk = fl.sticks if fl.sticks is not None else Sticks()
        climb_cmd = self._climb_cmd(fl, sk)
        if fl.phase is Phase.ARMED:                 # on the ground: motors off until throttle up
            if climb_cmd <= 0.05:
                if self._landed_t is not None and \
                        t - self._landed_t >= fl.param("COM_DISARM_LAND"):
                    fl.disarm()                     # landed by the pilot: auto-disarm
                    fl.emit("auto_disarmed")
                    self.done = True
                return None
            self._landed_t = None
            fl.phase = Phase.AIRBORNE
            fl.ground_z_ned = float(state.p_ned[2])
            self.z_ref = float(state.p_ned[2])
            self.heading = state.yaw_rad
        step = fl.params.climb_slew_m_s2 * dt
        d_climb = min(max(climb_cmd - self.climb, -step), step)
        self.climb += d_climb
        self.z_ref -= self.climb * dt
        self.z_ref = min(max(self.z_ref, state.p_ned[2] - 1.0), state.p_ned[2] + 1.0)
        self.thrust_ff = d_climb / dt if dt > 0 else 0.0      # the climb rate's change
        dzy = fl.param("MPC_HOLD_DZ")
        yaw_in = 0.0 if abs(sk.yaw) <= dzy else (abs(sk.yaw) - dzy) / (1 - dzy) * math.copysign(1, sk.yaw)
        self.heading = wrap_pi(self.heading + yaw_in * math.radians(fl.param("MPC_MAN_Y_MAX")) * dt)
        # landing by throttle: descending commanded, vehicle stopped near the ground
        if climb_cmd < 0 and abs(state.v_ned[2]) < fl.params.touchdown_speed_m_s and \
                state.p_ned[2] > fl.ground_z_ned - 0.3:
            if self._down_since is None:
                self._down_since = t
            elif t - self._down_since >= fl.params.touchdown_time_s:
                fl.emit("landed")
                fl.motors_off_on_ground()
                self._landed_t = t
                self._down_since = None
                return None
        else:
            self._down_since = None
        released = max(abs(sk.pitch), abs(sk.roll)) <= fl.param("MAN_DEADZONE")
        if self.position and released:
            if self.sub == "manual":
                v_h = np.array([state.v_ned[0], state.v_ned[1], 0.0])
                p0 = np.array([state.p_ned[0], state.p_ned[1], self.z_ref])
                self._brake = fl.brake_trajectory(p0, v_h, self.heading, t)
                self._p_hold = p0
                self.sub = "brake" if self._brake is not None else "hold"
            if self.sub == "brake":
                rp = self._brake.sample(t)
                if rp.done:
                    self._p_hold = rp.p_ned.copy()
                    self.sub = "hold"
                else:
                    p = rp.p_ned.copy()
                    p[2] = self.z_ref
                    v = rp.v_ned.copy()
                    v[2] = -self.climb
                    return fl.auto_setpoint(RefPoint(p, v, rp.a_ned, self.heading, rp.s_m,
                                                     rp.speed_m_s, False))
            p = self._p_hold.copy()
            p[2] = self.z_ref
            sp = fl.hover_setpoint(p, self.heading, v_ned=np.array([0.0, 0.0, -self.climb]),
                                   climb=self.climb)
            sp.thrust_ff_m_s2 = self.thrust_ff
            return sp
        if self.sub != "manual":
            self.sub = "manual"
            self.pitch = self.roll = 0.0
        tilt_max = math.radians(fl.param("MPC_MAN_TILT_MAX"))
        pitch_cmd, roll_cmd = -sk.pitch * tilt_max, sk.roll * tilt_max
        norm = math.hypot(pitch_cmd, roll_cmd)
        if norm > tilt_max:
            pitch_cmd, roll_cmd = pitch_cmd * tilt_max / norm, roll_cmd * tilt_max / norm
        alpha = dt / (fl.params.stick_tau_s + dt)
        self.pitch += alpha * (pitch_cmd - self.pitch)
        self.roll += alpha * (roll_cmd - self.roll)
        sp = fl.operator_setpoint(tilted_frame(self.heading, self.pitch, self.roll),
                                  self.z_ref, self.climb)
        sp.thrust_ff_m_s2 = self.thrust_ff
        return sp


class OffboardStep(Step):
    """Guided control: position/velocity/yaw targets followed by an acceleration-limited
    reference (automatic mode), or an attitude target with a thrust that sets the climb
    rate (operator mode: 0.5 holds height)."""
    name = "offboard"

    def __init__(self):
        super().__init__()
        self.p = None
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.heading = 0.0
        self.z_ref = 0.0
        self.climb = 0.0

    def start(self, fl, state):
        p0, v0 = fl.start_point(state)
        self.p, self.v, self.a = p0.copy(), v0.copy(), np.zeros(3)
        self.heading = fl.ref.heading_rad if fl.ref.valid else state.yaw_rad
        self.z_ref = float(state.p_ned[2])

    def update(self, fl, state, dt):
        tgt = fl.offboard
        if fl.phase is Phase.ARMED:
            fl.phase = Phase.AIRBORNE
            fl.ground_z_ned = float(state.p_ned[2])
        if tgt is not None and tgt.kind == "attitude":
            q = tgt.q_ned_b
            q0, q1, q2, q3 = q
            R = np.array([
                [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
                [2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)],
                [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3]])
            u = 2.0 * (min(max(tgt.thrust, 0.0), 1.0) - 0.5)
            cmd = u * (fl.param("MPC_Z_VEL_MAX_UP") if u > 0 else fl.param("MPC_Z_VEL_MAX_DN"))
            step = fl.params.climb_slew_m_s2 * dt
            self.climb += min(max(cmd - self.climb, -step), step)
            self.z_ref -= self.climb * dt
            self.z_ref = min(max(self.z_ref, state.p_ned[2] - 1.0), state.p_ned[2] + 1.0)
            self.p = state.p_ned.copy()
            self.v = state.v_ned.copy()
            self.a = np.zeros(3)
            return fl.operator_setpoint(R, self.z_ref, self.climb)
        v_max = fl.param("MPC_XY_VEL_MAX")
        up, dn = fl.param("MPC_Z_VEL_MAX_UP"), fl.param("MPC_Z_VEL_MAX_DN")
        a_max = fl.param("MPC_ACC_HOR")
        v_des = np.zeros(3)
        if tgt is not None and tgt.v_ned is not None:
            v_des = np.asarray(tgt.v_ned, float).copy()
        if tgt is not None and tgt.p_ned is not None:
            e = np.asarray(tgt.p_ned, float) - self.p
            d = float(np.linalg.norm(e))
            if d > 1e-6:
                # approach speed: proportional near, braking-distance limited, capped
                sp_ = min(v_max, 1.0 * d, math.sqrt(2.0 * 0.7 * a_max * d))
                v_des = v_des + e / d * sp_
        vh = math.hypot(v_des[0], v_des[1])
        if vh > v_max:
            v_des[:2] *= v_max / vh
        v_des[2] = min(max(v_des[2], -up), dn)
        # jerk-limited second-order follower: a → clamp((v_des − v)/τ), |ȧ| ≤ J, |a| ≤ A
        a_des = (v_des - self.v) / 0.4
        n = float(np.linalg.norm(a_des))
        if n > a_max:
            a_des *= a_max / n
        da = a_des - self.a
        n = float(np.linalg.norm(da))
        j = fl.param("MPC_JERK_AUTO") * dt
        if n > j:
            da *= j / n
        self.a = self.a + da
        self.v = self.v + self.a * dt
        self.p = self.p + self.v * dt
        if tgt is not None and tgt.yaw_rad is not None:
            rate = math.radians(fl.param("MPC_YAWRAUTO_MAX")) * dt
            self.heading = wrap_pi(self.heading + min(max(wrap_pi(tgt.yaw_rad - self.heading),
                                                          -rate), rate))
        elif tgt is not None and tgt.yaw_rate_rad_s is not None:
            self.heading = wrap_pi(self.heading + tgt.yaw_rate_rad_s * dt)
        return fl.auto_setpoint(RefPoint(self.p.copy(), self.v.copy(), self.a.copy(),
                                         self.heading, 0.0, float(np.linalg.norm(self.v)), False))


# --- the flight logic ------------------------------------------------------------------------
class FlightLogic:
    """Phases, the current program of steps and the reference; one :meth:`update` per frame."""

    def __init__(self, params: FlightParams = FlightParams(), param=None):
        self.params = params
        self.param = param if param is not None else ParamView()
        self.phase = Phase.DISARMED
        self.setpoint: Setpoint | None = None
        self.step: Step | None = None
        self.program = None
        self.program_name = ""
        self.ref = Reference(np.zeros(3), np.zeros(3))
        self.ground_z_ned = -params.gear_height_m
        self.home_ned = np.array([0.0, 0.0, -params.gear_height_m])
        self.home_manual = False          # DO_SET_HOME: arming does not move home
        self.sticks: Sticks | None = None
        self.offboard: OffboardTarget | None = None
        self.events: deque = deque(maxlen=256)      # (t_s, name) for the commander
        self.t_s = 0.0
        self._R_prev = None
        self._wp = None
        self._wp_mode = None
        self.target_alt_m = params.takeoff_alt_m
        # land detector inputs the app sets: ΣΩ² at hover (None: thrust unknown) and the
        # last accelerometer reading (body FRD, m/s²; None: not reported)
        self.hover_omega_sq: float | None = None
        self.specific_force_b = None

    # --- status ----------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.phase is not Phase.DISARMED

    @property
    def in_air(self) -> bool:
        return self.phase in (Phase.TAKEOFF, Phase.AIRBORNE, Phase.LAND)

    def emit(self, name: str) -> None:
        self.events.append((self.t_s, name))
        log.info("t=%.3f s: %s", self.t_s, name)

    # --- commands ---------------------------------------------------------------------------
    def arm(self, state: VehicleState) -> None:
        if self.phase is Phase.DISARMED:
            self.phase = Phase.ARMED
            self.stand_at(state.p_ned)
            self.ref = Reference(state.p_ned.copy(), np.zeros(3), state.yaw_rad, True)
            self.step = None
            log.info("armed at t=%.3f s", state.t_s)

    def stand_at(self, p_ned) -> None:
        """The vehicle stands at ``p_ned`` (its CoM on the gear): the ground is there,
        and so is home unless DO_SET_HOME put it elsewhere.  At arming, and when the
        position is first known."""
        self.ground_z_ned = float(p_ned[2])
        if not self.home_manual:
            self.home_ned = np.array(p_ned, dtype=float)

    def set_home(self, p_ned) -> None:
        """DO_SET_HOME: home at ``p_ned``, kept across arming."""
        self.home_ned = np.array(p_ned, dtype=float)
        self.home_manual = True

    def disarm(self) -> None:
        self.phase = Phase.DISARMED
        self.program = None
        self.step = None
        self._R_prev = None
        self._wp = None
        log.info("disarmed")

    def motors_off_on_ground(self) -> None:
        """Touchdown: armed on the ground, motors off; the program goes on (auto-disarm)."""
        self.phase = Phase.ARMED
        self.ref = Reference(self.ref.p_ned.copy(), np.zeros(3), self.ref.heading_rad, False)

    def position_reset(self, jump_ned, state: VehicleState) -> None:
        """The estimate jumped by ``jump_ned`` (m, an EKF reset): move the reference and the
        current step's targets with it.  Hold and Land move their points; any other step
        starts again from the moved reference (a path is planned anew from there)."""
        d = np.asarray(jump_ned, float)
        self.ref.p_ned = self.ref.p_ned + d
        self.ground_z_ned += float(d[2])
        step = self.step
        if step is None or not step.started or self.phase is Phase.DISARMED:
            return
        if isinstance(step, (HoldStep, LandStep)):
            step.follow_reset(self, d)
        else:
            step.start(self, state)

    def run(self, steps, name: str = "") -> None:
        """Fly ``steps`` (an iterable or generator of :class:`Step`) from the next frame."""
        self.program = iter(steps)
        self.program_name = name
        self.step = None

    def takeoff(self, state: VehicleState, alt_m: float | None = None) -> None:
        if self.phase is Phase.DISARMED:
            self.arm(state)
        self.target_alt_m = self.params.takeoff_alt_m if alt_m is None else alt_m
        self.run([TakeoffStep(self.target_alt_m), HoldStep()], "takeoff")

    def hold(self, state: VehicleState, heading_rad: float | None = None) -> None:
        """Hold the position found now (airborne start) or brake and hold, paper §4.1."""
        if self.phase is Phase.DISARMED:         # airborne start: armed where it is
            self.phase = Phase.AIRBORNE
            self.ref = Reference(state.p_ned.copy(), np.zeros(3), state.yaw_rad, True)
            if heading_rad is not None:
                self.ref.heading_rad = heading_rad
        if self.phase is Phase.ARMED:
            return
        self.run([HoldStep(heading_rad=None)], "hold")

    def land(self, state: VehicleState) -> None:
        if self.in_air:
            self.run([LandStep()], "land")

    # --- helpers for the steps ---------------------------------------------------------------
    def start_point(self, state: VehicleState):
        """(p, v) a new step starts from: the reference if valid, else the estimate."""
        if self.ref.valid:
            return self.ref.p_ned.copy(), self.ref.v_ned.copy()
        self.ref = Reference(state.p_ned.copy(), state.v_ned.copy(), self.ref.heading_rad, True)
        if self.setpoint is None:
            self.ref.heading_rad = state.yaw_rad
        return state.p_ned.copy(), state.v_ned.copy()

    def caps(self, cruise=None, climb=None, descent=None) -> SpeedCaps:
        p = self.param
        return SpeedCaps(min(cruise if cruise is not None else p("MPC_XY_CRUISE"),
                             p("MPC_XY_VEL_MAX"), V_GRID[1]),
                         min(climb if climb is not None else p("MPC_Z_VEL_MAX_UP"), VZ_GRID[1]),
                         min(descent if descent is not None else p("MPC_Z_VEL_MAX_DN"),
                             -VZ_GRID[0]),
                         p("MPC_ACC_LAT"))

    def limits(self) -> MotionLimits:
        return MotionLimits(self.param("MPC_ACC_HOR"), self.param("MPC_JERK_AUTO"))

    def vertical_limits(self) -> MotionLimits:
        return MotionLimits(min(self.param("MPC_ACC_HOR"), 1.0), self.param("MPC_JERK_AUTO"))

    def trajectory(self, path: Path, caps, t0: float, heading: float,
                   stops=None) -> Trajectory:
        zones = path.zones(caps)
        vertical = all(abs(p.sample(0.0)[1][2]) > 0.999 for p in path.pieces)
        lim = self.vertical_limits() if vertical else self.limits()
        return Trajectory(path, plan_profile(zones, lim, 0.0, set(stops or ())), t0, heading,
                          zones)

    def brake_trajectory(self, p0, v0, heading: float, t0: float) -> Trajectory | None:
        """A stop along the current velocity (jerk-limited, from zero acceleration), r kept at
        ``heading``; None when already (nearly) at rest."""
        speed = float(np.linalg.norm(v0))
        if speed < 0.05:
            return None
        lim = self.limits()
        d = change_distance(speed, 0.0, lim)
        line = Line(p0, np.asarray(p0, float) + np.asarray(v0, float) / speed * d)
        try:
            prof = plan_profile([Zone(line.length_m, speed)], lim, speed)
        except ProfileError:                       # round-off: give it a hair more room
            line = Line(p0, np.asarray(p0, float) + np.asarray(v0, float) / speed * d * 1.001)
            prof = plan_profile([Zone(line.length_m, speed)], lim, speed)
        traj = Trajectory(Path([line]), prof, t0, heading)
        traj.fixed_heading = heading
        return traj

    def hover_setpoint(self, p_ned, heading: float, v_ned=None, climb: float = 0.0) -> Setpoint:
        """Hover mode (paper §4.1) at ``p_ned`` with r level at ``heading``; with
        ``QS_POS_INT`` the hold mode, the hover design with ∫(p − p_ref) (not the paper's)."""
        p = np.asarray(p_ned, float).copy()
        v = np.zeros(3) if v_ned is None else np.asarray(v_ned, float)
        self.ref = Reference(p, v.copy(), heading, True)
        mode = "hold" if self.param("QS_POS_INT") >= 0.5 else "hover"
        return Setpoint(mode, yaw_frame(heading), np.zeros(3), 0.0, climb, p, v)

    def auto_setpoint(self, rp: RefPoint) -> Setpoint:
        """Automatic mode about the working point (speed along h, climb) of the reference,
        r yawed to ``rp.heading_rad`` and tilted by the reference acceleration (the thrust
        direction that produces it), so the attitude error is zero on the reference."""
        psi = rp.heading_rad
        c, s = math.cos(psi), math.sin(psi)
        a = rp.a_ned
        a_fwd, a_right = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        g_eff = max(G_M_S2 - a[2], 1.0)
        pitch = -math.atan2(a_fwd, g_eff)
        roll = math.atan2(a_right * math.cos(pitch), g_eff)
        v = rp.v_ned
        speed = c * v[0] + s * v[1]
        self.ref = Reference(rp.p_ned.copy(), v.copy(), psi, True)
        thrust = math.sqrt(a_fwd * a_fwd + a_right * a_right + g_eff * g_eff) - G_M_S2
        return Setpoint("automatic", tilted_frame(psi, pitch, roll), np.zeros(3), speed, -v[2],
                        rp.p_ned.copy(), v.copy(), thrust)

    def operator_setpoint(self, R_ir, z_ref: float, climb: float, v_z_ref: float | None = None
                          ) -> Setpoint:
        """Operator mode (paper §4.2): r's attitude given, height by the z integral."""
        psi = math.atan2(R_ir[1, 0], R_ir[0, 0])
        self.ref = Reference(np.array([0.0, 0.0, z_ref]), np.zeros(3), psi, False)
        vz = -climb if v_z_ref is None else v_z_ref
        sp = Setpoint("operator", np.asarray(R_ir, float), np.zeros(3), 0.0, climb,
                      np.array([0.0, 0.0, z_ref]), np.array([0.0, 0.0, vz]))
        sp.integrate = self.param("QS_OP_ZINT") >= 0.5
        return sp

    # --- per frame ----------------------------------------------------------------------------
    def _advance(self, state: VehicleState) -> None:
        self.step = None
        if self.program is not None:
            try:
                self.step = next(self.program)
            except StopIteration:
                self.program = None
                self.emit(f"program_done:{self.program_name}")
        if self.step is None and self.in_air:
            self.step = HoldStep()                 # nothing left to do: hold here
        if self.step is not None:
            # Fixed: a landing left for another step (Position after a Return's descent)
            # kept the phase LAND, so the vehicle reported LANDING and every later Hold or
            # Return failsafe was dropped as "already landing"; a LandStep sets it again.
            if self.phase is Phase.LAND:
                self.phase = Phase.AIRBORNE
            self.step.start(self, state)
            self.step.started = True

    def update(self, state: VehicleState, dt: float) -> Setpoint | None:
        """The setpoint for this frame, or None for motors off."""
        self.t_s = state.t_s
        if self.phase is Phase.DISARMED:
            self._R_prev = None
            return None
        if self.step is None or self.step.done:
            self._advance(state)
        sp = None
        for _ in range(8):                         # steps that finish at once hand on
            step = self.step
            if step is None or self.phase is Phase.DISARMED:
                sp = None
                break
            sp = step.update(self, state, dt)
            if self.phase is Phase.DISARMED or self.step is not step or not step.done:
                break
            self._advance(state)
        if sp is None:
            self._R_prev = None
            self._wp = None
            self.setpoint = None
            return None
        self._finish(sp, dt)
        self.setpoint = sp
        return sp

    def _finish(self, sp: Setpoint, dt: float) -> None:
        """Working point on the grid and slewed; ω_{r/i} from successive headings of r."""
        V = min(max(sp.speed_m_s, V_GRID[0]), V_GRID[1])
        Vz = min(max(sp.climb_m_s, VZ_GRID[0]), VZ_GRID[1])
        if self._wp is not None and dt > 0 and sp.mode == self._wp_mode:
            step = self.params.wp_slew_m_s2 * dt
            V = self._wp[0] + min(max(V - self._wp[0], -step), step)
            Vz = self._wp[1] + min(max(Vz - self._wp[1], -step), step)
        self._wp = (V, Vz)
        self._wp_mode = sp.mode
        sp.speed_m_s, sp.climb_m_s = V, Vz
        # ω_{r/i} fed forward: r's full rate (the heading rate of turns and the helix, the
        # tilt rate of the acceleration feed-forward and the filtered sticks) from
        # successive R_ir; it halves the lag behind a speed change (measured on the §4.3
        # profile: 2 % instead of 8 % overshoot of the speed), at the price of a step of
        # the motor commands (≤ 0.7 V) where a profile's jerk steps.  With feed_tilt_rate
        # off only the heading rate is fed.  A change of R_ir beyond rate_step_rad in one
        # frame is a step of the reference, not a rate.
        w = np.zeros(3)
        psi = math.atan2(sp.R_ir[1, 0], sp.R_ir[0, 0])
        if self._R_prev is not None and dt > 0 and self.params.feed_tilt_rate:
            # the rotation vector of W = R_prevᵀ R_ir (small: its skew part), in floats
            a, b = self._R_prev.tolist(), sp.R_ir.tolist()
            wx = 0.5 * sum(a[k][2] * b[k][1] - a[k][1] * b[k][2] for k in range(3))
            wy = 0.5 * sum(a[k][0] * b[k][2] - a[k][2] * b[k][0] for k in range(3))
            wz = 0.5 * sum(a[k][1] * b[k][0] - a[k][0] * b[k][1] for k in range(3))
            if math.sqrt(wx * wx + wy * wy + wz * wz) <= self.params.rate_step_rad:
                w = np.array((wx / dt, wy / dt, wz / dt))
        elif self._R_prev is not None and dt > 0:
            dpsi = wrap_pi(psi - math.atan2(self._R_prev[1, 0], self._R_prev[0, 0]))
            if abs(dpsi) <= self.params.rate_step_rad:        # else a step, not a rate
                w = sp.R_ir[2, :] * (dpsi / dt)               # R_irᵀ (0, 0, ψ̇)
        sp.w_ri_r = w
        self._R_prev = sp.R_ir
