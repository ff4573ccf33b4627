"""The autopilot process: flies the plant over its HIL link, on the plant's clock.

One control step per HIL_SENSOR frame::

    frame (RAW_RPM, ODOMETRY, HIL_GPS, BATTERY_STATUS, ..., HIL_SENSOR)
      ──▶ estimator (EKF on the sensors, or the plant's truth)
      ──▶ flight logic (phase, reference frame, working point)  ──▶ Setpoint
      ──▶ LQR (u = clip(u0 − K(x − x0), 0, V_bus))
      ──▶ HIL_ACTUATOR_CONTROLS(time_usec = the frame's, controls = u / V_bus)

Time is the frame's ``time_usec``, never the wall clock: in lockstep every
frame is answered (a resent frame, recognised by its ``time_usec``, gets the
same answer again), so the plant never stalls.

Sensor gaps: a frame whose ``time_usec`` is more than :data:`GAP_FRAMES`
frame periods after the previous one ends a gap (frames lost, or not sent).
The estimator is told (it must not extrapolate a stale state: the EKF grows its
covariances by what the gap allows and re-initialises from the next baro sample,
GPS fixes and GPS tilt window; autopilot/estimator.py, "Sensor gaps"), the control step
runs with one nominal frame period (its integrators never see the gap), and the
commander announces it and holds, or descends without position feedback when
the estimate is not good (:meth:`autopilot.commander.Commander.sensor_gap`).
For :data:`GAP_RECOVERY_S` of simulated time afterwards SYS_STATUS reports the
AHRS and the controls as unhealthy.

An airborne start on the EKF: the EKF aligns at rest, and its height is measured
from where it aligned, so a vehicle started in the air cannot wait for it (it
fell 10 m to the ground while the filter converged).  Until the EKF is ready the
controller flies on the plant's truth (ODOMETRY, which every frame carries); a
steady hover is still enough for the EKF's alignment (the accelerometer reads
the specific force of rest).  When it is ready, the EKF's origin moves to the
plant's home (from HIL_STATE_QUATERNION and the truth's position), so both
frames are one and the hand-over is not a reset, and the controller flies on the
EKF from then on.  The hand-over moves the vehicle by the EKF's error at that
moment (GPS-limited: 0.9 m in height, 0.3 m across, seed 7).  On the ground
nothing of this applies: the EKF converges before arming.
"""

from __future__ import annotations

import logging
import math
import select
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink
from sitl.spare_cpu import PollGate, SpareCpu

from .attitude import dcm_from_quat
from .commander import EARTH_RADIUS_M, LANDED_ON_GROUND, SEV_WARNING, Commander
from .control import LqrController
from .control_log import ControlLog
from .rotor_filter import RotorSpeedFilter
from .sensor_failures import SensorFailures
from .flight import FlightConstants, FlightLogic, Phase, VehicleState
from .flight_params import ParamView
from .hover_thrust import HoverThrust
from .mavlink_io import ActuatorPacker, DatagramTransport, MavSocket

log = logging.getLogger(__name__)

PLANT_PORT = 4560
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = 1
RPM_TO_RAD_S = math.pi / 30.0
GAP_FRAMES = 5                  # a time_usec step of more than 5 frame periods is a gap
GAP_RECOVERY_S = 2.0            # simulated s after a gap reported as degraded
_ZERO12 = [0.0] * 12


@dataclass(frozen=True)
class AutopilotConfig:
    instance: int = 0
    plant_host: str = "127.0.0.1"
    plant_port: int = PLANT_PORT
    estimator: str = "ekf"            # "ekf" on the sensors, or "truth" (the paper's assumption)
    start_airborne: bool = False      # armed at start, holding where it finds itself (on
    # the EKF: flown on the plant's truth until the EKF has aligned in the hover)
    auto_takeoff_alt_m: float | None = None   # arm and take off when ready (no GCS needed)
    hold_heading_deg: float | None = None     # airborne start: heading to hold (None: current)
    run_dir: Path | None = None               # control log (and the MAVLink face's tlog)
    v_bus_nominal: float = 12.6
    # after answering a frame, poll for the next one this long before blocking, while
    # frames come back within it (lockstep: a blocked process wakes 50-100 µs late on a
    # VM); real-time frames, 4 ms apart, never engage it; 0: always block
    spin_s: float = 0.0


