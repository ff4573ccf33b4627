"""The lower level of the paper's controller: LQR about a working point, run every frame.

The upper level (:mod:`autopilot.flight`) hands over a :class:`Setpoint`:
the reference frame's orientation R_ir and rate, a working point (speed
along h, climb rate) and reference position/velocity.  This layer::

    estimate ──▶ x_c = [E123 of b vs r, ω_{b/r}, Ω, p^h, v^h]      (linearize.py)
             ──▶ mode feedback vector (position/velocity relative to the references)
             ──▶ u = clip(u0 − K (x − x0), 0, V_bus)                 (schedule.py gains)

Integral action (z in operator mode, the velocity channels in automatic
mode) uses conditional integration as anti-windup: an integrator is frozen
while any motor voltage is saturated.  A change of mode initialises the new
mode's integrators so the motor command does not jump (bumpless transfer);
a change of working point moves the interpolated gains continuously.

In automatic mode ∫(v^h − v_ref^h) dt is the position error against the
moving reference (docs/model.md §8), so on entry it starts as that error,
R_hi (p − p_ref), rather than by least squares: the upper level starts its
trajectories where the vehicle is, the law is then exactly the hover law
about the moving reference (the two designs have the same K), and a switch
hover ↔ automatic does not bump.  When r turns (the path's heading, the
paper's spiral) the integrators, components in h, are rotated with it.

Not the paper's (``QS_POS_INT``, ``QS_MIX_PRIO``): hold and track integrate
∫(p − p_ref) (track only across the reference's motion while it moves,
:func:`_across`), start it empty when entered from another mode and carry it
between each other (:meth:`LqrController._carried`); a command beyond the bus
is desaturated with the attitude first (:func:`desaturate`) instead of clipped
motor by motor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .attitude import heading_of_dcm
from .control_state import C_OMEGA, C_P, C_V, S_P, S_V, controller_state_list
from .lqr import LAYOUTS, POSITION_INTEGRAL_MODES, layout
from .schedule import ModeGains, Schedule

# modes whose integrators are the three components in h of a position error:
# ∫(v − v_ref) in automatic mode, ∫(p − p_ref) in hold and track
_H_INTEGRATORS = ("automatic",) + POSITION_INTEGRAL_MODES
# hold mode integrates a position error only within this band (2 × the Bryson table's
# position_max_m of 0.5 m); the held 4.6 m/s gust peaks at 0.28 m, well inside it
HOLD_INTEGRATION_BAND_M = 1.0
# the track mode integrates only across the reference's motion above this speed
TRACK_MOVING_M_S = 0.1
# each mode's plant states in the controller state
_PLANT_STATES = {mode: lay.plant_states for mode, lay in LAYOUTS.items()}


@dataclass
class Setpoint:
    """What the upper level asks of the LQR this frame (all NED unless named _h)."""
    mode: str = "hover"
    R_ir: np.ndarray = field(default_factory=lambda: np.eye(3))
    w_ri_r: np.ndarray = field(default_factory=lambda: np.zeros(3))
    speed_m_s: float = 0.0              # working point: speed along h
    climb_m_s: float = 0.0              # working point: climb rate, positive up
    p_ref_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_ref_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # thrust feed-forward: extra specific thrust (m/s², + = more) the reference's
    # acceleration needs beyond the working point's trim; it moves the trim's rotor
    # speeds and voltages to the steady state that gives it (the LQR then has no lag
    # to make up in the collective)
    thrust_ff_m_s2: float = 0.0
    integrate: bool = True              # False: integrators held at zero (QS_OP_ZINT = 0)
    # True: a command beyond [0, V_bus] keeps its attitude part (QS_MIX_PRIO = 1, see
    # desaturate); False: each motor clipped on its own, the paper's law
    attitude_priority: bool = False


class LqrController:
    """Gain-scheduled LQR with integrators, anti-windup and bumpless mode transfer."""

    def __init__(self, schedule: Schedule, integrator_limit: float = 5.0):
        self.schedule = schedule
        self.integrator_limit = integrator_limit
        self.mode: str | None = None
        self.integrators = np.zeros(0)
        self.u_last = None
        self.saturated = False
        self._gains_key = None
        self._gains: ModeGains | None = None
        self._heading = None              # ψ_ri of the last frame (automatic integrators)
        self._gains_last: ModeGains | None = None     # the law of the last frame
        self._ff_omega, self._ff_u = _thrust_ff_gains(schedule)

    def reset(self) -> None:
        self.mode = None
        self.integrators = np.zeros(0)
        self.u_last = None
        self._heading = None
        self._gains_last = None

    def gains(self, sp: Setpoint) -> ModeGains:
        key = (sp.mode, sp.speed_m_s, sp.climb_m_s)
        if key != self._gains_key:
            self._gains = self.schedule.gains(sp.mode, sp.speed_m_s, sp.climb_m_s)
            self._gains_key = key
        return self._gains

    def feedback(self, sp: Setpoint, x_sim: np.ndarray, gains: ModeGains) -> tuple:
        """The mode's feedback vector without integrators, references applied, and the
        position and velocity errors in h: three lists of floats (every frame: no numpy
        round trip for 3- to 16-vectors)."""
        # the controller state of the error against the references: p and v enter as
        # R_hi (p − p_ref) and R_hi (v − v_ref), components in h
        xs = np.asarray(x_sim, dtype=float).tolist()
        pn, pe, pd = sp.p_ref_ned.tolist()
        vn, ve, vd = sp.v_ref_ned.tolist()
        xs[S_P] -= pn
        xs[S_P + 1] -= pe
        xs[S_P + 2] -= pd
        xs[S_V] -= vn
        xs[S_V + 1] -= ve
        xs[S_V + 2] -= vd
        xc = controller_state_list(xs, sp.R_ir, sp.w_ri_r)
        p_err = xc[C_P:C_P + 3]
        v_err = xc[C_V:C_V + 3]
        # x0 holds the trim velocity of the working point: feed v - v_ref + v_trim.
        xc[C_V] += gains.speed_m_s
        xc[C_V + 2] -= gains.climb_m_s
        return [xc[k] for k in _PLANT_STATES[sp.mode]], p_err, v_err

    def command(self, sp: Setpoint, x_sim: np.ndarray, v_bus: float, dt: float) -> np.ndarray:
        """Motor voltages for this frame; integrates with step ``dt`` (s)."""
        gains = self.gains(sp)
        lay = layout(sp.mode)
        xp, p_err, v_err = self.feedback(sp, x_sim, gains)
        ni = len(lay.integrated)
        psi = heading_of_dcm(sp.R_ir)                 # ψ_ri (docs/model.md §1)
        if sp.mode != self.mode:
            if sp.mode == "automatic":
                self.integrators = np.clip(p_err, -self.integrator_limit, self.integrator_limit)
            elif sp.mode in POSITION_INTEGRAL_MODES and self.mode in POSITION_INTEGRAL_MODES:
                # hold ↔ track (a leg's end, the next leg): the integrators hold what the
                # vehicle has learned of a steady wind; the new design's get the values
                # whose term K_I ∫p makes the same voltages, so the wind stays compensated
                self.integrators = self._carried(gains, ni)
            elif sp.mode in POSITION_INTEGRAL_MODES:
                # ∫(p − p_ref) starts empty: it is zero on a vehicle at rest on its point in
                # still air, which is where Hold begins (after its brake). A bumpless start
                # would load it with the difference of two designs' proportional terms,
                # which then decays as a slow drift off the point (measured 4 cm/s 4 s
                # after a brake from 2 m/s). The step this leaves at the switch is the one
                # the hover design has always had there.
                self.integrators = np.zeros(ni)
            else:
                self.integrators = self._bumpless(gains, np.array(xp), ni)
            self.mode = sp.mode
        elif sp.mode in _H_INTEGRATORS and self._heading is not None and psi != self._heading:
            # the integrators are components in h: follow h as it turns
            c, s = math.cos(psi - self._heading), math.sin(psi - self._heading)
            ix, iy = self.integrators[0], self.integrators[1]
            self.integrators[0], self.integrators[1] = c * ix + s * iy, -s * ix + c * iy
        self._heading = psi
        x0, u0 = gains.x0, gains.u0
        if sp.thrust_ff_m_s2 and self._ff_omega is not None:
            x0 = x0.copy()
            x0[C_OMEGA:C_OMEGA + 4] += sp.thrust_ff_m_s2 * self._ff_omega
            u0 = u0 + sp.thrust_ff_m_s2 * self._ff_u
        x = np.array(xp + self.integrators.tolist()) if ni else np.array(xp)
        u_raw = (u0 - gains.K @ (x - x0)).tolist()
        # each motor within [0, V_bus] (a NaN stays NaN, and counts as saturated)
        u_list = [min(max(a, 0.0), v_bus) for a in u_raw]
        self.saturated = any(a != b for a, b in zip(u_list, u_raw))    # NaN != NaN
        if self.saturated and sp.attitude_priority:
            u = desaturate(np.array(u_raw), v_bus)
        else:
            u = np.array(u_list)
        if ni and not sp.integrate:
            self.integrators = np.zeros(ni)
        elif ni and not self.saturated:
            errs = [p_err[k - C_P] if k < C_V else v_err[k - C_V] for k in lay.integrated]
            if sp.mode in POSITION_INTEGRAL_MODES:
                # ∫p learns a steady disturbance (wind), not a transient: an axis whose
                # error is beyond twice the design's acceptable position excursion (a fall
                # after a sensor gap, a step of the point) does not integrate, or the
                # integral winds up over the climb back and overshoots
                errs = [0.0 if abs(e) > HOLD_INTEGRATION_BAND_M else e for e in errs]
                if sp.mode == "track":
                    errs = _across(errs, sp.v_ref_ned, psi)
            lim = self.integrator_limit
            self.integrators = np.array([min(max(i + dt * e, -lim), lim) for i, e in
                                         zip(self.integrators.tolist(), errs)])
        self.u_last = u
        self._gains_last = gains
        return u

    def _carried(self, gains: ModeGains, ni: int) -> np.ndarray:
        """The new design's ∫p giving the last frame's integral term K_I ∫p."""
        last = self._gains_last
        n_last = last.K.shape[1] - ni
        term = last.K[:, n_last:] @ self.integrators
        xi, *_ = np.linalg.lstsq(gains.K[:, gains.K.shape[1] - ni:], term, rcond=None)
        return np.clip(xi, -self.integrator_limit, self.integrator_limit)

    def _bumpless(self, gains: ModeGains, xp: np.ndarray, ni: int) -> np.ndarray:
        """Integrator values that make the new mode's command equal the last one."""
        if ni == 0:
            return np.zeros(0)
        if self.u_last is None:
            return np.zeros(ni)
        n = len(xp)
        K_p, K_i = gains.K[:, :n], gains.K[:, n:]
        target = gains.u0 - K_p @ (xp - gains.x0[:n]) - self.u_last
        xi, *_ = np.linalg.lstsq(K_i, target, rcond=None)
        return np.clip(xi, -self.integrator_limit, self.integrator_limit)


