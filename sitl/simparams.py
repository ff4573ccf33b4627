"""Run-time sim controls: the plant's SIM_* parameters (PARAM protocol).

Each parameter is one record (name, default, range, unit, description) and an
``apply`` function; a change takes effect at the plant's current simulated
time (the start of the next physics frame) and is logged with that time.
Read-only parameters expose the plant's counters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from .wind import Gust

SENSOR_NAMES = ("accel", "gyro", "mag", "baro", "gps", "rotor_speed")


@dataclass(frozen=True)
class SimParam:
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    doc: str
    read_only: bool = False


PARAMS = [
    SimParam("SIM_WIND_SPD", 0.0, 0.0, 50.0, "m/s", "steady wind speed"),
    SimParam("SIM_WIND_DIR", 0.0, -360.0, 360.0, "deg", "direction the steady wind comes from"),
    SimParam("SIM_WIND_VD", 0.0, -10.0, 10.0, "m/s", "steady vertical wind, positive down"),
    SimParam("SIM_WIND_TURB", 0.0, 0.0, 30.0, "m/s", "Dryden turbulence: mean wind at 20 ft "
                                                    "(W20); 0 = off"),
    SimParam("SIM_GUST_SPD", 0.0, 0.0, 30.0, "m/s", "gust amplitude (SDG 1-cos)"),
    SimParam("SIM_GUST_DIR", 0.0, -360.0, 360.0, "deg", "direction the gust comes from"),
    SimParam("SIM_GUST_VD", 0.0, -10.0, 10.0, "m/s", "gust vertical amplitude, positive down"),
    SimParam("SIM_GUST_RISE", 5.0, 0.01, 600.0, "s", "gust rise time"),
    SimParam("SIM_GUST_HOLD", 1e4, 0.0, 1e6, "s", "gust hold time after the rise"),
    SimParam("SIM_GUST_REL", 1.0, 0.0, 1.0, "-", "1: release by the mirror ramp after the hold"),
    SimParam("SIM_GUST_START", -1.0, -1.0, 1e7, "s", "simulated time the gust starts; writing "
                                                     "it schedules a gust with the SIM_GUST_* "
                                                     "values (a past time means now); -1 clears"),
    SimParam("SIM_ACC_NOISE", 1.0, 0.0, 100.0, "-", "accelerometer noise scale"),
    SimParam("SIM_GYR_NOISE", 1.0, 0.0, 100.0, "-", "gyroscope noise scale"),
    SimParam("SIM_MAG_NOISE", 1.0, 0.0, 100.0, "-", "magnetometer noise scale"),
    SimParam("SIM_BARO_NOISE", 1.0, 0.0, 100.0, "-", "barometer noise scale"),
    SimParam("SIM_GPS_NOISE", 1.0, 0.0, 100.0, "-", "GPS noise scale"),
    SimParam("SIM_RPM_NOISE", 1.0, 0.0, 100.0, "-", "rotor speed sensor noise scale"),
    SimParam("SIM_BAT_CAP", 5.0, 0.01, 1000.0, "Ah", "battery capacity"),
    SimParam("SIM_BAT_SOC", 1.0, 0.0, 1.0, "-", "battery state of charge (writing sets it now)"),
    # GPS faults (ArduPilot's SIM_GPS_GLITCH_X/Y/Z are the jump)
    SimParam("SIM_GPS_JUMP_N", 0.0, -1.0, 1.0, "deg", "GPS position jump: added to the "
                                                      "reported latitude"),
    SimParam("SIM_GPS_JUMP_E", 0.0, -1.0, 1.0, "deg", "GPS position jump: added to the "
                                                      "reported longitude"),
    SimParam("SIM_GPS_JUMP_U", 0.0, -1000.0, 1000.0, "m", "GPS position jump: added to the "
                                                          "reported altitude"),
    SimParam("SIM_GPS_DRIFT_N", 0.0, -10.0, 10.0, "m/s", "GPS drift: the reported position "
                                                         "moves north at this rate from "
                                                         "when written; 0 with "
                                                         "SIM_GPS_DRIFT_E 0 removes it"),
    SimParam("SIM_GPS_DRIFT_E", 0.0, -10.0, 10.0, "m/s", "GPS drift, east"),
    SimParam("SIM_GPS_STUCK", 0.0, 0.0, 1.0, "-", "1: the GPS repeats its last fix "
                                                   "(stuck); 0: clears"),
    SimParam("SIM_GPS_NOFIX", 0.0, 0.0, 1.0, "-", "1: the GPS loses its fix (HIL_GPS with "
                                                   "fix_type 0); 0: clears"),
] + [
    SimParam(f"SIM_MOT{j}_EFF", 1.0, 0.0, 1.0, "-", f"motor {j} health: scales its applied "
                                                      "voltage; 0 = failed")
    for j in range(1, 5)
] + [
    SimParam("SIM_RX_BAD", 0.0, 0.0, 1e12, "-", "malformed datagrams/frames dropped",
             read_only=True),
    SimParam("SIM_RX_DROP", 0.0, 0.0, 1e12, "-", "well-formed messages rejected (NaN, bad "
                                                 "values)", read_only=True),
    SimParam("SIM_RESEND", 0.0, 0.0, 1e12, "-", "lockstep frames resent after a timeout",
             read_only=True),
    SimParam("SIM_RX_FOREIGN", 0.0, 0.0, 1e12, "-", "messages to the HIL port from others "
                                                    "than the associated autopilot, ignored",
             read_only=True),
    SimParam("SIM_PAUSE_AT", -1.0, -1.0, 1e7, "s", "lockstep: hold the simulation at this "
                                                   "simulated time until set to -1, so a "
                                                   "script can change its inputs at an exact "
                                                   "time"),
    SimParam("SIM_DROP_FOR", 0.0, 0.0, 600.0, "s", "sensor gap: send no frames for this "
                                                "long from now (simulated s); the plant "
                                                "runs on, in lockstep without waiting"),
    SimParam("SIM_TIME", 0.0, 0.0, 1e12, "s", "simulated time", read_only=True),
]
BY_NAME = {p.name: p for p in PARAMS}

_NOISE = {"SIM_ACC_NOISE": "accel", "SIM_GYR_NOISE": "gyro", "SIM_MAG_NOISE": "mag",
          "SIM_BARO_NOISE": "baro", "SIM_GPS_NOISE": "gps", "SIM_RPM_NOISE": "rotor_speed"}


class SimParams:
    """Values of the SIM_* parameters, applied to a plant."""

    def __init__(self, plant, counters: Callable[[], dict]):
        self.plant = plant
        self.counters = counters
        self.values = {p.name: p.default for p in PARAMS}
        self.values["SIM_BAT_CAP"] = plant.vehicle.battery.capacity_Ah
        self.values["SIM_BAT_SOC"] = plant.vehicle.battery.initial_soc

    def names(self) -> list[str]:
        return [p.name for p in PARAMS]

    def get(self, name: str) -> float:
        live = self.counters()
        if name in live:
            return float(live[name])
        if name == "SIM_TIME":
            return self.plant.time_s
        if name == "SIM_BAT_SOC":
            return float(self.plant.x[17])
        return float(self.values[name])

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Apply a new value now; returns (accepted, reason)."""
        p = BY_NAME.get(name)
        if p is None:
            return False, f"unknown parameter {name}"
        if p.read_only:
            return False, f"{name} is read-only"
        if not math.isfinite(value) or value < p.lo or value > p.hi:
            return False, f"{name} = {value!r} outside [{p.lo:g}, {p.hi:g}] {p.unit}"
        self.values[name] = float(value)
        self._apply(name, float(value))
        self.plant.log_event(f"{name} = {value:g} {p.unit}")
        return True, ""

    def _apply(self, name: str, value: float) -> None:
        plant, v = self.plant, self.values
        if name in ("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_VD"):
            plant.wind.set_steady(v["SIM_WIND_SPD"], v["SIM_WIND_DIR"], v["SIM_WIND_VD"])
        elif name == "SIM_WIND_TURB":
            plant.wind.set_turbulence(value)
        elif name == "SIM_GUST_START":
            plant.wind.clear_gusts()
            if value >= 0.0:
                start = max(value, plant.time_s)
                plant.wind.add_gust(Gust(amplitude_m_s=v["SIM_GUST_SPD"],
                                         from_deg=v["SIM_GUST_DIR"], rise_s=v["SIM_GUST_RISE"],
                                         hold_s=v["SIM_GUST_HOLD"], start_s=start,
                                         release=v["SIM_GUST_REL"] >= 0.5,
                                         down_m_s=v["SIM_GUST_VD"]))
        elif name in _NOISE:
            plant.sensors.set_noise_scale(_NOISE[name], value)
        elif name == "SIM_BAT_CAP":
            plant.model.c = plant.model.c._replace(capacity_Ah=value)
        elif name == "SIM_BAT_SOC":
            plant.set_soc(value)
        elif name in ("SIM_GPS_JUMP_N", "SIM_GPS_JUMP_E", "SIM_GPS_JUMP_U"):
            plant.sensors.set_gps_offset(v["SIM_GPS_JUMP_N"], v["SIM_GPS_JUMP_E"],
                                         v["SIM_GPS_JUMP_U"])
        elif name in ("SIM_GPS_DRIFT_N", "SIM_GPS_DRIFT_E"):
            plant.sensors.set_gps_drift(v["SIM_GPS_DRIFT_N"], v["SIM_GPS_DRIFT_E"],
                                        plant.time_s)
        elif name in ("SIM_GPS_STUCK", "SIM_GPS_NOFIX"):
            mode = ("off" if v["SIM_GPS_NOFIX"] >= 0.5 else
                    "stuck" if v["SIM_GPS_STUCK"] >= 0.5 else None)
            plant.sensors.set_failure("gps", mode)
        elif name.startswith("SIM_MOT"):
            plant.set_motor_health(int(name[7]) - 1, value)
