"""Failsafes: conditions watched on the plant's clock, each with a timeout and an action.

Every frame the commander fills :class:`FailsafeInputs` and calls
:meth:`FailsafeMonitor.update`; it returns the failsafes that have just
fired.  A failsafe fires once when its condition has held for its timeout and
fires again only after the condition has cleared (latched), so the pilot can
take over after the action.  Nothing here reads a clock: time is an input, and
the tests drive it with a fake one.

The battery levels are judged on the charge as a float (the fuel gauge's
NAMED_VALUE_FLOAT "BAT_SOC", not BATTERY_STATUS's whole percent) against the
thresholds as decimals: a parameter stored in single precision reads back as
0.15000000596 for 0.15, which :func:`decimal_of_float32` undoes, so a charge
of exactly 0.15 is not "below 15 %".  BAT_EMERGEN_THR has PX4's name, default
(0.05) and meaning (land immediately).  PX4's COM_LOW_BAT_ACT = 3 returns at
the critical level; here 3 returns at the low level and lands at the critical
one (as before), and the emergency level lands even after the pilot took over.

| failsafe | condition | timeout | action |
| --- | --- | --- | --- |
| gcs | in the air, a GCS was seen, no heartbeat (or the link reported lost) | COM_DL_LOSS_T | NAV_DLL_ACT |
| manual | in the air in an operator mode, no MANUAL_CONTROL | COM_RC_LOSS_T | NAV_RCL_ACT |
| offboard | in Offboard, no setpoint | COM_OF_LOSS_T | Hold |
| battery_low | charge below BAT_LOW_THR | - | Return if COM_LOW_BAT_ACT = 3, else warn |
| battery_critical | charge below BAT_CRIT_THR | - | Land if COM_LOW_BAT_ACT ≥ 2, else warn |
| battery_emergency | charge below BAT_EMERGEN_THR | - | Land at once if COM_LOW_BAT_ACT ≥ 2 (again, if the pilot had taken over), else warn |
| geofence | in the air, outside the fence | - | GF_ACTION |
| gps | armed, GPS fix lost (or no HIL_GPS); stays lost until the fix returns | COM_POS_FS_DELAY | in the air: land in place without position feedback; on the ground: warn |
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import math

from .flight_params import (ACT_HOLD, ACT_LAND, ACT_RETURN, ACT_TERMINATE, GF_HOLD, GF_LAND,
                            GF_RETURN, GF_TERMINATE, GF_WARN)


class Action(enum.IntEnum):
    """Failsafe actions, by severity (a failsafe never replaces a more severe one)."""
    NONE = 0
    WARN = 1
    HOLD = 2
    RETURN = 3
    LAND = 4
    LAND_BLIND = 5        # land in place, no horizontal position feedback (GPS lost)
    TERMINATE = 6         # motors off


def nav_action(code: int) -> Action:
    """NAV_DLL_ACT / NAV_RCL_ACT encoding → Action."""
    return {ACT_HOLD: Action.HOLD, ACT_RETURN: Action.RETURN, ACT_LAND: Action.LAND,
            ACT_TERMINATE: Action.TERMINATE}.get(int(code), Action.NONE)


def fence_action(code: int) -> Action:
    """GF_ACTION encoding → Action."""
    return {GF_WARN: Action.WARN, GF_HOLD: Action.HOLD, GF_RETURN: Action.RETURN,
            GF_TERMINATE: Action.TERMINATE, GF_LAND: Action.LAND}.get(int(code), Action.NONE)


@functools.lru_cache(maxsize=64)          # the thresholds are read every frame
def decimal_of_float32(x: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``x`` (0.15000000596 → 0.15).

    Parameters travel as float32 (PARAM_VALUE); a threshold read back from one is the
    float32 nearest the decimal the user wrote, up to 6e-9 away from it.  A value that is
    not a float32 (a float64 override) comes back unchanged.
    """
    import numpy as np
    x = float(x)
    if not math.isfinite(x):
        return x
    f = np.float32(x)
    if float(f) != x:
        return x
    return float(np.format_float_positional(f, unique=True, trim="-"))


@dataclass
class FailsafeInputs:
    t_s: float
    armed: bool
    in_air: bool
    operator_mode: bool = False            # ALTITUDE or POSITION
    offboard_mode: bool = False
    gcs_seen: bool = False
    gcs_last_s: float | None = None        # last GCS heartbeat (sim time)
    gcs_lost: bool = False                 # the MAVLink face says the link is lost
    manual_last_s: float | None = None     # last MANUAL_CONTROL
    offboard_last_s: float | None = None   # last offboard setpoint
    battery_fraction: float | None = None  # 0..1, None = unknown
    fence_breach: str | None = None        # why outside, or None
    gps_seen: bool = False
    gps_ok: bool = True                    # 3D fix in the last HIL_GPS
    gps_last_s: float | None = None        # last HIL_GPS


@dataclass(frozen=True)
class Fired:
    name: str
    action: Action
    text: str                  # the STATUSTEXT


