"""The plant process: the plant on a UDP port, speaking HIL MAVLink to the autopilot.

Per frame the plant sends one datagram holding RAW_RPM × 4 (the rotor speed
sensor), ESC_TELEMETRY_1_TO_4 (the ESCs' exact rotor speeds, voltages and
currents), ODOMETRY (full-precision truth), HIL_GPS when due, HIL_STATE_QUATERNION (50 Hz),
BATTERY_STATUS with NAMED_VALUE_FLOAT "BAT_SOC" (the exact charge, see
:func:`soc_float32_up`) and NAMED_VALUE_INT "SIM_FAIL" (the injected sensor
failures, see :func:`failure_bits`) (10 Hz), HEARTBEAT (1 Hz) and, last,
HIL_SENSOR, which
closes the frame.  The autopilot answers with HIL_ACTUATOR_CONTROLS whose
``time_usec`` is the frame's.

Clock modes:

- real time (default) or ``speed`` times real time: the plant paces itself
  on the wall clock and uses the latest command; if the autopilot falls
  silent for ``actuator_timeout_s`` the motors get zero and the vehicle
  falls under physics;
- lockstep: the plant advances only when the autopilot has answered the
  current frame; a frame without an answer is resent after
  ``resend_timeout_s`` (a lost datagram in either direction), a stale or
  duplicated answer is recognised by its ``time_usec``.  Paced to ``speed``
  if given, else as fast as both processes go;
- stepped: a loop that owns both sides of the link (the in-process loop,
  ``gcs_tools.inprocess``, on a memory transport) calls the lockstep steps
  itself, frame by frame (see :class:`PlantServer`).

The plant is its own MAVLink component (system 1 + instance, component
:data:`COMPONENT_ID`): SIM_* parameters over the PARAM protocol and
MAV_CMD_INJECT_FAILURE over the command protocol, routed through the autopilot
or sent to the explicit control port (``control_port``).

The plant binds to one autopilot.  It associates with the first address whose
HEARTBEAT (not a ground station's) or HIL_ACTUATOR_CONTROLS comes from the
expected system and component: system 1 + instance, component 1
(MAV_COMP_ID_AUTOPILOT1).  From then on only that address drives the motors and
gets the sensor frames; what anyone else sends to the HIL port is ignored and
counted (SIM_RX_FOREIGN).  Parameters and commands on the HIL port are served
only from the associated address (the autopilot routes a ground station's there,
with the ground station's ids).  A new address with the autopilot's ids takes
over only after the associated one has been silent for ``peer_timeout_s`` (a
restarted autopilot), and the change is logged.

A sensor gap on demand (``SIM_DROP_FOR`` = d s): for d simulated seconds from
the write the plant sends no frames.  In lockstep it advances without waiting
for answers, and the autopilot's silence counts on the simulated clock: the
motors hold the last command for ``actuator_timeout_s`` simulated seconds, then
get zero, as in real time on the wall clock.
"""

from __future__ import annotations

import logging
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from .link import DatagramTransport, UdpLink
from .model import dynamics as dyn
from .model.frames import body_from_ned
from .plant import Plant
from .sensors import geodetic_from_ned
from .simparams import BY_NAME, SimParams
from .spare_cpu import PollGate, SpareCpu
from .truthlog import TruthLog

log = logging.getLogger(__name__)

COMPONENT_ID = mavlink.MAV_COMP_ID_USER1        # 25: the simulator's own component
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1   # 1: the only component obeyed
MAX_FOREIGN_LOGGED = 16         # distinct foreign senders logged (then only counted)
HIL_PORT = 4560
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP_FLAG = 1                               # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
MAV_CMD_SIM_PLACE = mavlink.MAV_CMD_USER_1      # our command: place the vehicle (see README)
UINT16_MAX = 65535
SPIN_BACKOFF_FRAMES = 50        # an answer later than the poll window: block for 50 frames
_NAN21 = [math.nan] + [0.0] * 20
_ZERO4 = (0, 0, 0, 0)
RAD_S_TO_RPM = 30.0 / math.pi
FRAME_MESSAGES = ("RAW_RPM", "ESC_TELEMETRY_1_TO_4", "ODOMETRY", "HIL_GPS",
                  "HIL_STATE_QUATERNION", "BATTERY_STATUS", "HEARTBEAT", "HIL_SENSOR")


