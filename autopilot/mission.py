"""Mission execution: the MissionStore's items as a program of flight steps (paper §4.3).

:meth:`MissionRunner.program` is a generator of :mod:`autopilot.flight`
steps, resumed by the flight logic each time a step completes, so each step
is planned from where the previous one ended.  Consecutive waypoints without a
hold time are flown as one trajectory (corners blended inside the acceptance
radius, DO_CHANGE_SPEED applied from the next leg on, no stop in between);
the trajectory stops at the last of them.  Progress goes back through the
store: ``set_current`` (MISSION_CURRENT) as an item starts, ``reached``
(MISSION_ITEM_REACHED) as a waypoint is passed or arrived at.

| item | behaviour |
| --- | --- |
| NAV_TAKEOFF | vertical climb to its altitude (from the ground: the takeoff) |
| NAV_WAYPOINT | fly to it; param1 hold (s), param2 acceptance radius (m), param4 yaw (deg, NaN: along the path) |
| NAV_LOITER_UNLIM | fly there and hold until the mode changes |
| NAV_LOITER_TIME | fly there and hold param1 s |
| NAV_LOITER_TURNS | param1 turns of radius param3 (> 0 clockwise) about it: a circle, or a helix from the current height to its altitude |
| NAV_RETURN_TO_LAUNCH | climb to RTL_RETURN_ALT, fly home, land |
| NAV_LAND | fly over it at the current height and land (x = y = 0: where it is) |
| NAV_DELAY | hold param1 s |
| DO_CHANGE_SPEED | param1 0/1: horizontal speed, 2: climb, 3: descent; param2 m/s (−1: unchanged) |
| DO_JUMP | to item param1, param2 times (−1: for ever) |
| CONDITION_YAW | turn on the spot to param1 deg (param4 = 1: relative, param3 −1 ccw) |
| DO_SET_HOME | the Return point: param1 = 1 here, else the item's position |

Other DO_ commands are skipped; other NAV_ commands are skipped with a warning.
Positions: global frames (x, y degE7; altitude MSL, relative or terrain-relative,
the last treated as relative: the ground is flat) and MAV_FRAME_LOCAL_NED
(x, y in 1e-4 m, z down); x = y = 0 in a global frame means "where it is".
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .flight_state import Phase
from .flight_steps import FollowStep, HoldStep, LandStep, TakeoffStep
from .geo import ned_from_global
from .trajectory import Helix, Line, Path, helix_entry, plan_profile, polyline_path, Trajectory

log = logging.getLogger(__name__)

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
CONDITION_YAW = 115
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
NAV_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME,
                NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_DELAY)
_ENDPOINTS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM)

FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION = 0, 1, 2
FRAMES_MSL = (0, 5)                    # MAV_FRAME_GLOBAL, GLOBAL_INT
FRAMES_RELATIVE = (3, 6, 10, 11)       # GLOBAL_RELATIVE_ALT(_INT), GLOBAL_TERRAIN_ALT(_INT)

SEV_WARNING, SEV_INFO = 4, 6


class MissionError(ValueError):
    """The mission cannot be flown (reason in the message, for a STATUSTEXT)."""


def item_target(item, home, current_p: np.ndarray) -> np.ndarray:
    """NED target (from home, the NED origin) of a positional item.  x = y = 0 in a global
    frame keeps the current horizontal position; a relative altitude is −z."""
    f = item.frame
    if f == FRAME_LOCAL_NED:
        return np.array([item.x * 1e-4, item.y * 1e-4, float(item.z)])
    if f in FRAMES_MSL or f in FRAMES_RELATIVE:
        if item.x == 0 and item.y == 0:
            ne = np.asarray(current_p, float)[:2].copy()
        else:
            if home is None:
                raise MissionError("home position not known yet")
            ne = ned_from_global(item.x * 1e-7, item.y * 1e-7, home[2], home)[:2]
        if f in FRAMES_MSL:
            if home is None:
                raise MissionError("home position not known yet")
            z = home[2] - float(item.z)
        else:
            z = -float(item.z)
        return np.array([ne[0], ne[1], z])
    raise MissionError(f"item {item.seq}: frame {f} not supported")


def validate(items, home) -> None:
    """Raise MissionError when the mission cannot be flown as uploaded."""
    if not items:
        raise MissionError("no mission")
    for it in items:
        if it.command in NAV_COMMANDS and it.command not in (NAV_RETURN_TO_LAUNCH, NAV_DELAY):
            if it.frame not in (FRAME_LOCAL_NED,) + FRAMES_MSL + FRAMES_RELATIVE:
                raise MissionError(f"item {it.seq}: frame {it.frame} not supported")
            if it.frame != FRAME_LOCAL_NED and (it.x or it.y) and home is None:
                raise MissionError("home position not known yet")
            if not math.isfinite(it.z):
                raise MissionError(f"item {it.seq}: altitude is not a number")
        if it.command == DO_JUMP and not (0 <= int(it.param1) < len(items)):
            raise MissionError(f"item {it.seq}: DO_JUMP to {it.param1:g} outside the mission")


def return_steps(fl, param, on_landed=None, direct: bool = False):
    """Return: climb to RTL_RETURN_ALT above home (if lower and farther than RTL_MIN_DIST),
    fly home at that height, land (``on_landed()`` at touchdown).  A generator of steps.

    ``direct`` (a geofence breach): leave at once, climbing on the way home (one
    straight line to home at the return height, turning while flying) instead of
    climbing on the spot outside the fence and turning there first."""
    home = fl.home_ned
    rtl_alt = param("RTL_RETURN_ALT")
    gf = param("GF_MAX_VER_DIST")
    if gf > 0:
        rtl_alt = min(rtl_alt, max(gf - 1.0, 1.0))
    z_rtl = home[2] - rtl_alt

    def climb(fl_, p0, psi, t0):
        if math.hypot(p0[0] - home[0], p0[1] - home[1]) <= param("RTL_MIN_DIST"):
            return None
        if p0[2] <= z_rtl + 0.05:
            return None
        return fl_.trajectory(Path([Line(p0, np.array([p0[0], p0[1], z_rtl]))]), fl_.caps(),
                              t0, psi)

    def go_home(fl_, p0, psi, t0):
        end = np.array([home[0], home[1], p0[2]])
        if np.linalg.norm(end - p0) < 0.05:
            return None
        return fl_.trajectory(Path([Line(p0, end)]), fl_.caps(), t0, psi)

    if direct:
        def home_climbing(fl_, p0, psi, t0):
            far = math.hypot(p0[0] - home[0], p0[1] - home[1]) > param("RTL_MIN_DIST")
            end = np.array([home[0], home[1], min(p0[2], z_rtl) if far else p0[2]])
            if np.linalg.norm(end - p0) < 0.05:
                return None
            return fl_.trajectory(Path([Line(p0, end)]), fl_.caps(), t0, psi)

        yield FollowStep(home_climbing, "return: home", turn_first=False, acc_rad_m=0.5)
        yield LandStep(on_landed=on_landed)
        return
    yield FollowStep(climb, "return: climb", turn_first=False, fixed_heading=None,
                     acc_rad_m=math.inf)
    yield FollowStep(go_home, "return: home", acc_rad_m=0.5)
    yield LandStep(on_landed=on_landed)


class MissionRunner:
    """Executes the mission of a MissionStore on a FlightLogic (see the module table)."""

    def __init__(self, store, home_fn, announce, param):
        self.store = store
        self.home_fn = home_fn            # () -> (lat, lon, alt) or None
        self.announce = announce          # (severity, text)
        self.param = param
        self.jumps: dict[int, int] = {}
        self.cruise = None                # DO_CHANGE_SPEED overrides (m/s)
        self.climb = None
        self.descent = None
        self.finished = False
        self.landed = False
        self.started = False

    def reset(self) -> None:
        self.jumps.clear()
        self.cruise = self.climb = self.descent = None
        self.finished = False
        self.landed = False
        self.started = False

    # --- helpers --------------------------------------------------------------------------
    def _set_current(self, seq: int) -> None:
        if seq != self.store.current:
            self.store.set_current(seq)

    def _next_nav(self, seq: int) -> int:
        items = self.store.mission
        k = seq + 1
        while k < len(items) and items[k].command not in NAV_COMMANDS \
                and items[k].command != DO_JUMP:
            k += 1
        return k

    def _apply_speed(self, it, speeds: dict) -> None:
        kind, v = int(round(it.param1)), float(it.param2)
        if not (math.isfinite(v) and v > 0):
            return
        key = {0: "cruise", 1: "cruise", 2: "climb", 3: "descent"}.get(kind)
        if key:
            speeds[key] = v

    def _caps(self, fl, speeds):
        return fl.caps(cruise=speeds.get("cruise"), climb=speeds.get("climb"),
                       descent=speeds.get("descent"))

    def _target(self, fl, it, p_prev):
        return item_target(it, self.home_fn(), p_prev)

    def _chain(self, fl, seq: int):
        """Waypoints flown through from ``seq``: [(seq, item)], per-leg speeds, next seq."""
        items = self.store.mission
        speeds = {"cruise": self.cruise, "climb": self.climb, "descent": self.descent}
        chain, leg_speeds = [], []
        k = seq
        while True:
            it = items[k]
            chain.append((k, it))
            leg_speeds.append(dict(speeds))
            if it.command != NAV_WAYPOINT or it.param1 > 0:
                break
            j = k + 1
            local = dict(speeds)
            while j < len(items) and items[j].command == DO_CHANGE_SPEED:
                self._apply_speed(items[j], local)
                j += 1
            if j >= len(items) or items[j].command not in _ENDPOINTS:
                break
            speeds = local
            k = j
        self.cruise, self.climb, self.descent = (speeds["cruise"], speeds["climb"],
                                                  speeds["descent"])
        return chain, leg_speeds, k + 1

    def _go(self, fl, chain, leg_speeds, name="mission"):
        """A FollowStep through the chain's positions (planned when it starts)."""
        items = [it for _, it in chain]
        seqs = [s for s, _ in chain]
        acc = [it.param2 if (it.command == NAV_WAYPOINT and it.param2 > 0)
               else self.param("NAV_ACC_RAD") for it in items]

        def build(fl_, p0, psi, t0):
            pts = [p0]
            for it in items:
                pts.append(self._target(fl_, it, pts[-1]))
            path, piece_leg, stops = polyline_path(pts, [0.0] + acc)
            caps = [self._caps(fl_, leg_speeds[piece_leg[k]]) for k in range(len(path.pieces))]
            zones = path.zones(caps)
            return Trajectory(path, plan_profile(zones, fl_.limits(), 0.0, set(stops)), t0, psi,
                              zones, turn_rate_rad_s=fl_.yaw_rate_auto_rad_s())

        def on_mark(k):
            self.store.reached(seqs[k])
            if k + 1 < len(seqs):
                self._set_current(seqs[k + 1])

        return FollowStep(build, name, on_mark=on_mark, acc_rad_m=acc[-1])

    # --- the program ------------------------------------------------------------------------
    def program(self, fl):
        """Generator of steps flying the mission from ``store.current``."""
        self.finished = False
        self.started = True
        items = self.store.mission
        if self.store.current >= len(items) or self.store.current < 0:
            self.store.set_current(0)
        else:
            self.store.set_current(self.store.current)     # MISSION_CURRENT now
        if fl.phase is Phase.ARMED:                          # on the ground: take off first
            it = items[self.store.current] if items else None
            if it is None or it.command != NAV_TAKEOFF:
                yield TakeoffStep(self.param("MIS_TAKEOFF_ALT"))
        while True:
            items = self.store.mission
            seq = self.store.current
            if seq < 0 or seq >= len(items):
                self.finished = True
                self.announce(SEV_INFO, "Mission finished")
                return
            it = items[seq]
            cmd = it.command
            if cmd == DO_JUMP:
                target, repeat = int(it.param1), int(it.param2)
                done = self.jumps.get(seq, 0)
                if repeat < 0 or done < repeat:
                    self.jumps[seq] = done + 1
                    self._set_current(target)
                else:
                    self._set_current(seq + 1)
                continue
            if cmd == DO_CHANGE_SPEED:
                speeds = {"cruise": self.cruise, "climb": self.climb, "descent": self.descent}
                self._apply_speed(it, speeds)
                self.cruise, self.climb, self.descent = (speeds["cruise"], speeds["climb"],
                                                          speeds["descent"])
                self._set_current(seq + 1)
                continue
            if cmd == CONDITION_YAW and math.isfinite(it.param1):
                # param1 deg, param4 = 1: relative (param3 −1 ccw / +1 cw); at a stop
                yaw = math.radians(it.param1)
                if it.param4 == 1:
                    yaw = fl.ref.heading_rad + (-yaw if it.param3 < 0 else yaw)
                yield HoldStep(0.0, yaw, name="mission: yaw")
                self._set_current(seq + 1)
                continue
            if cmd == DO_SET_HOME:
                if it.param1 == 1 or (it.x == 0 and it.y == 0):
                    fl.set_home(fl.ref.p_ned)
                else:
                    fl.set_home(self._target(fl, it, fl.ref.p_ned))
                self._set_current(seq + 1)
                continue
            if cmd not in NAV_COMMANDS:
                if cmd < 100 or 5000 <= cmd < 5100:
                    self.announce(SEV_WARNING, f"Mission item {seq}: command {cmd} not "
                                               f"supported, skipped")
                self._set_current(seq + 1)
                continue
            if cmd == NAV_TAKEOFF:
                target = self._target(fl, it, fl.ref.p_ned)
                ground = fl.ground_z_ned if fl.phase is Phase.ARMED else fl.home_ned[2]
                alt = ground - target[2]
                if alt < 0.5:
                    alt = self.param("MIS_TAKEOFF_ALT")
                if fl.phase is Phase.ARMED:
                    yield TakeoffStep(alt)
                else:
                    z = fl.home_ned[2] - alt

                    def climb(fl_, p0, psi, t0, z=z):
                        if p0[2] <= z + 0.05:
                            return None
                        return fl_.trajectory(Path([Line(p0, np.array([p0[0], p0[1], z]))]),
                                              fl_.caps(), t0, psi)
                    yield FollowStep(climb, "mission: takeoff", turn_first=False,
                                     acc_rad_m=math.inf)
                self.store.reached(seq)
                self._set_current(seq + 1)
                continue
            if cmd in _ENDPOINTS:
                chain, leg_speeds, nxt = self._chain(fl, seq)
                yield self._go(fl, chain, leg_speeds)
                last_seq, last = chain[-1]
                yaw = math.radians(last.param4) if math.isfinite(last.param4) else None
                if last.command == NAV_WAYPOINT:
                    if last.param1 > 0 or yaw is not None:
                        yield HoldStep(max(last.param1, 0.0), yaw, name="mission: hold")
                elif last.command == NAV_LOITER_TIME:
                    yield HoldStep(max(last.param1, 0.0), yaw, name="mission: loiter")
                else:                                   # NAV_LOITER_UNLIM
                    yield HoldStep(math.inf, yaw, name="mission: loiter")
                self._set_current(nxt)
                continue
            if cmd == NAV_LOITER_TURNS:
                yield from self._loiter_turns(fl, it)
                self.store.reached(seq)
                self._set_current(seq + 1)
                continue
            if cmd == NAV_DELAY:
                yield HoldStep(max(it.param1, 0.0), name="mission: delay")
                self._set_current(seq + 1)
                continue
            if cmd == NAV_RETURN_TO_LAUNCH:
                # the landing disarms and ends the program: finish at touchdown
                yield from return_steps(fl, self.param, lambda seq=seq: self._landed_at(seq))
                return
            if cmd == NAV_LAND:
                def over(fl_, p0, psi, t0, it=it):
                    target = self._target(fl_, it, p0)
                    end = np.array([target[0], target[1], p0[2]])
                    if np.linalg.norm(end - p0) < 0.05:
                        return None
                    return fl_.trajectory(Path([Line(p0, end)]), fl_.caps(), t0, psi)
                yield FollowStep(over, "mission: to land", acc_rad_m=0.5)
                yield LandStep(on_landed=lambda seq=seq: self._landed_at(seq))
                return

    def _landed_at(self, seq: int) -> None:
        self.store.reached(seq)
        self.finished = True
        self.landed = True
        self.announce(SEV_INFO, "Mission finished")

    def _loiter_turns(self, fl, it):
        """Fly to the circle, then param1 turns (a helix when the altitude changes)."""
        radius = abs(it.param3) if (math.isfinite(it.param3) and abs(it.param3) > 0.1) \
            else self.param("NAV_LOITER_RAD")
        clockwise = not (math.isfinite(it.param3) and it.param3 < 0)
        turns = max(float(it.param1), 0.0) if math.isfinite(it.param1) else 1.0
        geo = {}

        def to_entry(fl_, p0, psi, t0):
            center = self._target(fl_, it, p0)
            geo["center"] = center
            entry, phi = helix_entry(center[:2], radius, p0)
            geo["phi"] = phi
            if np.linalg.norm(entry - p0) < 0.05:
                return None
            return fl_.trajectory(Path([Line(p0, entry)]), self._caps(fl_, self._speeds()), t0,
                                  psi)

        def helix(fl_, p0, psi, t0):
            if turns <= 0:
                return None
            c = geo["center"]
            d = p0[:2] - c[:2]
            phi = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-3 else geo["phi"]
            h = Helix(c[:2], radius, phi, 2.0 * math.pi * turns, p0[2], c[2], clockwise)
            path = Path([h])
            zones = path.zones(self._caps(fl_, self._speeds()))
            return Trajectory(path, plan_profile(zones, fl_.limits()), t0, psi, zones)

        yield FollowStep(to_entry, "mission: to circle", acc_rad_m=0.3)
        yield FollowStep(helix, "mission: loiter turns", acc_rad_m=0.5)

    def _speeds(self):
        return {"cruise": self.cruise, "climb": self.climb, "descent": self.descent}