class _Latch:
    """Condition held for ``timeout``: fire once, re-arm when it clears."""
    __slots__ = ("since", "fired")

    def __init__(self):
        self.since = None
        self.fired = False

    def step(self, cond: bool, t: float, timeout: float) -> bool:
        if not cond:
            self.since, self.fired = None, False
            return False
        if self.since is None:
            self.since = t
        if not self.fired and t - self.since >= timeout:
            self.fired = True
            return True
        return False

    @property
    def active(self) -> bool:
        return self.fired


class FailsafeMonitor:
    """The failsafe state machines; ``param(name)`` reads the flight parameters."""

    def __init__(self, param):
        self.param = param
        self.latches = {name: _Latch() for name in
                        ("gcs", "manual", "offboard", "battery_low", "battery_critical",
                         "battery_emergency", "geofence", "gps")}
        self.cleared: list[str] = []       # failsafes whose condition has just cleared

    def active(self, name: str) -> bool:
        return self.latches[name].active

    def update(self, x: FailsafeInputs) -> list[Fired]:
        p = self.param
        out: list[Fired] = []
        before = {n: l.active for n, l in self.latches.items()}
        t = x.t_s
        fly = x.armed and x.in_air

        # ground-station link: only in the air and only after a GCS was seen
        # (each parameter is read only when its condition can hold: this runs every frame)
        lost = fly and x.gcs_seen and (x.gcs_lost or (x.gcs_last_s is not None
                                                      and t - x.gcs_last_s > p("COM_DL_LOSS_T")))
        if self.latches["gcs"].step(lost, t, 0.0):
            act = nav_action(p("NAV_DLL_ACT"))
            if act is not Action.NONE:
                out.append(Fired("gcs", act, f"Failsafe: ground station link lost: "
                                             f"{act.name.lower()}"))

        # manual control, in the operator modes
        rc_lost = fly and x.operator_mode and (x.manual_last_s is None
                                               or t - x.manual_last_s > p("COM_RC_LOSS_T"))
        if self.latches["manual"].step(rc_lost, t, 0.0):
            act = nav_action(p("NAV_RCL_ACT"))
            if act is Action.NONE:
                act = Action.WARN
            out.append(Fired("manual", act, f"Failsafe: manual control lost: "
                                            f"{act.name.lower()}"))

        # offboard setpoints
        of_lost = x.armed and x.offboard_mode and (
            x.offboard_last_s is None or t - x.offboard_last_s > p("COM_OF_LOSS_T"))
        if self.latches["offboard"].step(of_lost, t, 0.0):
            out.append(Fired("offboard", Action.HOLD, "Failsafe: offboard setpoints lost: hold"))

        # battery: the charge as a float against the thresholds as decimals
        frac = x.battery_fraction
        watch = x.armed and frac is not None
        thr = (lambda n: decimal_of_float32(p(n))) if watch else None
        emerg = watch and frac < thr("BAT_EMERGEN_THR")
        crit = watch and frac < thr("BAT_CRIT_THR")
        low = watch and frac < thr("BAT_LOW_THR")
        # each level's latch steps every frame (a drop past two levels at once fires the
        # more severe one; the other is then already latched and stays quiet)
        f_emerg = self.latches["battery_emergency"].step(emerg, t, 0.0)
        f_crit = self.latches["battery_critical"].step(crit, t, 0.0)
        f_low = self.latches["battery_low"].step(low, t, 0.0)
        act_code = int(p("COM_LOW_BAT_ACT")) if (f_emerg or f_crit or f_low) else 0
        if f_emerg:
            act = Action.LAND if (act_code >= 2 and fly) else Action.WARN
            out.append(Fired("battery_emergency", act,
                             f"Failsafe: battery emergency ({frac:.2%}): {act.name.lower()}"))
        elif f_crit:
            act = Action.LAND if (act_code >= 2 and fly) else Action.WARN
            out.append(Fired("battery_critical", act,
                             f"Failsafe: battery critical ({frac:.2%}): {act.name.lower()}"))
        elif f_low:
            act = Action.RETURN if (act_code == 3 and fly) else Action.WARN
            out.append(Fired("battery_low", act,
                             f"Failsafe: battery low ({frac:.2%}): {act.name.lower()}"))

        # geofence
        if self.latches["geofence"].step(fly and x.fence_breach is not None, t, 0.0):
            act = fence_action(p("GF_ACTION"))
            if act is not Action.NONE:
                out.append(Fired("geofence", act, f"Failsafe: geofence breached "
                                                  f"({x.fence_breach}): {act.name.lower()}"))

        # GPS: fix lost, or the receiver fell silent.  Watched while armed; once lost it
        # stays lost (landed, disarmed) until the fix really returns, and only then
        # clears ("GPS fix regained"); on the ground the loss is only announced
        gps = self.latches["gps"]
        gps_bad = x.gps_seen and (x.armed or gps.active) and (
            not x.gps_ok or (x.gps_last_s is not None and t - x.gps_last_s > 1.0))
        if gps.step(gps_bad, t, p("COM_POS_FS_DELAY") if gps_bad else 0.0):
            if fly:
                out.append(Fired("gps", Action.LAND_BLIND,
                                 "Failsafe: GPS lost: landing in place"))
            else:
                out.append(Fired("gps", Action.WARN, "GPS lost"))

        self.cleared = [n for n, l in self.latches.items() if before[n] and not l.active]
        return out
