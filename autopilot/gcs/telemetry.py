"""Telemetry streams: what the vehicle sends by itself, at which rate, per link.

Every stream is a message id with an interval on one ground-station link
(rates are per link, as in PX4: MAVSDK raising ATTITUDE on 14540 does not
flood QGroundControl on 14550).  The vehicle starts them by itself at the
rates of :data:`DEFAULT_RATES_HZ`; MAV_CMD_SET_MESSAGE_INTERVAL changes one
on the link it came from (``-1`` stops it, ``0`` restores the default),
MAV_CMD_GET_MESSAGE_INTERVAL answers MESSAGE_INTERVAL, and
MAV_CMD_REQUEST_MESSAGE sends one message once.

Rates are on the face's clock (see :mod:`.clock`: the wall clock, or the
simulated one in the in-process loop); the timestamps inside are the plant's
simulated time.  :meth:`TelemetryService.tick` is called every loop
turn and costs one comparison until something is due.

:class:`VehicleView` turns the autopilot's state into the messages; a stream
whose data does not exist yet (no estimate, no home) is skipped, not sent
with zeros.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Callable, Protocol

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from ..failsafe import decimal_of_float32
from ..geo import ned_from_global
from ..vehicle_api import CommanderApi, FlightMode, VehicleHost
from .heartbeat import system_status

log = logging.getLogger(__name__)

M = mavlink
MIN_INTERVAL_S = 0.005               # 200 Hz at most per stream
UINT16_MAX = 65535

# Default rates per link kind, Hz.  "gcs": 14550 (QGroundControl, MAVProxy);
# "api": 14540+i (MAVSDK, scripts), faster position and attitude as PX4's onboard mode.
_COMMON = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "BATTERY_STATUS": 1.0,
    "GPS_RAW_INT": 2.0, "GLOBAL_POSITION_INT": 5.0, "LOCAL_POSITION_NED": 5.0,
    "ATTITUDE": 10.0, "ATTITUDE_QUATERNION": 5.0, "VFR_HUD": 4.0, "ALTITUDE": 2.0,
    "HOME_POSITION": 0.5, "ESC_TELEMETRY_1_TO_4": 2.0, "ACTUATOR_OUTPUT_STATUS": 2.0,
    "SERVO_OUTPUT_RAW": 1.0, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0,
    "CURRENT_MODE": 0.5, "AVAILABLE_MODES_MONITOR": 0.1,
}
DEFAULT_RATES_HZ = {
    "gcs": dict(_COMMON),
    "api": dict(_COMMON, GLOBAL_POSITION_INT=10.0, LOCAL_POSITION_NED=10.0, ATTITUDE=20.0,
                ATTITUDE_QUATERNION=20.0, ALTITUDE=5.0),
}
# Messages that may be requested once (MAV_CMD_REQUEST_MESSAGE) or streamed on demand.
EXTRA_MESSAGES = ("AUTOPILOT_VERSION", "ODOMETRY")
FIXED_RATE = ("HEARTBEAT",)          # link time-outs of every peer depend on it


def msg_id(name: str) -> int:
    return getattr(mavlink, "MAVLINK_MSG_ID_" + name)


def euler_from_quat(q):
    """Roll, pitch, yaw (rad) of the aerospace 3-2-1 sequence, as MAVLink ATTITUDE uses."""
    q0, q1, q2, q3 = (float(v) for v in q)
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q0 * q2 - q3 * q1))))
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v)))) if math.isfinite(v) else 0


def _u16(v: float) -> int:
    return int(max(0, min(UINT16_MAX - 1, round(v)))) if math.isfinite(v) else UINT16_MAX


class HilCache:
    """What the face keeps from the plant's frames (filled by :mod:`.router`)."""

    def __init__(self):
        self.gps = None                 # last HIL_GPS
        self.gps_wall_s = -math.inf
        self.battery = None             # last BATTERY_STATUS of the plant
        self.esc = None                 # last ESC_TELEMETRY_1_TO_4 of the plant
        self.sensor_bits = 0            # HIL_SENSOR.fields_updated ORed since the last report


