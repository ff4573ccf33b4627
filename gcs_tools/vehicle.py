"""What every ground tool needs: find the vehicle, command it, read its modes.

- :func:`add_connection_arguments` / :func:`connect`: ``--connect``, ``--sysid``,
  ``--wait``, and a :class:`Target` (the vehicle's system and autopilot
  component) found from its HEARTBEAT;
- :class:`Command`: the command protocol's client (COMMAND_LONG, resent with an
  incremented ``confirmation`` until a COMMAND_ACK, IN_PROGRESS keeps waiting),
  a state machine like the mission transfers, run by :func:`run_command`;
- the vehicle's STATUSTEXTs are kept so a refusal can be explained
  ("Arming denied: estimator not converged").
"""

from __future__ import annotations

import argparse
import logging
from collections import deque
from dataclasses import dataclass, field

from . import px4
from .errors import UserError
from .link import DEFAULT_CONNECT, Link, LinkError, is_vehicle_heartbeat, mavlink
from .statustext import StatusTextJoiner

log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 5
IN_PROGRESS_TIMEOUT_S = 10.0


def add_connection_arguments(p: argparse.ArgumentParser, wait_default: float = 30.0) -> None:
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL",
                   help=f"MAVLink connection (default {DEFAULT_CONNECT}; e.g. "
                        "udpin:127.0.0.1:14541 for the API port of instance 1, "
                        "udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyACM0)")
    p.add_argument("--sysid", type=int, default=None, metavar="ID",
                   help="the vehicle's system id (default: the first vehicle heard)")
    p.add_argument("--wait", type=float, default=wait_default, metavar="S",
                   help=f"seconds to wait for the vehicle's heartbeat (default {wait_default:g})")


@dataclass
class Target:
    system: int
    component: int
    heartbeat: object
    statustexts: deque = field(default_factory=lambda: deque(maxlen=50))   # whole texts
    _joiner: StatusTextJoiner = field(default_factory=StatusTextJoiner, repr=False)
    texts_seen: int = 0             # whole texts ever kept (an index that never wraps)

    @property
    def is_px4(self) -> bool:
        return self.heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4

    def note(self, m) -> None:
        """Keep what the tools need from any message of this vehicle."""
        if m.get_srcSystem() != self.system:
            return
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == self.component:
            self.heartbeat = m
        elif kind == "STATUSTEXT":
            for severity, text in self._joiner.feed(m):
                self.statustexts.append((severity, text))
                self.texts_seen += 1

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        hb = self.heartbeat
        if not hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "unknown"
        if self.is_px4:
            return px4.mode_name(hb.custom_mode)
        return f"custom {hb.custom_mode}"

    def last_refusal(self, since: int = 0) -> str:
        """The newest warning-or-worse STATUSTEXT after the first ``since`` kept, or ''."""
        texts = list(self.statustexts)[since:]
        for severity, text in reversed(texts):
            if severity <= mavlink.MAV_SEVERITY_WARNING:
                return text
        return texts[-1][1] if texts else ""


def connect(args, *, tlog=None, heartbeat: bool = True) -> tuple[Link, Target]:
    """Open ``--connect`` and wait for the vehicle; UserError with the reason otherwise."""
    try:
        link = Link(args.connect, tlog=tlog, heartbeat=heartbeat)
    except LinkError as exc:
        raise UserError(str(exc)) from None
    hb = link.wait_vehicle(args.sysid, args.wait)
    if hb is None:
        link.close()
        who = f"vehicle with system id {args.sysid}" if args.sysid else "vehicle"
        raise UserError(f"no {who} heard on {args.connect} within {args.wait:g} s "
                        "(is `quadsitl up` running? is --connect right?)")
    target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
    log.debug("vehicle: system %d component %d autopilot %d type %d", target.system,
              target.component, hb.autopilot, hb.type)
    return link, target


def vehicle_heartbeat(m, target: Target) -> bool:
    return (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == target.system
            and m.get_srcComponent() == target.component and is_vehicle_heartbeat(m))


# --- the command protocol ------------------------------------------------------------------
class Command:
    """One COMMAND_LONG until its COMMAND_ACK (a state machine on an injected time)."""

    def __init__(self, target_system: int, target_component: int, command: int,
                 params=(0, 0, 0, 0, 0, 0, 0)):
        p = list(params) + [0.0] * (7 - len(params))
        self.ts, self.tc, self.command, self.params = target_system, target_component, command, p
        self.confirmation = 0
        self.result: int | None = None       # MAV_RESULT
        self.done = False
        self.timed_out = False
        self.deadline = float("inf")

    def _msg(self):
        return mavlink.MAVLink_command_long_message(self.ts, self.tc, self.command,
                                                    self.confirmation, *self.params)

    def start(self, now: float) -> list:
        self.deadline = now + COMMAND_TIMEOUT_S
        return [self._msg()]

    def on_message(self, m, now: float) -> list:
        if self.done or m.get_type() != "COMMAND_ACK" or m.command != self.command:
            return []
        if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self.deadline = now + IN_PROGRESS_TIMEOUT_S
            return []
        self.result = m.result
        self.done = True
        return []

    def on_tick(self, now: float) -> list:
        if self.done or now < self.deadline:
            return []
        if self.confirmation >= COMMAND_RETRIES:
            self.done = self.timed_out = True
            return []
        self.confirmation += 1
        self.deadline = now + COMMAND_TIMEOUT_S
        return [self._msg()]

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        name = mavlink.enums["MAV_CMD"].get(self.command)
        name = name.name if name else str(self.command)
        if self.timed_out:
            return f"{name}: no COMMAND_ACK after {COMMAND_RETRIES} retries"
        res = mavlink.enums["MAV_RESULT"].get(self.result)
        return f"{name}: {res.name if res else self.result}"


def run_command(link: Link, target: Target, command: int, params=(), on_message=None) -> Command:
    """Send a command and wait for its ACK; every message seen goes to ``on_message``."""
    cmd = Command(target.system, target.component, command, params)
    for out in cmd.start(link.clock()):
        link.send(out, target.system)
    while not cmd.done:
        for m in link.recv(min(max(cmd.deadline - link.clock(), 0.0), 0.2)):
            target.note(m)
            if on_message is not None:
                on_message(m)
            if m.get_srcSystem() == target.system:
                cmd.on_message(m, link.clock())
        for out in cmd.on_tick(link.clock()):
            link.send(out, target.system)
    return cmd


def set_mode_command(target: Target, name: str) -> tuple[int, tuple]:
    """(MAV_CMD_DO_SET_MODE, params) for a PX4 mode name."""
    main, sub = px4.MODES[name]
    return mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