# the yaw pattern of the four motors (rotors 1 and 3 spin one way, 2 and 4 the other)
_YAW = np.array([1.0, -1.0, 1.0, -1.0])


def desaturate(u_raw: np.ndarray, v_bus: float) -> np.ndarray:
    """Motor voltages within [0, V_bus] that keep the attitude part of ``u_raw``.

    Clipping each motor on its own (the paper's law) throws the differential part away
    exactly when it is needed: in the catch after a sensor gap every motor asked for
    more than V_bus, all four sat at V_bus, the vehicle had no attitude control left and
    tumbled.  Here the command is split into its collective (the mean), its yaw part
    (on :data:`_YAW`) and the rest (roll and pitch).  The collective gives way first;
    if the differential alone spans more than V_bus, the yaw part is shrunk, and then,
    if still needed, roll and pitch are scaled together (PX4's mixer makes the same
    choices).  A command within [0, V_bus] is returned unchanged.
    """
    mean = float(np.mean(u_raw))
    d = u_raw - mean
    d_yaw = _YAW * (float(d @ _YAW) / 4.0)
    d_rp = d - d_yaw
    if np.ptp(d) > v_bus:
        if np.ptp(d_rp) >= v_bus:
            d = d_rp * (v_bus / np.ptp(d_rp))
        else:
            lo, hi = 0.0, 1.0                  # the largest yaw fraction that fits
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.ptp(d_rp + mid * d_yaw) <= v_bus else (lo, mid)
            d = d_rp + lo * d_yaw
    collective = min(max(mean, -float(np.min(d))), v_bus - float(np.max(d)))
    return np.minimum(np.maximum(collective + d, 0.0), v_bus)


