"""``quadsitl fly [MISSION] [--takeoff ALT]``: a whole flight from the command line.

Sends its ground-station heartbeat before anything else (so the vehicle
knows a GCS is there before the first command), waits for the vehicle
(heartbeat, position, home), uploads the mission if one is given (checked
completely first: a bad file sends nothing), arms (retrying while pre-arm
checks fail, e.g. an estimator still converging), takes off, flies the
mission (or hovers ``--hover`` seconds of vehicle time), returns and lands,
and waits for the vehicle to disarm.  A mission that ends in RTL or LAND
(QGroundControl's default) is its own end: nothing more is commanded.  A
live progress line shows the phase, mission item n/N, distance to the next
item, altitude, speed and battery; a summary closes the flight.  Ctrl-C
while airborne commands Return.

Exit status: 0 only for a completed flight (took off, flew the mission or
the hover, landed and disarmed); 1 when the vehicle landed or disarmed
before that (the phase is named: "the vehicle disarmed during takeoff"), or
left its mission; 2 for a refusal, a time-out or a lost vehicle.  Long
STATUSTEXTs are shown whole (their chunks joined).

Talks MAVLink only, with PX4's conventions (as QGroundControl and MAVSDK do):
COMPONENT_ARM_DISARM; NAV_TAKEOFF with param7 = AMSL altitude (home + ALT);
DO_SET_MODE to AUTO.MISSION (MISSION_START if that is refused);
NAV_RETURN_TO_LAUNCH; progress from MISSION_CURRENT / MISSION_ITEM_REACHED;
landed from EXTENDED_SYS_STATE and the heartbeat's armed flag.
"""

from __future__ import annotations

import logging
import math
import sys

from . import planfile
from .errors import UserError
from .link import mavlink
from .planfile import INT32_MAX, MissionFileError
from .telemetry import Telemetry, distance_m
from .vehicle import add_connection_arguments, connect, run_command, set_mode_command

log = logging.getLogger(__name__)

DEFAULT_TAKEOFF_M = 2.5
LOST_AFTER_S = 5.0
ARM_RETRY_S = 2.0
NON_TTY_PROGRESS_S = 5.0
LAND_COMMANDS = {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND}


