"""The steps a pilot drives: the operator modes (the sticks, paper §4.2) and offboard
(a companion's guided targets).  Like every step (:mod:`autopilot.flight_steps`) they
return a :class:`~autopilot.flight_state.StepOutput` and change nothing of the flight
logic themselves."""

from __future__ import annotations

import enum
import math

import numpy as np

from .attitude import dcm_from_quat
from .flight_state import Phase, PhaseEvent, StepOutput, Sticks, tilted_frame
from .flight_steps import Step, automatic_output, hover_output, motors_off, operator_output
from .trajectory import RefPoint, wrap_pi


class OperatorStage(enum.Enum):
    """Where an :class:`OperatorStep` is: the sticks fly (MANUAL), or, cyclic released in
    the POSITION flavour, the reference brakes (BRAKE) and then hovers (HOLD)."""
    MANUAL = "manual"
    BRAKE = "brake"
    HOLD = "hold"


_MANUAL, _BRAKE, _HOLD = OperatorStage      # module names: a class lookup costs 80 ns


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
        self.stage = _MANUAL
        self.pitch = self.roll = 0.0
        self.heading = 0.0
        self.z_ref = 0.0
        self.climb = 0.0
        self._brake = None
        self._p_hold = None
        self._down_since = None
        self._landed_t = None
        self.thrust_ff = 0.0

    def start(self, fl, state, ref):
        self.heading = ref.heading_rad if ref.valid else state.yaw_rad
        self.z_ref = float(state.p_ned[2])
        self.climb = 0.0
        return StepOutput(None, ref)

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
        event = ground = None
        if fl.phase is Phase.ARMED:                 # on the ground: motors off until throttle up
            if climb_cmd <= 0.05:
                if self._landed_t is not None and \
                        t - self._landed_t >= fl.param("COM_DISARM_LAND"):
                    fl.emit("auto_disarmed")        # landed by the pilot: auto-disarm
                    self.done = True
                    return motors_off(fl, PhaseEvent.DISARM)
                return motors_off(fl)
            self._landed_t = None
            event, ground = PhaseEvent.LIFT_OFF, float(state.p_ned[2])
            self.z_ref = float(state.p_ned[2])
            self.heading = state.yaw_rad
        step = fl.constants.climb_slew_m_s2 * dt
        d_climb = min(max(climb_cmd - self.climb, -step), step)
        self.climb += d_climb
        self.z_ref -= self.climb * dt
        self.z_ref = min(max(self.z_ref, state.p_ned[2] - 1.0), state.p_ned[2] + 1.0)
        self.thrust_ff = d_climb / dt if dt > 0 else 0.0      # the climb rate's change
        dzy = fl.param("MPC_HOLD_DZ")
        yaw_in = 0.0 if abs(sk.yaw) <= dzy else (abs(sk.yaw) - dzy) / (1 - dzy) * math.copysign(1, sk.yaw)
        self.heading = wrap_pi(self.heading + yaw_in * math.radians(fl.param("MPC_MAN_Y_MAX")) * dt)
        # landing by throttle: descending commanded, vehicle stopped near the ground
        # (not in the lift-off frame: climb_cmd > 0 there)
        if climb_cmd < 0 and abs(state.v_ned[2]) < fl.constants.touchdown_speed_m_s and \
                state.p_ned[2] > fl.ground_z_ned - 0.3:
            if self._down_since is None:
                self._down_since = t
            elif t - self._down_since >= fl.constants.touchdown_time_s:
                fl.emit("landed")
                self._landed_t = t
                self._down_since = None
                return motors_off(fl, PhaseEvent.TOUCHDOWN)
        else:
            self._down_since = None
        out = self._setpoint(fl, state, dt, sk)
        if event is not None:
            out.event, out.ground_z_ned = event, ground
        return out

    def _setpoint(self, fl, state, dt, sk) -> StepOutput:
        t = state.t_s
        released = max(abs(sk.pitch), abs(sk.roll)) <= fl.param("MAN_DEADZONE")
        if self.position and released:
            if self.stage is _MANUAL:
                v_h = np.array([state.v_ned[0], state.v_ned[1], 0.0])
                p0 = np.array([state.p_ned[0], state.p_ned[1], self.z_ref])
                self._brake = fl.brake_trajectory(p0, v_h, self.heading, t)
                self._p_hold = p0
                self.stage = _BRAKE if self._brake is not None else _HOLD
            if self.stage is _BRAKE:
                rp = self._brake.sample(t)
                if rp.done:
                    self._p_hold = rp.p_ned.copy()
                    self.stage = _HOLD
                else:
                    p = rp.p_ned.copy()
                    p[2] = self.z_ref
                    v = rp.v_ned.copy()
                    v[2] = -self.climb
                    return automatic_output(fl, RefPoint(p, v, rp.a_ned, self.heading, rp.s_m,
                                                  rp.speed_m_s, False))
            p = self._p_hold.copy()
            p[2] = self.z_ref
            out = hover_output(fl, p, self.heading, v_ned=np.array([0.0, 0.0, -self.climb]),
                        climb=self.climb)
            out.setpoint.thrust_ff_m_s2 = self.thrust_ff
            return out
        if self.stage is not _MANUAL:
            self.stage = _MANUAL
            self.pitch = self.roll = 0.0
        tilt_max = math.radians(fl.param("MPC_MAN_TILT_MAX"))
        pitch_cmd, roll_cmd = -sk.pitch * tilt_max, sk.roll * tilt_max
        norm = math.hypot(pitch_cmd, roll_cmd)
        if norm > tilt_max:
            pitch_cmd, roll_cmd = pitch_cmd * tilt_max / norm, roll_cmd * tilt_max / norm
        alpha = dt / (fl.constants.stick_tau_s + dt)
        self.pitch += alpha * (pitch_cmd - self.pitch)
        self.roll += alpha * (roll_cmd - self.roll)
        out = operator_output(fl, tilted_frame(self.heading, self.pitch, self.roll), self.z_ref,
                       self.climb)
        out.setpoint.thrust_ff_m_s2 = self.thrust_ff
        return out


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

    def start(self, fl, state, ref):
        ref = fl.start_point(state, ref)        # valid from here on
        self.p, self.v, self.a = ref.p_ned.copy(), ref.v_ned.copy(), np.zeros(3)
        self.heading = ref.heading_rad
        self.z_ref = float(state.p_ned[2])
        return StepOutput(None, ref)

    def update(self, fl, state, dt):
        out = self._fly(fl, state, dt)
        if fl.phase is Phase.ARMED:
            out.event, out.ground_z_ned = PhaseEvent.LIFT_OFF, float(state.p_ned[2])
        return out

    def _fly(self, fl, state, dt):
        tgt = fl.offboard
        if tgt is not None and tgt.kind == "attitude":
            R_ned_b = np.array(dcm_from_quat(*tgt.q_ned_b)).reshape(3, 3)
            u = 2.0 * (min(max(tgt.thrust, 0.0), 1.0) - 0.5)
            cmd = u * (fl.param("MPC_Z_VEL_MAX_UP") if u > 0 else fl.param("MPC_Z_VEL_MAX_DN"))
            step = fl.constants.climb_slew_m_s2 * dt
            self.climb += min(max(cmd - self.climb, -step), step)
            self.z_ref -= self.climb * dt
            self.z_ref = min(max(self.z_ref, state.p_ned[2] - 1.0), state.p_ned[2] + 1.0)
            self.p = state.p_ned.copy()
            self.v = state.v_ned.copy()
            self.a = np.zeros(3)
            return operator_output(fl, R_ned_b, self.z_ref, self.climb)   # r = the target attitude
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
        return automatic_output(fl, RefPoint(self.p.copy(), self.v.copy(), self.a.copy(),
                                      self.heading, 0.0, float(np.linalg.norm(self.v)), False))