@dataclass(frozen=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = HIL_PORT
    system_id: int = 1
    lockstep: bool = False
    speed: float = 0.0               # 0: lockstep as fast as possible; real time uses 1.0
    actuator_timeout_s: float = 0.5  # real time: motors to zero when the autopilot is silent
    resend_timeout_s: float = 0.05   # lockstep: resend an unanswered frame
    peer_timeout_s: float = 0.5      # a silent autopilot may be replaced by a new one
    control_port: int | None = None  # SIM_* parameters and commands from any local tool
    duration_s: float = math.inf     # simulated seconds to run (tests, scenarios)
    # lockstep: poll for the answer this long after sending a frame before blocking (a
    # blocked process wakes up 50-100 µs late on a VM); 0 blocks at once
    spin_s: float = 0.0
    run_dir: Path | None = None


class PlantServer:
    """Runs a :class:`Plant` behind its HIL link until stopped.

    The HIL link's transport is a UDP socket bound to ``cfg.host:cfg.port``, or
    ``transport`` when given (the in-process loop's memory wire): the same frames,
    encoders and decoders either way.  :meth:`run` is the UDP loop (it waits on the
    socket and paces on the wall clock); a loop that owns both sides of the link
    steps the server instead, frame by frame, with :meth:`send_frame`,
    :meth:`serve_pending`, :meth:`answered`, :meth:`advance` and
    :meth:`advance_dropped`, in the order :meth:`_run_lockstep` keeps.
    """

    def __init__(self, plant: Plant, cfg: ServerConfig,
                 transport: DatagramTransport | None = None,
                 spare_cpu: PollGate | None = None):
        """``spare_cpu``: whether to poll in lockstep now (default: while this process does
        not wait for a CPU, :class:`sitl.spare_cpu.SpareCpu`)."""
        self.plant = plant
        self.cfg = cfg
        self.spare_cpu = spare_cpu if spare_cpu is not None else SpareCpu()
        self.link = UdpLink(cfg.host, cfg.port, cfg.system_id, COMPONENT_ID, transport)
        self.mav = self.link.mav
        self.control = None               # the explicit control port's link
        if cfg.control_port is not None:
            try:
                self.control = UdpLink(cfg.host, cfg.control_port, cfg.system_id, COMPONENT_ID)
            except OSError:
                self.link.close()
                raise
        self._also = (self.control,) if self.control is not None else ()
        self.peer = None                  # the autopilot's address
        self.u_cmd = np.zeros(4)          # last commands, V (for the log)
        self.controls = [0.0] * 4
        self.armed = False
        self.answered_us = -1             # time_usec of the last accepted answer
        self.last_actuator_wall = -math.inf
        self.last_peer_wall = -math.inf   # last datagram from the peer (restart detection)
        self._sent_at = -math.inf         # lockstep: when the current frame was last sent
        self.resends = 0
        self.rejected = 0
        self.foreign = 0                  # messages from others than the associated autopilot
        self._drop_until_us = -1          # SIM_DROP_FOR: no frames sent before this time
        self._answer_t_us = 0             # simulated time of the last accepted answer
        self._foreign_logged: set = set()
        self._spin_backoff = 0            # frames left without polling (see _run_lockstep)
        self.polled_frames = 0            # lockstep frames whose answer was polled for
        self.running = True
        self.params = SimParams(plant, self._counters)
        self.truth = TruthLog(cfg.run_dir / "truth.npy") if cfg.run_dir else None
        self._frame_bytes = b""
        self._enc = {name: self.link.packer.encoder(name) for name in FRAME_MESSAGES}
        self._heartbeat_every = max(1, int(round(plant.rates.frame_hz)))

    # --- counters exposed as parameters ------------------------------------------------
    def _counters(self) -> dict:
        bad = self.link.counters.bad_frames + sum(c.counters.bad_frames for c in self._also)
        return {"SIM_RX_BAD": bad, "SIM_RX_DROP": self.rejected, "SIM_RESEND": self.resends,
                "SIM_RX_FOREIGN": self.foreign}

    def stop(self, *_args) -> None:
        self.running = False

    # --- frame encoding ----------------------------------------------------------------
    def _encode_frame(self) -> bytes:
        plant = self.plant
        frame = plant.frame()
        enc = self._enc
        t_us = frame.time_us
        xs = plant.x.tolist()             # floats: indexing a numpy array costs 10x more
        out = []
        if frame.rotor_speed_rad_s is not None:
            raw_rpm = enc["RAW_RPM"]
            for j, w in enumerate(frame.rotor_speed_rad_s.tolist()):
                out.append(raw_rpm(j, w * RAD_S_TO_RPM))
        # The ESCs' exact state (rpm to 1 rpm, motor voltage and current): the truth
        # estimator's rotor speeds, as ODOMETRY is its state; RAW_RPM is the noisy sensor.
        aux = plant.model.aux
        volts = aux[dyn.AUX_VMOTOR:dyn.AUX_VMOTOR + 4].tolist()
        amps = aux[dyn.AUX_CURRENT:dyn.AUX_CURRENT + 4].tolist()
        out.append(enc["ESC_TELEMETRY_1_TO_4"](
            _ZERO4,
            [min(int(round(v * 100)), UINT16_MAX) for v in volts],
            [min(max(int(round(a * 100)), 0), UINT16_MAX) for a in amps],
            _ZERO4,
            [min(int(round(w * RAD_S_TO_RPM)), UINT16_MAX)
             for w in xs[dyn.X_OMEGA:dyn.X_OMEGA + 4]],
            [plant.frame_index & 0xFFFF] * 4))
        q = xs[dyn.X_Q:dyn.X_Q + 4]
        # ODOMETRY's velocity is in the body frame FRD: v_b = R_ibᵀ v_ned
        vx, vy, vz = body_from_ned(*q, *xs[dyn.X_V:dyn.X_V + 3])
        out.append(enc["ODOMETRY"](
            t_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
            xs[0], xs[1], xs[2], q, vx, vy, vz, xs[10], xs[11], xs[12],
            _NAN21, _NAN21, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100))
        if frame.gps is not None:
            g = frame.gps
            out.append(enc["HIL_GPS"](
                t_us, g.fix_type, g.lat_degE7, g.lon_degE7, g.alt_mm, g.eph_cm, g.epv_cm,
                g.vel_cm_s, g.vn_cm_s, g.ve_cm_s, g.vd_cm_s, g.cog_cdeg, g.satellites))
        if frame.truth_due:
            out.append(self._state_quaternion(t_us))
        if frame.battery_due:
            out.append(self._battery_status())
            out.append(self._battery_soc(t_us))
            out.append(self._failure_state(t_us))
        if plant.frame_index % self._heartbeat_every == 0:
            out.append(enc["HEARTBEAT"](mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID,
                                        0, 0, mavlink.MAV_STATE_ACTIVE))
        imu = frame.imu
        acc, gyro, mag = imu.accel_b.tolist(), imu.gyro_b.tolist(), imu.mag_b_G.tolist()
        out.append(enc["HIL_SENSOR"](
            t_us, acc[0], acc[1], acc[2], gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2],
            imu.abs_pressure_hPa, 0.0, imu.pressure_alt_m, imu.temperature_C,
            imu.fields_updated))
        return b"".join(out)

    def _state_quaternion(self, t_us: int) -> bytes:
        plant = self.plant
        x = plant.x
        lat0, lon0, alt0 = plant.home
        p_ned = x[dyn.X_P:dyn.X_P + 3]
        v_ned = x[dyn.X_V:dyn.X_V + 3]
        w_b = x[dyn.X_W:dyn.X_W + 3]
        # the GPS model's flat-Earth mapping and sphere, so that truth and HIL_GPS agree
        lat, lon, _ = geodetic_from_ned(p_ned, lat0, lon0, alt0)
        f = plant.model.aux[dyn.AUX_SPECIFIC_FORCE:dyn.AUX_SPECIFIC_FORCE + 3]
        wind_ned = plant.env[dyn.ENV_WIND:dyn.ENV_WIND + 3]
        airspeed = math.sqrt(float(np.sum((v_ned - wind_ned) ** 2)))
        return self._enc["HIL_STATE_QUATERNION"](
            t_us, x[dyn.X_Q:dyn.X_Q + 4].tolist(), w_b[0], w_b[1], w_b[2],
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 - p_ned[2]) * 1000)),
            _clip16(v_ned[0] * 100), _clip16(v_ned[1] * 100), _clip16(v_ned[2] * 100),
            min(int(airspeed * 100), UINT16_MAX), min(int(airspeed * 100), UINT16_MAX),
            _clip16(f[0] / 9.80665 * 1000), _clip16(f[1] / 9.80665 * 1000),
            _clip16(f[2] / 9.80665 * 1000))

    def _battery_status(self) -> bytes:
        plant = self.plant
        aux = plant.model.aux
        v_bus = plant.v_bus
        current = aux[dyn.AUX_PBAT] / max(v_bus, 1e-3)
        soc = float(plant.x[dyn.X_SOC])
        cells = [min(int(round(v_bus * 1000)), UINT16_MAX - 1)] + [UINT16_MAX] * 9
        capacity = self.params.get("SIM_BAT_CAP")
        used_mAh = int(round((plant.vehicle.battery.initial_soc - soc) * capacity * 1000))
        return self._enc["BATTERY_STATUS"](
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            int(round(current * 100)), max(used_mAh, 0), -1, int(round(soc * 100)))

    def _battery_soc(self, t_us: int) -> bytes:
        """NAMED_VALUE_FLOAT "BAT_SOC": the exact state of charge (BATTERY_STATUS carries only
        whole percent), rounded up to float32 so the reported charge is never below the true
        one and a failsafe threshold can never be seen crossed early."""
        soc = soc_float32_up(float(self.plant.x[dyn.X_SOC]))
        return self.mav.named_value_float_encode(
            (t_us // 1000) & 0xFFFFFFFF, BAT_SOC_NAME, soc).pack(self.mav)

    def _failure_state(self, t_us: int) -> bytes:
        """NAMED_VALUE_INT "SIM_FAIL": the failure injected into each sensor, 4 bits per
        sensor in :data:`FAIL_SENSORS` order, each a MAVLink FAILURE_TYPE (0 ok, 1 off,
        2 stuck, 3 garbage, 4 wrong: a zero reading or a GPS jump or drift).  The
        autopilot's health report and announcements follow it, as PX4's do for a failure
        injected into its simulated sensors."""
        return self.mav.named_value_int_encode(
            (t_us // 1000) & 0xFFFFFFFF, FAIL_NAME, failure_bits(self.plant.sensors,
                                                                self.plant.time_s)).pack(self.mav)

    # --- incoming ------------------------------------------------------------------------
    def _handle(self, msg, addr, via=None) -> None:
        via = via or self.link
        kind = msg.get_type()
        if via is not self.link:              # the control port: parameters and commands
            self._serve(msg, addr, via)
            return
        if addr == self.peer:
            self.last_peer_wall = time.monotonic()
            if kind == "HIL_ACTUATOR_CONTROLS":
                if self._from_autopilot(msg):
                    self._on_actuators(msg, addr)
                else:
                    self._foreign(msg, addr)
            elif kind != "HEARTBEAT":
                self._serve(msg, addr, via)
            return
        # Not the associated autopilot: a candidate only with the autopilot's ids, and only
        # when there is no autopilot yet or it has been silent (restarted).
        free = self.peer is None or \
            time.monotonic() - self.last_peer_wall > self.cfg.peer_timeout_s
        if free and self._from_autopilot(msg):
            if kind == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS:
                self._set_peer(addr)
                return
            if kind == "HIL_ACTUATOR_CONTROLS":
                self._on_actuators(msg, addr)      # associates if it answers this frame
                return
        self._foreign(msg, addr)

    def _from_autopilot(self, msg) -> bool:
        return (msg.get_srcSystem() == self.cfg.system_id
                and msg.get_srcComponent() == AUTOPILOT_COMPONENT)

    def _foreign(self, msg, addr) -> None:
        self.foreign += 1
        if addr not in self._foreign_logged and len(self._foreign_logged) < MAX_FOREIGN_LOGGED:
            self._foreign_logged.add(addr)
            log.warning("ignoring %s from %s:%d (system %d, component %d): not the associated "
                        "autopilot %s (system %d, component %d)", msg.get_type(), addr[0],
                        addr[1], msg.get_srcSystem(), msg.get_srcComponent(),
                        "%s:%d" % self.peer if self.peer else "(none yet)",
                        self.cfg.system_id, AUTOPILOT_COMPONENT)

    def _serve(self, msg, addr, via) -> None:
        """Parameters and commands for the plant's component."""
        kind = msg.get_type()
        if kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if self._for_us(msg):
                self._on_param(msg, addr, via)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg, broadcast_ok=msg.command in (
                    mavlink.MAV_CMD_INJECT_FAILURE, MAV_CMD_SIM_PLACE)):
                self._on_command(msg, addr, via)

    def _for_us(self, msg, broadcast_ok: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.cfg.system_id):
            return False
        return tc == COMPONENT_ID or (tc == 0 and broadcast_ok)

    def _set_peer(self, addr) -> None:
        if addr != self.peer:
            if self.peer is None:
                log.info("autopilot at %s:%d", addr[0], addr[1])
            else:
                log.warning("autopilot at %s:%d (re-associated: %s:%d silent for %.2f s)",
                            addr[0], addr[1], self.peer[0], self.peer[1],
                            time.monotonic() - self.last_peer_wall)
            self.peer = addr
            self.last_peer_wall = time.monotonic()
            if self._frame_bytes:
                self.link.send_bytes(self._frame_bytes, addr)
                # the lockstep loop counts its resend timeout from this send, or it would
                # send the frame again at once (a duplicate of frame 0 in every run)
                self._sent_at = time.monotonic()

    def _on_actuators(self, msg, addr) -> None:
        controls = msg.controls[:4]
        if not all(math.isfinite(c) for c in controls):
            self.rejected += 1
            return
        t_us = msg.time_usec
        if self.cfg.lockstep:
            if t_us != self.plant.time_us or t_us == self.answered_us:
                return                     # stale, duplicate or ahead: not this frame's answer
        # the peer is taken only after the lockstep check: a stale or stray sender of
        # HIL_ACTUATOR_CONTROLS must not take the link over
        self._set_peer(addr)
        self.answered_us = t_us
        self._answer_t_us = self.plant.time_us
        self.controls = [float(c) for c in controls]
        self.armed = bool(msg.mode & ARMED_FLAG)
        self.last_actuator_wall = time.monotonic()

    def _on_param(self, msg, addr, via) -> None:
        kind = msg.get_type()
        names = self.params.names()
        if kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(names):
                self._send_param(name, i, addr, via)
            return
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self._send_param(names[msg.param_index], msg.param_index, addr, via)
                else:
                    self._unknown_param(msg, "", msg.param_index, addr, via)
                return
            name = _param_name(msg.param_id)
            if name in BY_NAME:
                self._send_param(name, names.index(name), addr, via)
            else:
                self._unknown_param(msg, name, -1, addr, via)
            return
        name = _param_name(msg.param_id)               # PARAM_SET
        if name not in BY_NAME:
            self._unknown_param(msg, name, -1, addr, via)
            return
        ok, reason = self.params.set(name, float(msg.param_value))
        if ok and name == "SIM_DROP_FOR":
            self._drop_until_us = self.plant.time_us + round(float(msg.param_value) * 1e6)
        if not ok:
            log.warning("PARAM_SET refused: %s", reason)
            via.send([self.mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING,
                                                 f"sim: {reason}"[:50].encode())], addr)
        self._send_param(name, names.index(name), addr, via)   # the value in force

    def _unknown_param(self, msg, name: str, index: int, addr, via) -> None:
        """No such SIM_* parameter: PARAM_ERROR to the sender when it asked us alone (to
        all components, the autopilot may have it)."""
        if msg.target_component != COMPONENT_ID:
            return
        via.send([self.mav.param_error_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", "replace")[:16],
            index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)], addr)

    def _send_param(self, name: str, index: int, addr, via) -> None:
        via.send([self.mav.param_value_encode(
            name.encode(), self.params.get(name), mavlink.MAV_PARAM_TYPE_REAL32,
            len(self.params.names()), index)], addr)

    def _on_command(self, msg, addr, via) -> None:
        cmd = msg.command
        if cmd == mavlink.MAV_CMD_INJECT_FAILURE:
            result = self._inject_failure(msg.param1, msg.param2, msg.param3)
        elif cmd == MAV_CMD_SIM_PLACE and msg.get_type() == "COMMAND_LONG":
            # defined for COMMAND_LONG only: COMMAND_INT has no param5/6 (x, y are integers)
            result = self._place(msg)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        via.send([self.mav.command_ack_encode(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())], addr)

    def _inject_failure(self, unit, kind, instance) -> int:
        if not all(math.isfinite(v) for v in (unit, kind, instance)):
            return mavlink.MAV_RESULT_DENIED
        unit, kind, instance = int(unit), int(kind), int(instance)
        ok_types = {mavlink.FAILURE_TYPE_OK: None, mavlink.FAILURE_TYPE_OFF: "off",
                    mavlink.FAILURE_TYPE_STUCK: "stuck", mavlink.FAILURE_TYPE_GARBAGE: "noise",
                    mavlink.FAILURE_TYPE_WRONG: "zero"}
        if kind not in ok_types:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if unit == mavlink.FAILURE_UNIT_SYSTEM_MOTOR:
            if kind not in (mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF):
                return mavlink.MAV_RESULT_UNSUPPORTED
            motors = range(4) if instance == 0 else [instance - 1]
            if any(j not in range(4) for j in motors):
                return mavlink.MAV_RESULT_DENIED
            for j in motors:
                self.plant.set_motor_health(j, 1.0 if kind == mavlink.FAILURE_TYPE_OK else 0.0)
                self.params.values[f"SIM_MOT{j + 1}_EFF"] = self.plant.motor_health(j)
            self.plant.log_event(f"motor {instance or 'all'} "
                                 f"{'restored' if kind == 0 else 'failed'}")
            return mavlink.MAV_RESULT_ACCEPTED
        sensors = {mavlink.FAILURE_UNIT_SENSOR_ACCEL: "accel",
                   mavlink.FAILURE_UNIT_SENSOR_GYRO: "gyro",
                   mavlink.FAILURE_UNIT_SENSOR_MAG: "mag",
                   mavlink.FAILURE_UNIT_SENSOR_BARO: "baro",
                   mavlink.FAILURE_UNIT_SENSOR_GPS: "gps"}
        if unit not in sensors:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if unit == mavlink.FAILURE_UNIT_SENSOR_GPS and kind in (mavlink.FAILURE_TYPE_WRONG,
                                                               mavlink.FAILURE_TYPE_OK):
            self._gps_wrong(kind == mavlink.FAILURE_TYPE_WRONG)
        self.plant.sensors.set_failure(
            sensors[unit], None if unit == mavlink.FAILURE_UNIT_SENSOR_GPS
            and kind == mavlink.FAILURE_TYPE_WRONG else ok_types[kind])
        self.plant.log_event(f"{sensors[unit]} failure: {ok_types[kind] or 'cleared'}")
        return mavlink.MAV_RESULT_ACCEPTED

    def _gps_wrong(self, on: bool) -> None:
        """GPS FAILURE_TYPE_WRONG: a position jump, the SIM_GPS_JUMP_* values if any is set,
        else GPS_WRONG_JUMP_DEG north (about 111 m); FAILURE_TYPE_OK removes it."""
        v = self.params.values
        if on and not (v["SIM_GPS_JUMP_N"] or v["SIM_GPS_JUMP_E"] or v["SIM_GPS_JUMP_U"]):
            v["SIM_GPS_JUMP_N"] = GPS_WRONG_JUMP_DEG
        elif not on:
            v["SIM_GPS_JUMP_N"] = v["SIM_GPS_JUMP_E"] = v["SIM_GPS_JUMP_U"] = 0.0
        self.plant.sensors.set_gps_offset(v["SIM_GPS_JUMP_N"], v["SIM_GPS_JUMP_E"],
                                          v["SIM_GPS_JUMP_U"])

    def _place(self, msg) -> int:
        """MAV_CMD_USER_1: place the vehicle at (N, E, D) m with E123 (roll, pitch, yaw) deg,
        airborne at the hover trim when param7 = 1."""
        from .model.frames import dcm_br_from_e123, quat_from_dcm
        from .plant import InitialState
        values = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        if not all(math.isfinite(v) for v in values) or abs(msg.param3) > 1e4:
            return mavlink.MAV_RESULT_DENIED
        R_ib = dcm_br_from_e123(*(math.radians(a) for a in values[3:6])).T
        self.plant.reset(InitialState(p_ned=tuple(values[0:3]), q_ned_b=tuple(quat_from_dcm(R_ib)),
                                      airborne=values[6] >= 0.5,
                                      soc=float(self.plant.x[dyn.X_SOC])))
        self.plant.log_event(f"vehicle placed at {values[0:3]} m, attitude {values[3:6]} deg")
        return mavlink.MAV_RESULT_ACCEPTED

    # --- loop ------------------------------------------------------------------------------
    def _poll(self, timeout_s: float, spin_until: float = -math.inf) -> None:
        if self.link.wait(timeout_s, spin_until, self._also):
            self.serve_pending()

    def serve_pending(self) -> None:
        """Handle every datagram pending on the links, without waiting."""
        received = self.link.receive()
        for link in self._also:
            received += [(msg, addr, link) for msg, addr in link.receive()]
        for msg, addr, *via in received:
            try:
                self._handle(msg, addr, *via)
            except Exception:             # noqa: BLE001 - never die on a peer's input
                # a message that makes a handler raise (e.g. a field the handler does
                # not expect) is dropped and counted; the plant keeps running
                self.rejected += 1
                log.exception("dropped %s from %s", msg.get_type(), addr)

    def _apply_and_advance(self) -> None:
        plant = self.plant
        plant.set_commands(self.controls, self.armed)
        self.u_cmd[:] = plant.u_V
        if self.truth is not None and plant.frame_index % plant.log_every == 0:
            self.truth.append(plant, self.u_cmd)
        plant.advance()

    def run(self) -> str:
        """Run until stopped or ``duration_s``; returns why it stopped."""
        # the stop test is in whole microseconds: time_us * 1e-6 against duration_s in
        # floating point runs e.g. --duration 0.1 one frame too long (100000 * 1e-6 < 0.1)
        d = self.cfg.duration_s
        self._duration_us = round(d * 1e6) if math.isfinite(d) else math.inf
        if not self.link.selectable:
            self.close()
            raise RuntimeError("PlantServer.run() waits on a UDP socket; a link over another "
                               "transport is stepped by the loop that owns it")
        try:
            if self.cfg.lockstep:
                return self._run_lockstep()
            return self._run_realtime()
        finally:
            self.close()

    def close(self) -> None:
        """Close the truth log (it holds every row so far) and the links."""
        if self.truth is not None:
            self.truth.close()
        self.link.close()
        for link in self._also:
            link.close()

    # --- stepped by a loop that owns both sides (in-process lockstep) ----------------------
    def held(self) -> bool:
        """SIM_PAUSE_AT holds the simulation at the current time."""
        pause_at = self.params.values["SIM_PAUSE_AT"]
        return 0.0 <= pause_at <= self.plant.time_s

    def send_frame(self) -> bool:
        """Encode the current frame and send it to the associated autopilot (if any);
        False when SIM_DROP_FOR withholds it (then :meth:`advance_dropped`)."""
        self._frame_bytes = self._encode_frame()
        self._sent_at = -math.inf
        if self.plant.time_us < self._drop_until_us:
            return False
        if self.peer is not None:
            self.link.send_bytes(self._frame_bytes, self.peer)
            self._sent_at = time.monotonic()
        return True

    def answered(self) -> bool:
        """The autopilot has answered the current frame."""
        return self.answered_us == self.plant.time_us

    def advance(self) -> None:
        """Apply the answer, log the truth row (when due) and run the physics one frame."""
        self._apply_and_advance()

    def advance_dropped(self) -> None:
        """A frame SIM_DROP_FOR withheld: the autopilot's silence counts on the simulated
        clock (motors to zero after ``actuator_timeout_s``), then the physics runs."""
        self.serve_pending()
        if (self.plant.time_us - self._answer_t_us) * 1e-6 > self.cfg.actuator_timeout_s:
            self.controls = [0.0] * 4
        self._apply_and_advance()

    def _run_lockstep(self) -> str:
        plant = self.plant
        speed = self.cfg.speed
        wall0 = time.monotonic()
        t0 = plant.time_s
        while self.running:
            if plant.time_us >= self._duration_us:
                return "duration reached"
            pause_at = self.params.values["SIM_PAUSE_AT"]
            if 0.0 <= pause_at <= plant.time_s:
                # held by SIM_PAUSE_AT: serve parameters and commands, advance nothing
                self._poll(0.02)
                wall0, t0 = time.monotonic(), plant.time_s      # pacing restarts after it
                continue
            self._frame_bytes = self._encode_frame()
            self._sent_at = -math.inf
            if plant.time_us < self._drop_until_us:
                self._dropped_frame()
                continue
            # poll for the answer unless recent answers came too late for it (more
            # lockstep processes than CPUs: polling would only take CPU from the partner)
            # or the machine has no CPU to spare for it now (other work would lose it)
            spin_s = self.cfg.spin_s if self._spin_backoff == 0 else 0.0
            if spin_s > 0.0 and not self.spare_cpu.check(time.monotonic()):
                spin_s = 0.0
            self.polled_frames += spin_s > 0.0
            while self.running and self.answered_us != plant.time_us:
                now = time.monotonic()
                if self.peer is not None and now - self._sent_at >= self.cfg.resend_timeout_s:
                    if self._sent_at > -math.inf:
                        self.resends += 1
                    self.link.send_bytes(self._frame_bytes, self.peer)
                    self._sent_at = now
                if self.peer is None:
                    self._poll(0.1)
                else:   # wake up when the resend is due, not a full timeout after a datagram
                    self._poll(self._sent_at + self.cfg.resend_timeout_s - time.monotonic(),
                               self._sent_at + spin_s)
            if not self.running:
                break
            if spin_s > 0.0 and time.monotonic() - self._sent_at > spin_s:
                self._spin_backoff = SPIN_BACKOFF_FRAMES
            elif self._spin_backoff:
                self._spin_backoff -= 1
            self._apply_and_advance()
            if speed > 0:
                lag = (plant.time_s - t0) / speed - (time.monotonic() - wall0)
                if lag > 0:
                    self._poll_until(time.monotonic() + lag)
        return "stopped"

    def _dropped_frame(self) -> None:
        """Lockstep, SIM_DROP_FOR: this frame is not sent and not waited for (parameters
        and commands are still served)."""
        self.advance_dropped()
        speed = self.cfg.speed
        if speed > 0:                     # paced runs stay paced through the gap
            self._poll_until(time.monotonic() + self.plant.frame_us * 1e-6 / speed)

    def _poll_until(self, deadline: float) -> None:
        # reads what has arrived at least once, even past the deadline: a real-time plant
        # that has fallen behind must not run its catch-up frames deaf (commands and the
        # autopilot's first heartbeat would wait, and the actuator timeout could cut
        # motors whose autopilot is answering)
        while self.running:
            remaining = deadline - time.monotonic()
            self._poll(max(remaining, 0.0))
            if remaining <= 0:
                return

    def _run_realtime(self) -> str:
        plant = self.plant
        speed = self.cfg.speed or 1.0
        wall0 = time.monotonic()
        t0 = plant.time_s
        while self.running:
            if plant.time_us >= self._duration_us:
                return "duration reached"
            self._frame_bytes = self._encode_frame()
            if self.peer is not None and plant.time_us >= self._drop_until_us:
                self.link.send_bytes(self._frame_bytes, self.peer)
            deadline = wall0 + (plant.time_s + plant.frame_us * 1e-6 - t0) / speed
            self._poll_until(deadline)
            if time.monotonic() - self.last_actuator_wall > self.cfg.actuator_timeout_s:
                self.controls = [0.0] * 4         # autopilot silent: the ESCs stop driving
            behind = time.monotonic() - deadline
            if behind > 0.5:                      # cannot keep up: re-anchor, don't sprint
                wall0 += behind
            self._apply_and_advance()
        return "stopped"