class Flight:
    """One flight of one vehicle: the steps, the waiting, the progress line and the record."""

    def __init__(self, link, target, args, mission_items=(), stream=None):
        self.link = link
        self.target = target
        self.args = args
        self.items = list(mission_items)
        self.tel = Telemetry(target.system, target.component)
        self.tel.update(target.heartbeat, link.clock())
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.phase = "connecting"
        self.started = link.clock()
        self.deadline = self.started + args.timeout
        self._line_shown = False
        self._next_line = 0.0
        self._shown_item = None
        # the flight's record, for the summary
        self.path_m = 0.0
        self._last_pos = None
        self.max_alt_m = -math.inf
        self.first_battery = None
        self.t_armed = None           # (wall, vehicle ms)
        self.t_landed = None
        self.airborne = False
        self.incomplete: str | None = None     # why the flight did not complete, if it did not
        self._texts_shown = target.texts_seen

    # --- receiving ------------------------------------------------------------------------
    def on_message(self, m) -> None:
        now = self.link.clock()
        self.target.note(m)
        self.tel.update(m, now)
        if m.get_srcSystem() != self.target.system:
            return
        kind = m.get_type()
        if kind == "GLOBAL_POSITION_INT" and self.tel.armed:
            p = (m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1e3)
            if self._last_pos is not None:
                dh = distance_m(self._last_pos[0], self._last_pos[1], p[0], p[1])
                self.path_m += math.hypot(dh, p[2] - self._last_pos[2])
            self._last_pos = p
            self.max_alt_m = max(self.max_alt_m, p[2])
            if p[2] > 0.5:
                self.airborne = True
        elif kind == "STATUSTEXT":
            new = self.target.texts_seen - self._texts_shown     # whole texts (chunks joined)
            self._texts_shown = self.target.texts_seen
            for severity, text in list(self.target.statustexts)[-new:] if new else ():
                if severity <= mavlink.MAV_SEVERITY_WARNING:
                    self.say(f"vehicle: {text}")
        if self.first_battery is None and self.tel.battery is not None:
            self.first_battery = self.tel.battery

    def pump(self, until, what: str, timeout: float | None = None,
             landing_ends: bool = False) -> None:
        """Receive and show progress until ``until()``; UserError on timeout or a lost vehicle,
        :class:`FlightEnded` when the vehicle lands or disarms first (unless
        ``landing_ends``: this wait is for the landing)."""
        limit = self.deadline if timeout is None else min(self.deadline,
                                                            self.link.clock() + timeout)
        while not until():
            if not landing_ends and self.t_armed is not None:
                if not self.tel.armed:
                    raise FlightEnded(f"the vehicle disarmed during {self.phase} "
                                      f"(mode {self.tel.mode})")
                if self.airborne and self.tel.on_ground:
                    raise FlightEnded(f"the vehicle landed during {self.phase} "
                                      f"(mode {self.tel.mode})")
            for m in self.link.recv(0.05):
                self.on_message(m)
            now = self.link.clock()
            hb_age = self.tel.age("HEARTBEAT", now)
            if hb_age is not None and hb_age > LOST_AFTER_S:
                raise UserError(f"lost the vehicle while {what}: no heartbeat for "
                                f"{hb_age:.0f} s")
            if now > limit:
                raise UserError(f"timed out {what} ({self.status_text()})")
            self.progress()

    def vehicle_ms(self) -> int | None:
        m = self.tel.last.get("ATTITUDE") or self.tel.last.get("GLOBAL_POSITION_INT")
        return m.time_boot_ms if m is not None else None

    # --- output ---------------------------------------------------------------------------
    def status_text(self) -> str:
        t = self.tel
        phase = self.phase
        if phase == "returning" and t.landed_state == mavlink.MAV_LANDED_STATE_LANDING:
            phase = "landing"
        parts = [phase]
        mc = t.mission_current
        if self.items and mc is not None and self.phase == "mission":
            parts.append(f"item {min(mc[0] + 1, len(self.items))}/{len(self.items)}")
            dist = self.distance_to_next()
            if dist is not None:
                parts.append(f"next {dist:5.1f} m")
        alt = t.altitude_rel_m
        parts.append(f"alt {alt:5.2f} m" if alt is not None else "alt -")
        gs = t.ground_speed_m_s
        if gs is not None:
            parts.append(f"{gs:4.1f} m/s")
        bat = t.battery
        if bat is not None:
            parts.append(f"battery {bat[2]}% {bat[0]:.2f} V" if bat[2] is not None
                         else f"battery {bat[0]:.2f} V")
        parts.append(f"mode {t.mode}" + (" armed" if t.armed else ""))
        return "  ".join(parts)

    def distance_to_next(self) -> float | None:
        mc, pos = self.tel.mission_current, self.tel.position
        if mc is None or pos is None or not self.items:
            return None
        seq = min(mc[0], len(self.items) - 1)
        it = self.items[seq]
        if it.frame not in planfile.GLOBAL_FRAMES or INT32_MAX in (it.x, it.y):
            return None
        if it.x == 0 and it.y == 0:
            return None
        return distance_m(pos[0], pos[1], it.x / 1e7, it.y / 1e7)

    def progress(self, force: bool = False) -> None:
        now = self.link.clock()
        mc = self.tel.mission_current
        item = mc[0] if mc is not None and self.phase == "mission" else None
        if item != self._shown_item:          # a new mission item: always worth a line
            self._shown_item = item
            force = force or item is not None
        if self.tty:
            if force or now >= self._next_line:
                self.stream.write("\r" + self.status_text() + "\x1b[K")
                self.stream.flush()
                self._line_shown = True
                self._next_line = now + 0.2
        elif force or now >= self._next_line:
            self.stream.write(self.status_text() + "\n")
            self.stream.flush()
            self._next_line = now + NON_TTY_PROGRESS_S

    def say(self, text: str) -> None:
        if self._line_shown:
            self.stream.write("\r\x1b[K")
            self._line_shown = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.progress(force=True)

    # --- commands -------------------------------------------------------------------------
    def command(self, cmd: int, params=()):
        return run_command(self.link, self.target, cmd, params, on_message=self.on_message)

    def refusal(self, cmd, since: int) -> str:
        why = self.target.last_refusal(since)
        return cmd.describe() + (f" ({why})" if why else "")

    # --- the flight -----------------------------------------------------------------------
    def wait_ready(self) -> None:
        self.set_phase("waiting for position and home")
        self.pump(lambda: self.tel.position is not None and self.tel.home is not None,
                  "waiting for the vehicle's position and home", self.args.wait)

    def arm(self) -> None:
        self.set_phase("arming")
        limit = self.link.clock() + self.args.arm_timeout
        while True:
            since = len(self.target.statustexts)
            cmd = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
            if cmd.accepted:
                break
            reason = self.refusal(cmd, since)
            if self.link.clock() + ARM_RETRY_S > limit:
                raise UserError(f"could not arm within {self.args.arm_timeout:g} s: {reason}")
            self.say(f"arming refused, retrying: {reason}")
            retry_at = self.link.clock() + ARM_RETRY_S
            self.pump(lambda: self.link.clock() >= retry_at, "waiting to arm again")
        self.pump(lambda: self.tel.armed, "waiting for the armed heartbeat", 10.0)
        self.t_armed = (self.link.clock(), self.vehicle_ms())

    def takeoff(self, alt_m: float) -> None:
        self.set_phase("takeoff")
        home_alt = self.tel.home[2]
        since = len(self.target.statustexts)
        cmd = self.command(mavlink.MAV_CMD_NAV_TAKEOFF,
                           (0, 0, 0, math.nan, math.nan, math.nan, home_alt + alt_m))
        if not cmd.accepted:
            raise UserError(f"takeoff refused: {self.refusal(cmd, since)}")
        self.pump(lambda: (self.tel.altitude_rel_m or 0.0) >= alt_m - 0.25
                  and abs(self.tel.climb_m_s or 0.0) < 0.3,
                  f"climbing to {alt_m:g} m")

    def fly_mission(self) -> None:
        n = len(self.items)
        self.set_phase("mission")
        self.tel.reached.clear()
        since = len(self.target.statustexts)
        cmd_id, params = set_mode_command(self.target, "mission")
        cmd = self.command(cmd_id, params)
        if not cmd.accepted:
            first = self.refusal(cmd, since)
            cmd = self.command(mavlink.MAV_CMD_MISSION_START, (0, n - 1))
            if not cmd.accepted:
                raise UserError(f"mission start refused: {first}; "
                                f"{self.refusal(cmd, since)}")
        self.pump(lambda: self.tel.mode == "mission" or self._mission_done(n),
                  "waiting for mission mode", 10.0)
        self.say(f"mission started ({n} items)")
        self.pump(lambda: self._mission_done(n) or self._left_mission(n), "flying the mission",
                  landing_ends=self.ends_by_itself())
        if not self._mission_done(n):
            if self._landed() or self.tel.on_ground:
                raise FlightEnded(f"the vehicle landed during the mission at item "
                                  f"{self._item_text(n)} (mode {self.tel.mode})")
            self.incomplete = f"the vehicle left the mission at item {self._item_text(n)}: " \
                              f"mode {self.tel.mode}"
            self.say(self.incomplete)

    def ends_by_itself(self) -> bool:
        """The mission's last item is RTL or LAND: the mission lands the vehicle itself."""
        return bool(self.items) and self.items[-1].command in LAND_COMMANDS

    def _item_text(self, n: int) -> str:
        mc = self.tel.mission_current
        return f"{min(mc[0] + 1, n)}/{n}" if mc is not None else f"?/{n}"

    def _at_last_item(self, n: int) -> bool:
        mc = self.tel.mission_current
        return (mc is not None and mc[0] >= n - 1) or (n - 2) in self.tel.reached

    def _mission_done(self, n: int) -> bool:
        t = self.tel
        mc = t.mission_current
        if mc is not None and mc[2] == mavlink.MISSION_STATE_COMPLETE:
            return True
        if (n - 1) in t.reached:
            return True
        # a mission ending in RTL/LAND: flying its last item, and down
        return self.ends_by_itself() and self._at_last_item(n) and (
            self._landed() or (self.airborne and bool(t.on_ground)))

    def _left_mission(self, n: int) -> bool:
        if self.ends_by_itself() and self._at_last_item(n) and self.tel.mode in ("return",
                                                                                 "land"):
            return False                        # its own RTL/LAND (PX4 shows it as the mode)
        return self.tel.mode in ("return", "land", "position", "altitude", "manual")

    def _landed(self) -> bool:
        return self.airborne and not self.tel.armed and self.tel.on_ground is not False

    def hover(self, seconds: float) -> None:
        self.set_phase(f"hover {seconds:g} s")
        start_ms = self.vehicle_ms()
        start_wall = self.link.clock()

        def over():
            ms = self.vehicle_ms()
            if ms is not None and start_ms is not None:
                return ms - start_ms >= seconds * 1000
            return self.link.clock() - start_wall >= seconds
        self.pump(over, "hovering")

    def return_and_land(self) -> None:
        down = self._landed() or (self.airborne and bool(self.tel.on_ground))
        own_end = self.ends_by_itself() and self.incomplete is None
        if not down and not own_end and self.tel.mode not in ("return", "land"):
            self.set_phase("return")
            since = len(self.target.statustexts)
            cmd = self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
            if not cmd.accepted:
                cmd_id, params = set_mode_command(self.target, "return")
                cmd = self.command(cmd_id, params)
                if not cmd.accepted:
                    raise UserError(f"return refused: {self.refusal(cmd, since)}")
        self.set_phase("landing" if own_end else "returning")
        self.pump(lambda: not self.tel.armed, "returning and landing", landing_ends=True)
        self.t_landed = (self.link.clock(), self.vehicle_ms())

    def summary(self) -> str:
        t = self.tel
        parts = []
        if self.t_armed and self.t_landed:
            wall = self.t_landed[0] - self.t_armed[0]
            part = f"flight {wall:.1f} s"
            if self.t_armed[1] is not None and self.t_landed[1] is not None:
                part += f" ({(self.t_landed[1] - self.t_armed[1]) / 1000:.1f} s vehicle time)"
            parts.append(part)
        if self.items:
            reached = len(set(t.reached))
            mc = t.mission_current
            done = mc is not None and mc[2] == mavlink.MISSION_STATE_COMPLETE
            parts.append(f"mission {'complete' if done or reached >= len(self.items) else 'ended'}"
                         f", {reached}/{len(self.items)} items reached")
        parts.append(f"{self.path_m:.1f} m flown")
        if self.max_alt_m > -math.inf:
            parts.append(f"max {self.max_alt_m:.2f} m above home")
        pos, home = t.position, t.home
        if pos and home:
            parts.append(f"landed {distance_m(home[0], home[1], pos[0], pos[1]):.2f} m "
                         "from home")
        b0, b1 = self.first_battery, t.battery
        if b0 and b1:
            pct = (f"{b0[2]}% -> {b1[2]}%, " if b0[2] is not None and b1[2] is not None else "")
            parts.append(f"battery {pct}{b0[0]:.2f} -> {b1[0]:.2f} V")
        return "fly: landed and disarmed: " + ", ".join(parts)