def _across(errs: list, v_ref_ned: np.ndarray, psi: float) -> list:
    """``errs`` (components in h) less their part along the reference's motion: on a leg the
    track mode integrates the error across the path only.  Along it, the lag of the
    vehicle behind an accelerating reference would wind ∫p up over every speed change
    and unwind it slowly after (its pole is 0.26 rad/s); a steady wind along the path
    leaves a lag there, which the hold at the leg's end removes.  At rest (a corner's
    turn, the end) every axis integrates."""
    vn, ve, vd = v_ref_ned.tolist()
    speed = math.sqrt(vn * vn + ve * ve + vd * vd)
    if speed < TRACK_MOVING_M_S:
        return errs
    c, s = math.cos(psi), math.sin(psi)
    u = [(c * vn + s * ve) / speed, (-s * vn + c * ve) / speed, vd / speed]
    along = errs[0] * u[0] + errs[1] * u[1] + errs[2] * u[2]
    return [e - uk * along for e, uk in zip(errs, u)]


def _thrust_ff_gains(schedule):
    """(ΔΩ, Δu) per m/s² of extra thrust: the steady state of the rotor and motor rows of
    the hover linearization, the same ΔΩ on every rotor (pure collective)."""
    try:
        i = list(schedule.speeds).index(0.0)
        j = list(schedule.climbs).index(0.0)
        A, B = schedule.A[i, j], schedule.B[i, j]
    except (AttributeError, ValueError, IndexError, TypeError):
        return None, None
    d_omega = -1.0 / float(np.sum(A[C_V + 2, C_OMEGA:C_OMEGA + 4]))    # v̇_z per Ω, all rotors
    ones = np.ones(4) * d_omega
    d_u = -np.linalg.solve(B[C_OMEGA:C_OMEGA + 4], A[C_OMEGA:C_OMEGA + 4, C_OMEGA:C_OMEGA + 4] @ ones)
    return ones, d_u


def yaw_frame(psi: float) -> np.ndarray:
    """R_ir of a level reference frame with heading ψ (rad): R3(ψ)ᵀ."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