class VehicleView:
    """Messages describing the vehicle, built from the Autopilot and its Commander."""

    SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | M.MAV_SYS_STATUS_SENSOR_GPS
                       | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                       | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                       | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                       | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
                       | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)
    CONTROLS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
    # HIL_SENSOR.fields_updated bits -> SYS_STATUS sensor bits
    _FIELD_BITS = ((0x007, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
                   (0x038, M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                   (0x1C0, M.MAV_SYS_STATUS_SENSOR_3D_MAG),
                   (0xA00, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE))

    _FAILURE_BITS = (("accel", M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
                     ("gyro", M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                     ("mag", M.MAV_SYS_STATUS_SENSOR_3D_MAG),
                     ("baro", M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
                     ("gps", M.MAV_SYS_STATUS_SENSOR_GPS))

    def __init__(self, ap: VehicleHost, commander: CommanderApi, identity, mav, hil: HilCache,
                 clock, params=None, modes=None, missions=None, version=None,
                 comm_errors=None):
        self.ap = ap
        self.commander = commander
        self.identity = identity
        self.mav = mav
        self.hil = hil
        self.clock = clock
        self.params = params
        self.modes = modes                # the standard modes service (CURRENT_MODE, ...)
        self.missions = missions          # the mission service (MISSION_CURRENT)
        self.version = version            # () -> AUTOPILOT_VERSION message
        # () -> (drop_rate_comm c%, errors_comm)
        self.comm_errors = comm_errors if comm_errors is not None else lambda: (0, 0)
        self._frames_at_report = 0
        self._health_at = -math.inf
        self._sensor_health_bits = 0

    # --- common values ---------------------------------------------------------------------
    def time_boot_ms(self) -> int:
        return max(int(self.ap.last_frame_us // 1000), 0) & 0xFFFFFFFF

    def time_usec(self) -> int:
        return max(int(self.ap.last_frame_us), 0)

    def mode(self) -> FlightMode:
        return self.commander.mode

    def ready(self) -> bool:
        """The estimate is usable (the estimator's part of the pre-arm checks)."""
        return self.ap.state is not None and self.ap.source.ready()

    def armable(self) -> bool:
        """Arming would pass now: the Commander's own pre-arm checks, nothing else."""
        cm = self.commander
        return cm.armed or not cm.prearm_failures()

    def readiness(self) -> tuple[bool, bool]:
        """(estimate usable, arming would pass): what the readiness bits and the heartbeat's
        system_status say.  The face sends SYS_STATUS and HOME_POSITION at once when it
        changes (the heartbeat keeps its 1 Hz), so MAVSDK's ``health.is_armable``,
        ``is_global_position_ok`` and ``is_home_position_ok`` flip within one of its slow
        ticks of the Commander's checks, not a 1 Hz stream period later."""
        return self.ready(), self.armable()

    def failsafe(self) -> bool:
        """A failsafe is acting (HEARTBEAT system_status CRITICAL)."""
        return self.commander.failsafe                     # beyond a mere warning

    def battery_remaining(self) -> int:
        """Whole percent, rounded down from the exact charge the failsafes judge (so 15 %
        means at least 15 %, and "below 15 %" fires only once this reads 14); the plant's
        BATTERY_STATUS percent when no exact charge is known."""
        frac = self.ap.battery_fraction
        if frac is not None and math.isfinite(frac):
            return min(max(int(math.floor(frac * 100.0 + 1e-9)), 0), 100)
        b = self.hil.battery
        if b is not None and 0 <= b.battery_remaining <= 100:
            return int(b.battery_remaining)
        return -1

    # --- messages --------------------------------------------------------------------------
    def heartbeat(self):
        ident = self.identity
        mode = self.mode()
        armed = self.commander.armed
        return self.mav.heartbeat_encode(
            ident.mav_type, ident.autopilot, ident.base_mode(mode, armed),
            ident.custom_mode(mode), system_status(armed, self.armable(), self.failsafe()))

    HEALTH_WINDOW_S = 0.5

    def _sensor_health(self) -> int:
        """Sensors and outputs seen working over the last window (shared by all links)."""
        now = self.clock()
        if now - self._health_at < self.HEALTH_WINDOW_S:
            return self._sensor_health_bits | self._gps_health(now)
        bits = self.hil.sensor_bits
        self.hil.sensor_bits = 0
        health = 0
        for fields, sensor in self._FIELD_BITS:
            if bits & fields:
                health |= sensor
        failures = self.ap.sensor_failures
        for sensor, bit in self._FAILURE_BITS:    # injected failures clear their bits
            if failures.failed(sensor):
                health &= ~bit
        if self.ap.frames > self._frames_at_report:
            health |= M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        self._frames_at_report = self.ap.frames
        self._health_at = now
        self._sensor_health_bits = health
        return health | self._gps_health(now)

    def _gps_health(self, now: float) -> int:
        """The GPS bit, judged at every call rather than once per window: it follows the
        estimate's readiness, which the face reports the moment it changes, and in fast
        lockstep a 0.5 s wall-clock window is several simulated seconds.

        MAVSDK reads the GPS bit (present and healthy) as is_global_position_ok: healthy
        only with a 3D fix and an estimate that uses it (PX4 likewise reports the GPS
        healthy only when the estimator's GPS checks pass)."""
        if self.ap.sensor_failures.failed("gps"):
            return 0
        if self.hil.gps is not None and self.hil.gps.fix_type >= 3 and \
                now - self.hil.gps_wall_s < 2.0 and self.ready():
            return M.MAV_SYS_STATUS_SENSOR_GPS
        return 0

    def sys_status(self):
        ap, cm = self.ap, self.commander
        health = self._sensor_health()
        if self.ready() and not ap.degraded():      # not just after a sensor gap
            health |= M.MAV_SYS_STATUS_AHRS | self.CONTROLS
        remaining = self.battery_remaining()
        frac = ap.battery_fraction
        charge_ok = frac is None or self.params is None or battery_charge_state(
            frac, self.params.get) < M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if ap.v_bus >= cm.battery_min_v and charge_ok:
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        if self.armable():                 # MAVSDK's is_armable reads this bit alone
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        present = self.SENSORS_PRESENT | M.MAV_SYS_STATUS_GEOFENCE
        enabled = present
        if not cm.fence_enabled:
            enabled &= ~M.MAV_SYS_STATUS_GEOFENCE
        if not cm.fence_breach:
            health |= M.MAV_SYS_STATUS_GEOFENCE        # no breach (MAVProxy reads this bit)
        current_ca = -1
        if self.hil.battery is not None:
            current_ca = int(self.hil.battery.current_battery)
        drop, errors = self.comm_errors()
        return self.mav.sys_status_encode(
            present, enabled, health & present, 0, _u16(ap.v_bus * 1000), current_ca,
            remaining, min(int(drop), 10000), min(int(errors), UINT16_MAX), 0, 0, 0, 0)

    def extended_sys_state(self):
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED,
                                                  int(self.commander.landed_state))

    def battery_status(self):
        b = self.hil.battery
        remaining = self.battery_remaining()
        if b is not None:
            voltages = list(b.voltages)
            current, consumed = b.current_battery, b.current_consumed
        else:
            voltages = [_u16(self.ap.v_bus * 1000)] + [UINT16_MAX] * 9
            current, consumed = -1, -1
        state = M.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        frac = self.ap.battery_fraction                      # the exact charge, as judged
        if frac is not None and self.params is not None:
            state = battery_charge_state(frac, self.params.get)
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, voltages, current,
            consumed, -1, remaining, 0, state)

    def gps_raw_int(self):
        g = self.hil.gps
        if g is None:
            return self.mav.gps_raw_int_encode(self.time_usec(), M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0,
                                               UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT16_MAX, 0)
        return self.mav.gps_raw_int_encode(g.time_usec, g.fix_type, g.lat, g.lon, g.alt, g.eph,
                                           g.epv, g.vel, g.cog, g.satellites_visible)

    def global_position_int(self):
        st = self.ap.state
        pos = self.commander.global_position()
        home = self.commander.home
        if st is None or pos is None or home is None:
            return None
        lat, lon, alt = pos
        v = st.v_ned
        yaw = euler_from_quat(st.q_ned_b)[2]
        return self.mav.global_position_int_encode(
            self.time_boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000)), int(round((alt - home[2]) * 1000)), _i16(v[0] * 100),
            _i16(v[1] * 100), _i16(v[2] * 100), int(round(math.degrees(yaw) * 100)) % 36000)

    def local_position_ned(self):
        st = self.ap.state
        if st is None:
            return None
        p, v = st.p_ned, st.v_ned
        return self.mav.local_position_ned_encode(self.time_boot_ms(), p[0], p[1], p[2],
                                                  v[0], v[1], v[2])

    def attitude(self):
        st = self.ap.state
        if st is None:
            return None
        roll, pitch, yaw = euler_from_quat(st.q_ned_b)
        w = st.w_b
        return self.mav.attitude_encode(self.time_boot_ms(), roll, pitch, yaw, w[0], w[1], w[2])

    def attitude_quaternion(self):
        st = self.ap.state
        if st is None:
            return None
        q, w = st.q_ned_b, st.w_b
        return self.mav.attitude_quaternion_encode(self.time_boot_ms(), q[0], q[1], q[2], q[3],
                                                   w[0], w[1], w[2], [0.0] * 4)

    def odometry(self):
        st = self.ap.state
        if st is None:
            return None
        q = np.asarray(st.q_ned_b, dtype=float)
        q0, q1, q2, q3 = q
        R = np.array([
            [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3]])
        v_b = R.T @ np.asarray(st.v_ned, dtype=float)        # ODOMETRY velocity is body FRD
        nan21 = [math.nan] + [0.0] * 20
        p, w = st.p_ned, st.w_b
        return self.mav.odometry_encode(
            self.time_usec(), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, p[0], p[1], p[2],
            [float(x) for x in q], v_b[0], v_b[1], v_b[2], w[0], w[1], w[2], nan21, nan21, 0,
            M.MAV_ESTIMATOR_TYPE_NAIVE if self.ap.use_truth else M.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            -1)

    def vfr_hud(self):
        st = self.ap.state
        pos = self.commander.global_position()
        if st is None:
            return None
        v = st.v_ned
        ground = math.hypot(v[0], v[1])
        heading = int(round(math.degrees(euler_from_quat(st.q_ned_b)[2]))) % 360
        throttle = float(np.mean(self.ap.u)) / max(self.ap.v_bus, 1.0) * 100.0
        alt = pos[2] if pos is not None else -float(st.p_ned[2])
        # No air-data sensor: airspeed is reported as the ground speed.
        return self.mav.vfr_hud_encode(ground, ground, heading, int(round(throttle)), alt, -v[2])

    def altitude(self):
        st = self.ap.state
        pos = self.commander.global_position()
        home = self.commander.home
        if st is None or pos is None or home is None:
            return None
        amsl = pos[2]
        return self.mav.altitude_encode(self.time_usec(), amsl, amsl, -float(st.p_ned[2]),
                                        amsl - home[2], math.nan, math.nan)

    def home_position(self):
        home = self.commander.home
        origin = self.ap.home()
        # not before the estimate is usable: MAVSDK's is_home_position_ok is "a
        # HOME_POSITION arrived", and PX4 sets home only from a valid global position
        if home is None or not self.ready():
            return None
        lat, lon, alt = home[0], home[1], home[2]
        x = y = z = 0.0
        if origin is not None:     # home in the local NED frame (its origin may differ)
            x, y, z = (float(v) for v in ned_from_global(lat, lon, alt, origin))
        return self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                             int(round(alt * 1000)), x, y, z, [1.0, 0, 0, 0],
                                             0.0, 0.0, 0.0, self.time_usec())

    def esc_telemetry_1_to_4(self):
        ap = self.ap
        esc = self.hil.esc
        rpm = [_u16(w * 30.0 / math.pi) for w in ap.omega]
        volts = [_u16(u * 100) for u in ap.u]
        current = list(esc.current) if esc is not None else [0] * 4
        return self.mav.esc_telemetry_1_to_4_encode([0] * 4, volts, current, [0] * 4, rpm,
                                                    [ap.frames & 0xFFFF] * 4)

    def actuator_output_status(self):
        ap = self.ap
        v_bus = max(ap.v_bus, 1.0)
        outputs = [float(min(max(u / v_bus, 0.0), 1.0)) for u in ap.u] + [0.0] * 28
        return self.mav.actuator_output_status_encode(self.time_usec(), 0xF, outputs)

    def servo_output_raw(self):
        ap = self.ap
        v_bus = max(ap.v_bus, 1.0)
        # PWM-equivalent of the motor commands (1000 us idle .. 2000 us full bus voltage).
        pwm = [int(1000 + 1000 * min(max(u / v_bus, 0.0), 1.0)) for u in ap.u]
        return self.mav.servo_output_raw_encode(self.time_usec() & 0xFFFFFFFF, 0, *pwm,
                                                *([0] * 12))

    def system_time(self):
        return self.mav.system_time_encode(int(time.time() * 1e6), self.time_boot_ms())

    def mission_current(self):
        return self.missions.current_msg() if self.missions is not None else None

    def current_mode(self):
        return self.modes.current_mode_msg() if self.modes is not None else None

    def available_modes_monitor(self):
        return self.modes.monitor_msg() if self.modes is not None else None

    def autopilot_version(self):
        return self.version() if self.version is not None else None

    def encoder(self, name: str):
        """The builder of message ``name``: this view's method of the same name in lower
        case (getattr on the view itself, not the vehicle; None: no such message here)."""
        return getattr(self, name.lower(), None)


class MessageSource(Protocol):
    """What the telemetry service asks of its view (:class:`VehicleView`)."""

    def encoder(self, name: str) -> Callable[[], Any] | None:
        """The builder of message ``name`` (it returns None while there is no data)."""


class TelemetryService:
    """Per-link message intervals, scheduled on the face's clock."""

    def __init__(self, clock, out, view: MessageSource, links: dict[int, str]):
        self.clock = clock
        self.out = out
        self.view = view
        self._defaults = {}
        self._intervals: dict[int, dict[int, float]] = {}
        self._due: dict[int, dict[int, float]] = {}
        self._encoders: dict[int, object] = {}
        self._names: dict[int, str] = {}
        now = clock()
        for name in set().union(*(DEFAULT_RATES_HZ[k] for k in DEFAULT_RATES_HZ), EXTRA_MESSAGES):
            fn = view.encoder(name)
            if fn is None:
                raise ValueError(f"no encoder for {name}")
            self._encoders[msg_id(name)] = fn
            self._names[msg_id(name)] = name
        for link, kind in links.items():
            rates = DEFAULT_RATES_HZ[kind]
            self._defaults[link] = {msg_id(n): 1.0 / hz for n, hz in rates.items()}
            self._intervals[link] = dict(self._defaults[link])
            # Stagger the first sends so a link does not start with one big burst.
            self._due[link] = {mid: now + (k % 10) * 0.01
                               for k, mid in enumerate(self._intervals[link])}
        self._next = now
        self.sent = 0

    def supports(self, mid: int) -> bool:
        return mid in self._encoders

    def interval_s(self, link: int, mid: int) -> float | None:
        return self._intervals[link].get(mid)

    def set_interval(self, link: int, mid: int, interval_us: float) -> tuple[bool, str]:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics; (ok, reason)."""
        if mid not in self._encoders:
            return False, "unsupported"
        if self._names[mid] in FIXED_RATE:
            return False, "denied"
        intervals = self._intervals[link]
        if interval_us == -1:
            intervals.pop(mid, None)
            self._due[link].pop(mid, None)
            return True, ""
        if interval_us == 0:
            default = self._defaults[link].get(mid)
            if default is None:
                intervals.pop(mid, None)
                self._due[link].pop(mid, None)
                return True, ""
            interval_s = default
        elif interval_us > 0:
            interval_s = max(interval_us * 1e-6, MIN_INTERVAL_S)
        else:
            return False, "denied"
        intervals[mid] = interval_s
        now = self.clock()
        self._due[link][mid] = now
        self._next = min(self._next, now)
        return True, ""

    def build(self, mid: int):
        fn = self._encoders.get(mid)
        return fn() if fn is not None else None

    BUDGET = 6          # messages per call: a second's boundary spreads over a few turns

    def tick(self) -> None:
        now = self.clock()
        if now < self._next:
            return
        nxt = math.inf
        budget = self.BUDGET
        for link, due in self._due.items():
            intervals = self._intervals[link]
            for mid, t in due.items():
                if t <= now:
                    if budget <= 0:
                        self._next = now       # the rest on the next loop turn
                        return
                    budget -= 1
                    msg = self.build(mid)
                    if msg is not None:
                        self.out.link_broadcast(link, msg)
                        self.sent += 1
                    iv = intervals[mid]
                    t += iv
                    if t < now - iv:           # fell behind (a long stall): no burst
                        t = now + iv
                    due[mid] = t
                nxt = min(nxt, t)
        self._next = nxt


def battery_charge_state(frac: float, param) -> int:
    """MAV_BATTERY_CHARGE_STATE of the charge ``frac`` (0..1) on the failsafe's levels:
    below BAT_EMERGEN_THR emergency, below BAT_CRIT_THR critical, below BAT_LOW_THR low."""
    if frac < decimal_of_float32(param("BAT_EMERGEN_THR")):
        return M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    if frac < decimal_of_float32(param("BAT_CRIT_THR")):
        return M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    if frac < decimal_of_float32(param("BAT_LOW_THR")):
        return M.MAV_BATTERY_CHARGE_STATE_LOW
    return M.MAV_BATTERY_CHARGE_STATE_OK