class TruthSource:
    """The plant's full-precision truth (ODOMETRY each frame), as the paper assumes."""

    def __init__(self):
        self.p = None
        self.v = np.zeros(3)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.w = np.zeros(3)

    def on_odometry(self, m) -> None:
        q0, q1, q2, q3 = m.q
        vx, vy, vz = m.vx, m.vy, m.vz                   # ODOMETRY velocity is body FRD
        vals = (q0, q1, q2, q3, m.x, m.y, m.z, vx, vy, vz, m.rollspeed, m.pitchspeed,
                m.yawspeed)
        n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        if not (math.isfinite(sum(vals)) and n > 0.0):      # NaN or inf anywhere
            return
        q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
        r = dcm_from_quat(q0, q1, q2, q3)                # v_ned = R_ib v_b
        self.v = np.array((r[0] * vx + r[1] * vy + r[2] * vz, r[3] * vx + r[4] * vy + r[5] * vz,
                           r[6] * vx + r[7] * vy + r[8] * vz))
        self.p = np.array((m.x, m.y, m.z))
        self.q = np.array((q0, q1, q2, q3))
        self.w = np.array((m.rollspeed, m.pitchspeed, m.yawspeed))

    def ready(self) -> bool:
        return self.p is not None

    def after_gap(self, gap_s: float) -> None:
        """Nothing to do: the next ODOMETRY is the truth again."""

    def attitude_ok(self) -> bool:
        return self.ready()

    def health_reasons(self) -> list[str]:
        return [] if self.ready() else ["no truth from the plant yet"]


class EkfSource:
    """The estimator on the simulated sensors (autopilot.estimator)."""

    def __init__(self):
        from .estimator import Estimator
        self.est = Estimator()

    def on_gps(self, m) -> None:
        self.est.update_gps(m.time_usec * 1e-6, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                            np.array([m.vn, m.ve, m.vd]) * 0.01, m.fix_type,
                            m.satellites_visible, eph_m=m.eph * 0.01, epv_m=m.epv * 0.01)

    def on_sensor(self, m) -> None:
        f = m.fields_updated
        mag = np.array([m.xmag, m.ymag, m.zmag]) if f & 0x1C0 else None
        baro = m.pressure_alt if f & 0x800 else None
        self.est.update_imu(m.time_usec * 1e-6, np.array([m.xacc, m.yacc, m.zacc]),
                            np.array([m.xgyro, m.ygyro, m.zgyro]), mag, baro)

    def ready(self) -> bool:
        return bool(self.est.health().converged)

    def after_gap(self, gap_s: float) -> None:
        self.est.reset_after_gap(gap_s)

    def attitude_ok(self) -> bool:
        return bool(self.est.health().attitude_ok)

    def health_reasons(self) -> list[str]:
        return list(self.est.health().reasons)