BAT_SOC_NAME = b"BAT_SOC"
GPS_WRONG_JUMP_DEG = 0.001      # FAILURE_TYPE_WRONG's default GPS jump (ArduPilot's glitch test)


FAIL_NAME = b"SIM_FAIL"
FAIL_SENSORS = ("accel", "gyro", "mag", "baro", "gps")
_FAILURE_TYPE = {None: 0, "off": 1, "stuck": 2, "noise": 3, "zero": 4}


def failure_bits(sensors, t_s: float) -> int:
    """The SIM_FAIL word of a SensorSuite (see PlantServer._failure_state)."""
    word = 0
    for i, name in enumerate(FAIL_SENSORS):
        code = _FAILURE_TYPE[sensors.failure(name)] if sensors.enabled(name) else 1
        if name == "gps" and code == 0 and (any(sensors.gps_offset)
                                            or any(sensors.gps_drift_m(t_s))):
            code = 4
        word |= code << (4 * i)
    return word


def soc_float32_up(soc: float) -> float:
    """The smallest float32 not below ``soc`` (as a float): the value NAMED_VALUE_FLOAT
    carries without rounding the charge down (float32 spacing near 0.15 is 1.5e-8, about
    27 us of hover drain)."""
    f = np.float32(soc)
    if float(f) < soc:
        f = np.nextafter(f, np.float32(np.inf))
    return float(f)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.rstrip("\x00")


def _clip16(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return int(max(-32768, min(32767, round(v))))


def install_signal_handlers(server: PlantServer) -> None:
    signal.signal(signal.SIGTERM, server.stop)
    signal.signal(signal.SIGINT, server.stop)
