"""``quadsitl monitor``: one screen of live telemetry, redrawn in place.

Listens only (plus the 1 Hz GCS heartbeat every ground station sends): mode,
armed and landed state, position (global, NED from home), attitude, speeds,
battery, rotor speeds and motor outputs, estimator health, mission progress,
the last messages of the vehicle, and link quality (messages per second and
loss from MAVLink sequence numbers, the vehicle's own SYS_STATUS drop rate,
time since the last heartbeat).  ``--once`` prints one snapshot, without
terminal control codes, after ``--settle`` seconds of listening.
"""

from __future__ import annotations

import logging
import math
import sys

from .link import mavlink
from .telemetry import LANDED_NAMES, Telemetry
from .vehicle import add_connection_arguments, connect

log = logging.getLogger(__name__)

REFRESH_S = 0.25
STALE_S = 3.0


def _f(value, fmt: str, none: str = "-") -> str:
    return none if value is None else format(value, fmt)


def render(tel: Telemetry, link_stats, now: float, vehicle_name: str = "") -> list[str]:
    """The monitor screen as lines (pure: the same inputs give the same lines)."""
    hb = tel.heartbeat
    lines = []
    hb_age = tel.age("HEARTBEAT", now)
    title = f"quadsitl monitor - system {tel.system}"
    if vehicle_name:
        title += f" ({vehicle_name})"
    lines.append(title)
    if hb is None:
        lines.append("  waiting for the vehicle's heartbeat ...")
        return lines
    state = mavlink.enums["MAV_STATE"].get(hb.system_status)
    landed = LANDED_NAMES.get(tel.landed_state, "-") if tel.landed_state is not None else "-"
    lines.append(f"mode      {tel.mode:<10} {'ARMED' if tel.armed else 'disarmed':<9} "
                 f"{landed:<11} state {state.name[10:].lower() if state else hb.system_status}")

    pos, home, ned = tel.position, tel.home, tel.ned
    if pos:
        lines.append(f"position  lat {pos[0]:.7f}  lon {pos[1]:.7f}  alt {pos[2]:7.2f} m AMSL  "
                     f"{pos[3]:6.2f} m above home")
    else:
        lines.append("position  -")
    if ned:
        lines.append(f"NED       north {ned[0]:7.2f}  east {ned[1]:7.2f}  down {ned[2]:7.2f} m"
                     + (f"   home {home[0]:.7f} {home[1]:.7f} {home[2]:.1f} m" if home else ""))
    att = tel.attitude_deg
    a = tel.last.get("ATTITUDE")
    if att:
        lines.append(f"attitude  roll {att[0]:7.2f}  pitch {att[1]:7.2f}  yaw {att[2]:7.2f} deg   "
                     f"rates {math.degrees(a.rollspeed):6.1f} {math.degrees(a.pitchspeed):6.1f} "
                     f"{math.degrees(a.yawspeed):6.1f} deg/s")
    else:
        lines.append("attitude  -")
    hud = tel.last.get("VFR_HUD")
    vel = (f"  v_ned {ned[3]:6.2f} {ned[4]:6.2f} {ned[5]:6.2f} m/s" if ned else "")
    lines.append(f"speed     ground {_f(tel.ground_speed_m_s, '5.2f')} m/s  climb "
                 f"{_f(tel.climb_m_s, '5.2f')} m/s" + vel
                 + (f"  heading {hud.heading} deg  throttle {hud.throttle}%" if hud else ""))
    bat = tel.battery
    if bat:
        volts, amps, rem = bat
        power = f"  {volts * amps:6.1f} W" if amps is not None else ""
        lines.append(f"battery   {volts:6.2f} V  {_f(amps, '6.2f')} A{power}  "
                     f"{_f(rem, 'd')}% remaining")
    else:
        lines.append("battery   -")
    rotors = tel.rotor_speeds_rad_s
    outs = tel.motor_outputs
    lines.append("rotors    " + ("  ".join(f"{w:7.1f}" for w in rotors) + " rad/s"
                                 if rotors else "-")
                 + ("   outputs " + " ".join(f"{v:.3g}" for v in outs[0]) + (f" {outs[1]}"
                                                                             if outs[1] else "")
                    if outs else ""))
    status, details = tel.estimator_health()
    lines.append(f"estimator {status}" + (": " + "; ".join(details) if details else ""))
    mc = tel.mission_current
    if mc:
        seq, total, mstate = mc
        name = mavlink.enums["MISSION_STATE"].get(mstate)
        count = f"item {seq + 1}/{total}" if 0 < total < 65535 else f"item {seq}"
        lines.append(f"mission   {count}  "
                     f"{name.name[14:].lower().replace('_', ' ') if name and mstate else ''}"
                     + (f"  last reached {tel.reached[-1]}" if tel.reached else ""))
    # link quality
    stat = link_stats.get((tel.system, tel.component))
    if stat is not None:
        rate, loss = stat.rate_and_loss(now)
        sys_status = tel.last.get("SYS_STATUS")
        drop = (f"  vehicle sees {sys_status.drop_rate_comm / 100:.1f}% drop"
                if sys_status is not None else "")
        lines.append(f"link      {rate:6.1f} msg/s  {100 * loss:4.1f}% lost  "
                     f"heartbeat {hb_age:4.1f} s ago{drop}"
                     + ("  STALE" if hb_age is not None and hb_age > STALE_S else ""))
    texts = tel.statustext[-3:]
    for t, sev, text in texts:
        sev_name = mavlink.enums["MAV_SEVERITY"].get(sev)
        lines.append(f"message   [{sev_name.name[13:].lower() if sev_name else sev}] {text}")
    return lines


def _cmd_monitor(args) -> int:
    link, target = connect(args, tlog=args.tlog)
    tel = Telemetry(target.system, target.component)
    tel.update(target.heartbeat, link.clock())
    out = sys.stdout
    try:
        if args.once:
            end = link.clock() + args.settle
            while link.clock() < end:
                for m in link.recv(min(0.1, max(end - link.clock(), 0))):
                    tel.update(m, link.clock())
            out.write("\n".join(render(tel, link.stats, link.clock())) + "\n")
            return 0
        tty = out.isatty()
        if tty:
            out.write("\x1b[?25l\x1b[2J")               # hide the cursor, clear the screen
        next_draw = 0.0
        while True:
            for m in link.recv(0.05):
                tel.update(m, link.clock())
            now = link.clock()
            if now < next_draw:
                continue
            next_draw = now + REFRESH_S
            lines = render(tel, link.stats, now)
            if tty:
                out.write("\x1b[H" + "".join(line + "\x1b[K\n" for line in lines) + "\x1b[J")
            else:
                out.write("\n".join(lines) + "\n\n")
                next_draw = now + 2.0
            out.flush()
    except KeyboardInterrupt:
        return 0
    finally:
        if not args.once and out.isatty():
            out.write("\x1b[?25h\n")
        link.close()


def register(sub) -> None:
    p = sub.add_parser("monitor", help="live one-screen telemetry view",
                       description="Mode, armed and landed state, position, attitude, speeds, "
                                   "battery, rotor speeds, estimator health, mission progress "
                                   "and link quality of one vehicle, redrawn in place four "
                                   "times a second. Ctrl-C quits.")
    add_connection_arguments(p)
    p.add_argument("--once", action="store_true",
                   help="print one snapshot (plain text) and exit")
    p.add_argument("--settle", type=float, default=2.0, metavar="S",
                   help="with --once: listen S seconds before printing (default 2)")
    p.add_argument("--tlog", metavar="FILE", help="also record what is received to FILE")
    p.set_defaults(func=_cmd_monitor)