class Autopilot:
    """The flight controller on its HIL link."""

    def __init__(self, cfg: AutopilotConfig, schedule,
                 flight_constants: FlightConstants = FlightConstants(),
                 hil: DatagramTransport | None = None, spare_cpu: PollGate | None = None):
        """``hil``: the HIL link's transport (default a UDP socket on a free loopback port;
        the in-process loop passes its memory wire). :meth:`run` needs the UDP one.
        ``spare_cpu``: whether to poll in lockstep now (default: while this process does
        not wait for a CPU, :class:`sitl.spare_cpu.SpareCpu`)."""
        self.cfg = cfg
        self.spare_cpu = spare_cpu if spare_cpu is not None else SpareCpu()
        self.system_id = 1 + cfg.instance
        self.hil = MavSocket("127.0.0.1", 0, self.system_id, mavlink.MAV_COMP_ID_AUTOPILOT1,
                             transport=hil)
        self.hil.use_frame_decoder()
        self._actuators = ActuatorPacker(self.hil)
        self.plant_addr = (cfg.plant_host, cfg.plant_port + cfg.instance)
        self.controller = LqrController(schedule)
        # the user parameters (defaults until the MAVLink face installs its registry), read by
        # the flight logic and the Commander alike
        self.flight = FlightLogic(flight_constants, param=ParamView())
        # the land detector's thrust reference: ΣΩ² at the hover trim (V = 0, V_z = 0)
        i_v = int(np.argmin(np.abs(schedule.speeds)))
        i_z = int(np.argmin(np.abs(schedule.climbs)))
        # at first, learned in flight (autopilot.hover_thrust)
        self.flight.hover_thrust = HoverThrust(
            float(np.sum(np.asarray(schedule.omega[i_v, i_z]) ** 2)))
        self.source = TruthSource() if cfg.estimator == "truth" else EkfSource()
        self.truth = self.source if cfg.estimator == "truth" else TruthSource()
        self.use_truth = cfg.estimator == "truth"
        self.rotor_filter = RotorSpeedFilter(schedule)
        self.omega = np.zeros(4)
        self.v_bus = cfg.v_bus_nominal
        self.last_frame_us = -1
        self.last_answer = b""
        self.frames = 0
        self.duplicates = 0
        self.frame_period_us = None       # the plant's frame period (smallest step seen)
        self.sensor_gaps = 0              # gaps detected (see the module docstring)
        self.gap_s = 0.0                  # length of the last one, s
        self.gap_end_s = -math.inf        # simulated time it ended
        self.rejected = 0
        self.running = True
        self.u = np.zeros(4)
        self.state: VehicleState | None = None
        self.frame_hooks = []             # callables(autopilot) run after each control step
        self.notices: list[str] = []      # start-up problems the user must see (launchers)
        self._truth_home = None
        # an airborne start on the EKF flies on the plant's truth until the EKF has aligned
        # in the hover, then moves the EKF's origin to the plant's home and hands over
        self.bridging = cfg.start_airborne and cfg.estimator == "ekf"
        self._started = False
        # GPS receiver and battery as the plant reports them (failsafes, pre-arm checks)
        self.gps_fix_type: int | None = None      # last HIL_GPS fix_type
        self.gps_t_s: float | None = None         # its time (plant clock)
        # the charge as the battery's fuel gauge reports it: NAMED_VALUE_FLOAT "BAT_SOC" (exact),
        # else BATTERY_STATUS battery_remaining / 100 (whole percent)
        self.battery_fraction: float | None = None
        self._battery_exact = False
        self.sensor_failures = SensorFailures()   # as the plant reports them (SIM_FAIL)
        self._reset_counts: tuple[int, int] | None = None   # the EKF's position resets
        self.commander = Commander(self, self.flight.param)
        # listeners on the HIL link (the MAVLink face's tap): see add_hil_listener
        self._hil_listeners: list = []
        self.log = ControlLog(cfg.run_dir / "control.npy") if cfg.run_dir else None

    def stop(self, *_args) -> None:
        self.running = False

    # --- frame handling ------------------------------------------------------------------
    def add_hil_listener(self, listener) -> None:
        """``listener.accepts(addr)`` is asked before each datagram from the HIL link is
        handled (False drops it: the MAVLink face keeps strangers off the HIL port) and
        ``listener.on_hil(msgs)`` gets its messages after (what the face reports and routes;
        see :class:`autopilot.vehicle_api.HilListener`)."""
        self._hil_listeners.append(listener)
        self._bind_hil_listeners()

    def remove_hil_listener(self, listener) -> None:
        self._hil_listeners.remove(listener)
        self._bind_hil_listeners()

    @property
    def hil_listeners(self) -> tuple:
        return tuple(self._hil_listeners)

    def _bind_hil_listeners(self) -> None:
        # their bound methods, looked up once: hil_datagram runs for every datagram
        self._hil_gates = tuple(l.accepts for l in self._hil_listeners)
        self._hil_after = tuple(l.on_hil for l in self._hil_listeners)

    def hil_datagram(self, msgs, addr) -> None:
        """One datagram from the HIL link: the listeners' gate, :meth:`handle`, the listeners."""
        for accepts in self._hil_gates:
            if not accepts(addr):
                return
        self.handle(msgs, addr)
        for on_hil in self._hil_after:
            on_hil(msgs)

    def handle(self, msgs, addr) -> None:
        # A resent lockstep frame (the plant got no answer): the same bytes again, recognised
        # by the HIL_SENSOR that closes it. Only the answer is sent again; its RAW_RPM,
        # HIL_GPS, ... were used the first time and must not reach the rotor filter or the
        # EKF twice (a second GPS fix fused, a second rotor correction: a run with a resend
        # would differ from one without).
        for m in reversed(msgs):          # the HIL_SENSOR is the last message of a frame
            if m.get_type() == "HIL_SENSOR":
                if m.time_usec <= self.last_frame_us:
                    self.on_frame(m)
                    return
                break
        for m in msgs:
            kind = m.get_type()
            if kind == "RAW_RPM":
                # the rotor speed sensor (noisy, docs/model.md §9): the EKF mode's rotor speeds
                if (not self.use_truth and 0 <= m.index < 4
                        and math.isfinite(m.frequency)):
                    self.rotor_filter.correct(m.index, max(m.frequency, 0.0) * RPM_TO_RAD_S)
                    self._rpm_fresh = True          # read out once, at the frame's end
            elif kind == "ESC_TELEMETRY_1_TO_4":
                # the ESCs' exact rotor speeds: the truth mode's, as the paper assumes
                if self.use_truth:
                    for j in range(4):
                        self.omega[j] = m.rpm[j] * RPM_TO_RAD_S
            elif kind == "ODOMETRY":
                self.truth.on_odometry(m)
            elif kind == "HIL_GPS":
                self.gps_fix_type, self.gps_t_s = int(m.fix_type), m.time_usec * 1e-6
                if isinstance(self.source, EkfSource):
                    self.source.on_gps(m)
            elif kind == "HIL_STATE_QUATERNION":
                if self._truth_home is None and self.truth.ready():
                    p = self.truth.p
                    lat0 = m.lat * 1e-7 - math.degrees(p[0] / EARTH_RADIUS_M)
                    lon0 = m.lon * 1e-7 - math.degrees(
                        p[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
                    self._truth_home = (lat0, lon0, m.alt * 1e-3 + p[2])
            elif kind == "BATTERY_STATUS":
                v = m.voltages[0]
                if 0 < v < 65535:
                    self.v_bus = v * 1e-3
                if 0 <= m.battery_remaining <= 100 and not self._battery_exact:
                    self.battery_fraction = m.battery_remaining / 100.0
            elif kind in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
                self._on_named_value(m)
            elif kind == "HIL_SENSOR":
                self.on_frame(m)

    def _on_named_value(self, m) -> None:
        name = m.name.rstrip("\x00") if isinstance(m.name, str) else \
            bytes(m.name).rstrip(b"\x00").decode("ascii", "replace")
        if name == "SIM_FAIL" and m.get_type() == "NAMED_VALUE_INT":
            for severity, text in self.sensor_failures.update(m.value):
                self.commander.announce(severity, text)
            return
        if name == "BAT_SOC" and m.get_type() == "NAMED_VALUE_FLOAT":
            if math.isfinite(m.value) and 0.0 <= m.value <= 1.0:
                self.battery_fraction = float(m.value)
                self._battery_exact = True
            else:
                self.rejected += 1
                log.warning("BAT_SOC %r outside [0, 1]: dropped", m.value)

    def on_frame(self, m) -> None:
        t_us = m.time_usec
        # the plant came back within half the poll window: it runs in lockstep (a plant
        # paced to the wall clock, even at --speed 4, leaves more), poll for the next
        self._partner_fast = time.monotonic() - self._answered_wall < 0.5 * self.cfg.spin_s
        if t_us <= self.last_frame_us:
            # A resent frame (our answer was lost): the same answer again, no new step.
            self.duplicates += 1
            if t_us == self.last_frame_us:
                self.hil.sendto(self.last_answer, self.plant_addr)
            return
        step_us = t_us - self.last_frame_us if self.last_frame_us >= 0 else None
        period = self.frame_period_us
        if step_us is not None and (period is None or step_us < period):
            self.frame_period_us = period = step_us
        gap = step_us is not None and step_us > GAP_FRAMES * period
        # the control step's dt: one frame period across a gap (integrators, filters)
        dt = 0.004 if step_us is None else (period if gap else step_us) * 1e-6
        self.last_frame_us = t_us
        if gap:
            self._on_gap(t_us, step_us)
        self.frames += 1
        if isinstance(self.source, EkfSource):
            # the land detector's word, for the EKF's zero-velocity update at rest
            self.source.est.set_landed(self.commander.landed_state == LANDED_ON_GROUND)
            self.source.on_sensor(m)
        # the accelerometer's specific force (body FRD, m/s²) for the land detector
        self.flight.specific_force_b = ((m.xacc, m.yacc, m.zacc) if m.fields_updated & 0x7
                                        else None)
        if self._rpm_fresh:
            self._rpm_fresh = False
            filtered = self.rotor_filter.value()
            if filtered is not None:
                self.omega[:] = filtered
        u = self.control_step(t_us * 1e-6, dt)
        self.send_actuators(t_us, u)
        # after the answer (off the lockstep critical path): the voltages just commanded
        # act until the next frame, the rotor filter predicts through them
        if not self.use_truth:
            self.rotor_filter.predict(np.minimum(u, self.v_bus), dt)
        if self._gap_pending:
            self._gap_pending = False
            # a good estimate after a gap: a good attitude going into it and, for the EKF,
            # a 3D fix to re-initialise position and velocity from. The EKF's own checks
            # cannot pass at this frame: its covariances have just grown by what the gap
            # allows, and the GPS is stale; the measurements bring them back within a
            # second (autopilot/estimator.py, "Sensor gaps").
            good = self._attitude_ok_before_gap and (
                self.use_truth or (self.gps_fix_type or 0) >= 3)
            self.commander.sensor_gap(self.gap_s, good)
        self.commander.update()
        for hook in list(self.frame_hooks):
            hook(self)

    def _follow_resets(self, prev, state, dt: float) -> None:
        """An EKF position reset (GPS after long rejection) moves the flight logic's
        setpoints by the jump, so the vehicle stays where it is instead of flying the
        jump back (a 0.001 deg GPS glitch: 111 m, which flipped it before)."""
        counts = self.source.est.reset_counts()
        last = self._reset_counts
        self._reset_counts = counts
        if last is None or counts == last or prev is None:
            return
        jump = np.asarray(state.p_ned) - np.asarray(prev.p_ned) - np.asarray(prev.v_ned) * dt
        if counts[0] == last[0]:
            jump[:2] = 0.0
        if counts[1] == last[1]:
            jump[2] = 0.0
        log.warning("EKF position reset by %s m: setpoints follow", np.round(jump, 2).tolist())
        self.flight.position_reset(jump, state)
        self.commander.announce(SEV_WARNING, f"EKF position reset "
                                             f"({np.linalg.norm(jump):.1f} m): setpoints follow")

    def _on_gap(self, t_us: int, step_us: int) -> None:
        self.sensor_gaps += 1
        self.gap_s = (step_us - self.frame_period_us) * 1e-6
        self.gap_end_s = t_us * 1e-6
        log.warning("t=%.3f s: no sensor frames for %.3f s", t_us * 1e-6, self.gap_s)
        self._attitude_ok_before_gap = self.source.attitude_ok()
        self.source.after_gap(self.gap_s)
        if not self.use_truth:
            self.truth.after_gap(self.gap_s)
        self._gap_pending = True          # the commander acts after this frame's step

    def degraded(self) -> bool:
        """Within GAP_RECOVERY_S of the end of a sensor gap (simulated time)."""
        return self.last_frame_us * 1e-6 - self.gap_end_s < GAP_RECOVERY_S

    def home(self):
        """(lat_deg, lon_deg, alt_msl_m) of the NED origin, once known."""
        if isinstance(self.source, EkfSource):
            return self.source.est.state().home
        return self._truth_home

    def current_state(self, t_s: float) -> VehicleState | None:
        src = self.source
        if self.bridging:
            if not (src.ready() and self._truth_home is not None):
                src = self.truth
            else:
                src.est.set_home(*self._truth_home)
                self.bridging = False
                log.info("airborne start: the EKF aligned in the hover; flying on it from "
                         "t=%.3f s", t_s)
        if isinstance(src, TruthSource):
            if not src.ready():
                return None
            return VehicleState(t_s, src.p, src.v, src.q, src.w, self.omega.copy())
        st = src.est.state()
        return VehicleState(t_s, np.asarray(st.p_ned), np.asarray(st.v_ned),
                            np.asarray(st.q_ned_b), np.asarray(st.w_b), self.omega.copy())

    def control_step(self, t_s: float, dt: float) -> np.ndarray:
        prev = self.state
        state = self.current_state(t_s)
        self.state = state
        if state is not None and isinstance(self.source, EkfSource):
            self._follow_resets(prev, state, dt)
        sp = None
        x_sim = None if state is None else state.sim_vector()
        if x_sim is None or not math.isfinite(x_sim.sum()):
            self.u = np.zeros(4)
        else:
            self.startup_actions(state)
            sp = self.flight.update(state, dt)
            if sp is None:
                self.controller.reset()
                self.u = np.zeros(4)
            else:
                self.u = self.controller.command(sp, x_sim, self.v_bus, dt)
        if self.log is not None:
            self.log.append(t_s, state, sp, self.u, self.v_bus, self.controller.saturated,
                            self.flight.armed)
        return self.u

    def startup_actions(self, state: VehicleState) -> None:
        """Start-up actions that wait for a valid estimate (airborne start, auto takeoff)."""
        cfg = self.cfg
        ready = self.truth.ready() if self.bridging else self.source.ready()
        if self._started or self.flight.phase is not Phase.DISARMED or not ready:
            return
        self._started = True
        if cfg.start_airborne:
            heading = None if cfg.hold_heading_deg is None else math.radians(cfg.hold_heading_deg)
            self.flight.hold(state, heading)
            log.info("airborne start: holding position %s", np.round(state.p_ned, 3))
        elif cfg.auto_takeoff_alt_m is not None:
            self.flight.takeoff(state, cfg.auto_takeoff_alt_m)

    def send_actuators(self, t_us: int, u: np.ndarray) -> None:
        v_bus = max(self.v_bus, 1.0)
        controls = [min(max(uj / v_bus, 0.0), 1.0) for uj in u.tolist()] + _ZERO12
        mode = ARMED if self.flight.armed else 0
        self.last_answer = self._actuators.pack(t_us, controls, mode, LOCKSTEP)
        self.hil.sendto(self.last_answer, self.plant_addr)
        self._answered_wall = time.monotonic()
        # poll for the next frame while the plant answers within the window, and while
        # the machine has a CPU to spare for it (spare_cpu.py)
        polling = self._partner_fast and self.spare_cpu.check(self._answered_wall)
        if polling:
            self._spin_until = self._answered_wall + self.cfg.spin_s
        self.polled_frames += polling

    # --- loop ------------------------------------------------------------------------------
    def say_hello(self) -> None:
        self.hil.send(self.hil.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0,
            mavlink.MAV_STATE_STANDBY), self.plant_addr)

    def run(self, extra_sockets=(), on_idle=None) -> None:
        """Serve the HIL link (and any extra sockets with their handlers) until stopped."""
        hello_at = -math.inf
        socks = [self.hil] + [s for s, _ in extra_sockets]
        handlers = {self.hil.fileno(): self.hil_datagram}
        handlers.update({s.fileno(): h for s, h in extra_sockets})
        by_fd = {s.fileno(): s for s in socks}
        while self.running:
            now = time.monotonic()
            if now - hello_at > 1.0:      # announce ourselves until frames flow
                if self.frames == 0 or now - self._last_frame_wall > 1.0:
                    self.say_hello()
                hello_at = now
            for s in self._wait(socks):
                for msgs, addr in by_fd[s.fileno()].datagrams_pending():
                    handlers[s.fileno()](msgs, addr)
                if s is self.hil:
                    self._last_frame_wall = time.monotonic()
            if on_idle is not None:
                on_idle()
        self.hil.close()
        if self.log is not None:
            self.log.close()

    def _wait(self, socks) -> list:
        """Readable sockets: polled until the spin deadline of the last answer, then
        blocking for up to 0.1 s (the loop's idle tick)."""
        if self._spin_until > 0.0:
            while True:
                readable = select.select(socks, [], [], 0.0)[0]
                if readable:
                    return readable
                if time.monotonic() >= self._spin_until:
                    self._spin_until = 0.0
                    return []             # on_idle runs, then the next wait blocks
        return select.select(socks, [], [], 0.1)[0]

    _hil_gates: tuple = ()
    _hil_after: tuple = ()
    _last_frame_wall = -math.inf
    _answered_wall = -math.inf
    _partner_fast = False
    polled_frames = 0
    _spin_until = 0.0
    _rpm_fresh = False
    _gap_pending = False
    _attitude_ok_before_gap = False
