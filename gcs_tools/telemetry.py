"""What a ground station knows about one vehicle, from the messages it streams.

:class:`Telemetry` keeps the last of each message of interest (with the time it
came) and derives what ``monitor`` shows and ``fly`` watches: mode, armed,
landed state, position (global and NED), attitude, speeds, battery, rotor
speeds, estimator health, mission progress and link quality.  Pure: fed
messages and times, it never reads a clock or a socket.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import px4
from .link import decode_text, mavlink

EARTH_RADIUS_M = 6371000.0     # the ground tools' sphere: the plant's GPS model's and PX4's
RPM_TO_RAD_S = math.pi / 30.0

LANDED_NAMES = {0: "undefined", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}

# SYS_STATUS sensor bits an estimator reports on (AHRS, plus GPS for position)
SENSOR_BITS = (("gyro", mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO),
               ("accel", mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
               ("mag", mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG),
               ("baro", mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
               ("gps", mavlink.MAV_SYS_STATUS_SENSOR_GPS),
               ("ahrs", mavlink.MAV_SYS_STATUS_AHRS),
               ("motors", mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS))

ESTIMATOR_FLAGS = (("att", mavlink.ESTIMATOR_ATTITUDE), ("vel", mavlink.ESTIMATOR_VELOCITY_HORIZ),
                   ("vz", mavlink.ESTIMATOR_VELOCITY_VERT),
                   ("pos", mavlink.ESTIMATOR_POS_HORIZ_ABS),
                   ("alt", mavlink.ESTIMATOR_POS_VERT_ABS))


def distance_m(lat1, lon1, lat2, lon2) -> float:
    """Flat-Earth horizontal distance (m) between two nearby points (deg)."""
    dn = math.radians(lat2 - lat1) * EARTH_RADIUS_M
    de = math.radians(lon2 - lon1) * EARTH_RADIUS_M * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


@dataclass
class Telemetry:
    """The latest state of one vehicle (system id) as its messages tell it."""
    system: int
    component: int = 1
    last: dict = field(default_factory=dict)      # message type -> message
    at: dict = field(default_factory=dict)        # message type -> time received
    rpm: dict = field(default_factory=dict)       # rotor index -> rpm (RAW_RPM)
    statustext: list = field(default_factory=list)
    reached: list = field(default_factory=list)   # MISSION_ITEM_REACHED seqs in order
    heartbeats: int = 0

    def update(self, m, now: float) -> None:
        if m.get_srcSystem() != self.system:
            return
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.get_srcComponent() != self.component:
                return
            self.heartbeats += 1
        elif kind == "STATUSTEXT":
            self.statustext.append((now, m.severity, decode_text(m.text)))
            del self.statustext[:-20]
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        elif kind == "RAW_RPM":
            self.rpm[m.index] = m.frequency
        self.last[kind] = m
        self.at[kind] = now

    def get(self, kind: str, now: float | None = None, max_age: float | None = None):
        m = self.last.get(kind)
        if m is None or max_age is None or now is None:
            return m
        return m if now - self.at[kind] <= max_age else None

    # --- status ---------------------------------------------------------------------------
    @property
    def heartbeat(self):
        return self.last.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        hb = self.heartbeat
        if hb is None:
            return "-"
        if not hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "(no custom mode)"
        if hb.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return px4.mode_name(hb.custom_mode)
        return f"custom {hb.custom_mode}"

    @property
    def landed_state(self) -> int | None:
        m = self.last.get("EXTENDED_SYS_STATE")
        return m.landed_state if m is not None else None

    @property
    def on_ground(self) -> bool | None:
        s = self.landed_state
        return None if s in (None, 0) else s == mavlink.MAV_LANDED_STATE_ON_GROUND

    # --- position -------------------------------------------------------------------------
    @property
    def position(self):
        """(lat_deg, lon_deg, alt_amsl_m, alt_rel_m) or None."""
        m = self.last.get("GLOBAL_POSITION_INT")
        if m is None:
            return None
        return m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, m.relative_alt / 1e3

    @property
    def home(self):
        """(lat_deg, lon_deg, alt_amsl_m) or None."""
        m = self.last.get("HOME_POSITION")
        if m is None:
            return None
        return m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1e3

    @property
    def altitude_rel_m(self) -> float | None:
        pos = self.position
        if pos is not None:
            return pos[3]
        m = self.last.get("LOCAL_POSITION_NED")
        return -m.z if m is not None else None

    @property
    def ned(self):
        m = self.last.get("LOCAL_POSITION_NED")
        return None if m is None else (m.x, m.y, m.z, m.vx, m.vy, m.vz)

    @property
    def ground_speed_m_s(self) -> float | None:
        m = self.last.get("LOCAL_POSITION_NED")
        if m is not None:
            return math.hypot(m.vx, m.vy)
        m = self.last.get("VFR_HUD")
        return m.groundspeed if m is not None else None

    @property
    def climb_m_s(self) -> float | None:
        m = self.last.get("LOCAL_POSITION_NED")
        if m is not None:
            return -m.vz
        m = self.last.get("VFR_HUD")
        return m.climb if m is not None else None

    @property
    def attitude_deg(self):
        m = self.last.get("ATTITUDE")
        if m is None:
            return None
        return tuple(math.degrees(a) for a in (m.roll, m.pitch, m.yaw))

    # --- battery, rotors, estimator ---------------------------------------------------------
    @property
    def battery(self):
        """(voltage_V, current_A or None, remaining_pct or None) or None."""
        m = self.last.get("BATTERY_STATUS")
        if m is not None and m.voltages[0] != 65535:
            cells = [v for v in m.voltages if v != 65535]
            volts = sum(cells) / 1e3 if len(cells) > 1 else cells[0] / 1e3
            cur = m.current_battery / 100 if m.current_battery >= 0 else None
            rem = m.battery_remaining if m.battery_remaining >= 0 else None
            return volts, cur, rem
        m = self.last.get("SYS_STATUS")
        if m is not None and m.voltage_battery not in (0, 65535):
            cur = m.current_battery / 100 if m.current_battery >= 0 else None
            rem = m.battery_remaining if m.battery_remaining >= 0 else None
            return m.voltage_battery / 1e3, cur, rem
        return None

    @property
    def rotor_speeds_rad_s(self):
        """Four rotor speeds (rad/s) from ESC telemetry or the RPM sensor, or None."""
        m = self.last.get("ESC_TELEMETRY_1_TO_4")
        if m is not None:
            return [r * RPM_TO_RAD_S for r in m.rpm]
        if len(self.rpm) >= 4:
            return [self.rpm[k] * RPM_TO_RAD_S for k in sorted(self.rpm)[:4]]
        return None

    @property
    def motor_outputs(self):
        """Actuator outputs as fractions (ACTUATOR_OUTPUT_STATUS) or PWM (SERVO_OUTPUT_RAW)."""
        m = self.last.get("ACTUATOR_OUTPUT_STATUS")
        if m is not None and m.active:
            return [m.actuator[k] for k in range(min(4, m.active))], ""
        m = self.last.get("SERVO_OUTPUT_RAW")
        if m is not None:
            return [m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw], "us"
        return None

    def estimator_health(self) -> tuple[str, list[str]]:
        """('ok' | 'degraded' | 'unknown', details)."""
        details = []
        status = "unknown"
        m = self.last.get("ESTIMATOR_STATUS")
        if m is not None:
            have = [n for n, bit in ESTIMATOR_FLAGS if m.flags & bit]
            missing = [n for n, bit in ESTIMATOR_FLAGS if not m.flags & bit]
            details.append("solution " + (" ".join(have) or "none")
                           + (f" (no {' '.join(missing)})" if missing else ""))
            details.append(f"test ratios vel {m.vel_ratio:.2f} pos {m.pos_horiz_ratio:.2f} "
                           f"hgt {m.pos_vert_ratio:.2f} mag {m.mag_ratio:.2f}")
            status = "ok" if not missing else "degraded"
        s = self.last.get("SYS_STATUS")
        if s is not None:
            bad = [n for n, bit in SENSOR_BITS
                   if s.onboard_control_sensors_enabled & bit
                   and not s.onboard_control_sensors_health & bit]
            present = [n for n, bit in SENSOR_BITS if s.onboard_control_sensors_present & bit]
            if present:
                details.append("sensors " + " ".join(
                    n + ("!" if n in bad else "") for n in present))
                if status != "degraded":
                    status = "ok" if not bad else "degraded"
        return status, details

    # --- mission --------------------------------------------------------------------------
    @property
    def mission_current(self):
        """(seq, total, mission_state) from MISSION_CURRENT, or None."""
        m = self.last.get("MISSION_CURRENT")
        if m is None:
            return None
        return m.seq, getattr(m, "total", 0), getattr(m, "mission_state", 0)

    # --- text lines -----------------------------------------------------------------------
    def age(self, kind: str, now: float) -> float | None:
        t = self.at.get(kind)
        return None if t is None else now - t
