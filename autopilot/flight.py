"""The upper level of the controller: turns sticks, missions and commands into a :class:`Setpoint`.

It decides the reference frame's orientation R_ir (and its rate), the working
point (speed along h, climb rate) and the reference position/velocity; the
LQR below (:mod:`autopilot.control`) does the rest (paper §3.2)::

    commander ──program (iterator of steps)──▶ FlightLogic ──Setpoint──▶ LqrController
                                                 │      ▲
                        step.update(fl, state, dt)      StepOutput(setpoint, ref, event, ground)
                                                 ▼      │
                                                the step

        Hold      hover at a point (paper §4.1), r turned on the spot by a jerk-limited profile
        Path      automatic mode along a Trajectory (paper §4.3): r yawed along the path and
                  tilted by the reference acceleration, working point = (speed along h, climb)
        Takeoff   a vertical Path from the ground
        Land      descent (fast, then MPC_LAND_SPEED), touchdown detection, auto-disarm;
                  "blind" (GPS lost): operator mode, level r, no horizontal feedback
        Operator  sticks set r's tilt and yaw rate, throttle a climb rate (paper §4.2);
                  POSITION flavour: cyclic released → brake along a profile, then hover
        Offboard  guided position/velocity targets (accel-limited reference) or attitude

Who owns what: the steps (:mod:`autopilot.flight_steps`,
:mod:`autopilot.flight_pilot_steps`) keep their own progress and
return what they ask for; :class:`FlightLogic` alone changes the reference, the phase
(only along the arrows of the diagram in :mod:`autopilot.flight_state`, through
:func:`~autopilot.flight_state.next_phase`), the ground and home.  Its constants are
:class:`FlightConstants` (``fl.constants``); the user parameters, under PX4's names,
are read with ``fl.param("NAME")`` (:mod:`autopilot.flight_params`).

Every step starts from the last reference (position, velocity, heading) when it
is valid, so consecutive steps join without a bump; after operator mode the
horizontal reference is not valid and the next step starts from the estimate.
Working points are clamped to the schedule's grid and slewed (no bumps), and
ω_{r/i} is the finite difference of successive R_ir (a step in R_ir is a step,
not a rate).  Everything runs on the plant's simulated time passed in.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from .attitude import heading_of_dcm
from .control import Setpoint, yaw_frame
from .flight_params import ParamView
from .flight_state import (FlightConstants, OffboardTarget, Phase, PhaseError, PhaseEvent,
                           Reference, StepOutput, Sticks, VehicleState, next_phase, tilted_frame)
from .flight_pilot_steps import OffboardStep, OperatorStage, OperatorStep
from .flight_steps import FollowStage, FollowStep, HoldStep, LandStep, Step, TakeoffStep
from .hover_thrust import HoverThrust
from .trajectory import (G_M_S2, Line, MotionLimits, Path, ProfileError, RefPoint, SpeedCaps,
                         Trajectory, Zone, change_distance, plan_profile, wrap_pi)

__all__ = ["FlightLogic", "FlightConstants", "Phase", "PhaseEvent", "PhaseError", "Reference",
           "StepOutput", "Sticks", "OffboardTarget", "VehicleState", "tilted_frame", "Step",
           "FollowStep", "FollowStage", "HoldStep", "TakeoffStep", "LandStep", "OperatorStep",
           "OperatorStage", "OffboardStep", "V_GRID", "VZ_GRID"]

log = logging.getLogger(__name__)

V_GRID = (0.0, 3.0)          # working-point grid of the schedule (autopilot.schedule)
VZ_GRID = (-1.0, 1.0)


# --- the flight logic ------------------------------------------------------------------------
class FlightLogic:
    """Phases, the current program of steps and the reference; one :meth:`update` per frame."""

    def __init__(self, constants: FlightConstants = FlightConstants(), param=None):
        self.constants = constants
        self.param = param if param is not None else ParamView()      # user parameters
        self.phase = Phase.DISARMED
        self.phase_errors = 0             # refused transitions (defects; see _transition)
        self.setpoint: Setpoint | None = None
        self.step: Step | None = None
        self.program = None
        self.program_name = ""
        self.ref = Reference(np.zeros(3), np.zeros(3))
        self.ground_z_ned = -constants.gear_height_m
        self.home_ned = np.array([0.0, 0.0, -constants.gear_height_m])
        self.home_manual = False          # DO_SET_HOME: arming does not move home
        self.sticks: Sticks | None = None
        self.offboard: OffboardTarget | None = None
        self.events: deque = deque(maxlen=256)      # (t_s, name) for the commander
        self.t_s = 0.0
        self._R_prev = None
        self._wp = None
        self._wp_mode = None
        self.target_alt_m = constants.takeoff_alt_m
        # land detector inputs the app sets: ΣΩ² at hover (None: thrust unknown) and the
        # last accelerometer reading (body FRD, m/s²; None: not reported)
        self.hover_thrust: HoverThrust | None = None     # the land detector's T_hover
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

    # --- the phase and the step's output ---------------------------------------------------
    def _transition(self, event: PhaseEvent) -> None:
        """The one place the phase changes.  An arrow the diagram lacks is a defect of the
        flight logic: it is logged as an error, counted in ``phase_errors`` and refused (the
        phase stays), and the vehicle keeps flying; a flight controller that raised here
        would stop answering the plant and drop the vehicle."""
        try:
            phase = next_phase(self.phase, event)
        except PhaseError as exc:
            self.phase_errors += 1
            log.error("flight logic defect, transition refused: %s", exc)
            return
        if phase is not self.phase:
            log.debug("phase %s --%s--> %s", self.phase.name, event.value, phase.name)
        self.phase = phase

    def _commit(self, out: StepOutput) -> Setpoint | None:
        """Take a step's output: its reference, the ground it found, its phase event."""
        self.ref = out.ref
        if out.ground_z_ned is not None:
            self.ground_z_ned = out.ground_z_ned
        event = out.event
        if event is not None:
            if event is PhaseEvent.DISARM:
                self.disarm()
            elif event is PhaseEvent.TOUCHDOWN:
                self.motors_off_on_ground()
            else:
                self._transition(event)
        return out.setpoint

    # --- commands ---------------------------------------------------------------------------
    def arm(self, state: VehicleState) -> None:
        if self.phase is Phase.DISARMED:
            self._transition(PhaseEvent.ARM)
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
        self._transition(PhaseEvent.DISARM)
        self.program = None
        self.step = None
        self._R_prev = None
        self._wp = None
        log.info("disarmed")

    def motors_off_on_ground(self) -> None:
        """Touchdown: armed on the ground, motors off; the program goes on (auto-disarm)."""
        self._transition(PhaseEvent.TOUCHDOWN)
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
            self._commit(step.start(self, state, self.ref))

    def run(self, steps, name: str = "") -> None:
        """Fly ``steps`` (an iterable or generator of :class:`Step`) from the next frame."""
        self.program = iter(steps)
        self.program_name = name
        self.step = None

    def takeoff(self, state: VehicleState, alt_m: float | None = None) -> None:
        if self.phase is Phase.DISARMED:
            self.arm(state)
        self.target_alt_m = self.constants.takeoff_alt_m if alt_m is None else alt_m
        self.run([TakeoffStep(self.target_alt_m), HoldStep()], "takeoff")

    def hold(self, state: VehicleState, heading_rad: float | None = None) -> None:
        """Hold the position found now (airborne start) or brake and hold, paper §4.1."""
        if self.phase is Phase.DISARMED:         # airborne start: armed where it is
            self._transition(PhaseEvent.START_IN_AIR)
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
    def start_point(self, state: VehicleState, ref: Reference) -> Reference:
        """The reference a new step starts from: ``ref`` if valid, else the estimate (with
        ``ref``'s heading, or the vehicle's before the first setpoint)."""
        if ref.valid:
            return ref
        heading = state.yaw_rad if self.setpoint is None else ref.heading_rad
        return Reference(state.p_ned.copy(), state.v_ned.copy(), heading, True)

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
                          zones, turn_rate_rad_s=self.yaw_rate_auto_rad_s())

    def yaw_rate_auto_rad_s(self) -> float:
        """r's yaw rate in the automatic modes' turns on the spot (MPC_YAWRAUTO_MAX)."""
        return math.radians(self.param("MPC_YAWRAUTO_MAX"))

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
        mode = "hold" if self.param("QS_POS_INT") >= 0.5 else "hover"
        return Setpoint(mode, yaw_frame(heading), np.zeros(3), 0.0, climb, p, v)

    def auto_setpoint(self, rp: RefPoint) -> Setpoint:
        """Automatic mode about the working point (speed along h, climb) of the reference,
        r yawed to ``rp.heading_rad`` and tilted by the reference acceleration (the thrust
        direction that produces it), so the attitude error is zero on the reference; with
        ``QS_POS_INT`` the track mode, which adds ∫(p − p_ref) (not the paper's)."""
        psi = rp.heading_rad
        c, s = math.cos(psi), math.sin(psi)
        a = rp.a_ned
        a_fwd, a_right = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        g_eff = max(G_M_S2 - a[2], 1.0)
        pitch = -math.atan2(a_fwd, g_eff)
        roll = math.atan2(a_right * math.cos(pitch), g_eff)
        v = rp.v_ned
        speed = c * v[0] + s * v[1]
        thrust = math.sqrt(a_fwd * a_fwd + a_right * a_right + g_eff * g_eff) - G_M_S2
        mode = "track" if self.param("QS_POS_INT") >= 0.5 else "automatic"
        return Setpoint(mode, tilted_frame(psi, pitch, roll), np.zeros(3), speed, -v[2],
                        rp.p_ned.copy(), v.copy(), thrust)

    def operator_setpoint(self, R_ir, z_ref: float, climb: float, v_z_ref: float | None = None
                          ) -> Setpoint:
        """Operator mode (paper §4.2): r's attitude given, height by the z integral."""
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
            # a landing left for another step (Position after a Return's descent) is no
            # longer a landing: LANDING would be reported and the commander would drop
            # every Hold or Return failsafe as "already landing"; a LandStep lands again
            if self.phase is Phase.LAND:
                self._transition(PhaseEvent.RESUME)
            self._commit(self.step.start(self, state, self.ref))
            self.step.started = True

    def update(self, state: VehicleState, dt: float) -> Setpoint | None:
        """The setpoint for this frame, or None for motors off."""
        self.t_s = state.t_s
        if self.phase is Phase.DISARMED:
            self._R_prev = None
            return None
        if (self.phase is Phase.AIRBORNE and self.hover_thrust is not None
                and self.specific_force_b is not None):
            w = state.omega_rad_s
            self.hover_thrust.update(dt, float(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
                                               + w[3] * w[3]), float(self.specific_force_b[2]))
        if self.step is None or self.step.done:
            self._advance(state)
        sp = None
        for _ in range(8):                         # steps that finish at once hand on
            step = self.step
            if step is None or self.phase is Phase.DISARMED:
                sp = None
                break
            out = step.update(self, state, dt)
            if out.event is None and out.ground_z_ned is None:
                self.ref = out.ref                 # _commit's common case, without the call
                sp = out.setpoint
            else:
                sp = self._commit(out)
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
        """Working point on the grid and slewed; ω_{r/i} from successive headings of r;
        the mixer's priority (QS_MIX_PRIO)."""
        sp.attitude_priority = self.param("QS_MIX_PRIO") >= 0.5
        V = min(max(sp.speed_m_s, V_GRID[0]), V_GRID[1])
        Vz = min(max(sp.climb_m_s, VZ_GRID[0]), VZ_GRID[1])
        if self._wp is not None and dt > 0 and sp.mode == self._wp_mode:
            step = self.constants.wp_slew_m_s2 * dt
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
        if self._R_prev is not None and dt > 0 and self.constants.feed_tilt_rate:
            # the rotation vector of W = R_prevᵀ R_ir (small: its skew part), in floats:
            # w_x = ½ Σ_k (a_k2 b_k1 − a_k1 b_k2) and its cyclic permutations, row by row
            (a0, a1, a2), (b0, b1, b2) = self._R_prev.tolist(), sp.R_ir.tolist()
            wx = 0.5 * ((a0[2] * b0[1] - a0[1] * b0[2]) + (a1[2] * b1[1] - a1[1] * b1[2])
                        + (a2[2] * b2[1] - a2[1] * b2[2]))
            wy = 0.5 * ((a0[0] * b0[2] - a0[2] * b0[0]) + (a1[0] * b1[2] - a1[2] * b1[0])
                        + (a2[0] * b2[2] - a2[2] * b2[0]))
            wz = 0.5 * ((a0[1] * b0[0] - a0[0] * b0[1]) + (a1[1] * b1[0] - a1[0] * b1[1])
                        + (a2[1] * b2[0] - a2[0] * b2[1]))
            if math.sqrt(wx * wx + wy * wy + wz * wz) <= self.constants.rate_step_rad:
                w = np.array((wx / dt, wy / dt, wz / dt))
        elif self._R_prev is not None and dt > 0:
            dpsi = wrap_pi(heading_of_dcm(sp.R_ir) - heading_of_dcm(self._R_prev))
            if abs(dpsi) <= self.constants.rate_step_rad:     # else a step, not a rate
                w = sp.R_ir[2, :] * (dpsi / dt)               # R_irᵀ (0, 0, ψ̇)
        sp.w_ri_r = w
        self._R_prev = sp.R_ir