class FlightEnded(Exception):
    """The vehicle landed or disarmed before the flight completed (exit status 1)."""


def mission_takeoff_alt(plan) -> float | None:
    """The altitude of the mission's first item if it is a takeoff in a relative frame."""
    if plan is None or not plan.mission:
        return None
    first = plan.mission[0]
    if first.command == mavlink.MAV_CMD_NAV_TAKEOFF and first.frame in (3, 6) \
            and math.isfinite(first.z):
        return float(first.z)
    return None


def _cmd_fly(args) -> int:
    from .mission import upload_plan
    plan = None
    if args.mission:
        try:
            plan = planfile.read_plan_file(args.mission)
        except MissionFileError as exc:
            raise UserError(str(exc)) from None
        if not plan.mission:
            raise UserError(f"{args.mission}: the mission has no items")
    if args.takeoff is None:
        args.takeoff = mission_takeoff_alt(plan) or DEFAULT_TAKEOFF_M
    if not 0.5 <= args.takeoff <= 100:
        raise UserError(f"--takeoff {args.takeoff:g}: expected 0.5 .. 100 m")
    link, target = connect(args, tlog=args.tlog)
    with link:
        link.heartbeat_now()          # the vehicle hears a GCS before any command
        flight = Flight(link, target, args, plan.mission if plan else ())
        if target.armed:
            raise UserError("the vehicle is already armed; land and disarm it first")
        try:
            flight.wait_ready()
            if plan is not None:
                flight.set_phase("uploading")
                for line in upload_plan(link, target, plan):
                    flight.say(line)
            flight.arm()
            flight.takeoff(args.takeoff)
            if plan is not None:
                flight.fly_mission()
            else:
                flight.hover(args.hover)
            flight.return_and_land()
        except FlightEnded as exc:
            flight.say(f"fly: flight not completed: {exc}")
            return 1
        except KeyboardInterrupt:
            if flight.tel.armed:
                flight.say("interrupted: commanding Return")
                flight.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
            return 130
        flight.say(flight.summary())
        if flight.incomplete:
            flight.say(f"fly: flight not completed: {flight.incomplete}")
            return 1
    return 0


def register(sub) -> None:
    p = sub.add_parser("fly", help="arm, take off, fly a mission (or hover), return and land",
                       description="Fly one vehicle from the command line: wait for it, upload "
                                   "MISSION if given (.plan or QGC WPL 110), arm, take off to "
                                   "ALT, fly the mission or hover, return to launch and land. "
                                   "Ctrl-C while flying commands Return.")
    p.add_argument("mission", nargs="?", metavar="MISSION", help="mission file to fly")
    p.add_argument("--takeoff", type=float, default=None, metavar="ALT",
                   help="takeoff altitude above home, m (default: the mission's takeoff item, "
                        f"else {DEFAULT_TAKEOFF_M:g})")
    p.add_argument("--hover", type=float, default=5.0, metavar="S",
                   help="without a mission: hover S seconds of vehicle time (default 5)")
    p.add_argument("--arm-timeout", type=float, default=60.0, metavar="S",
                   help="keep trying to arm this long while pre-arm checks fail (default 60)")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="give up if the whole flight takes longer (wall seconds, default 900)")
    p.add_argument("--tlog", metavar="FILE", help="record what the vehicle sends to FILE")
    add_connection_arguments(p)
    p.set_defaults(func=_cmd_fly)
