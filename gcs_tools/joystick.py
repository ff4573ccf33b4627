"""``quadsitl joystick``: the keyboard as a gamepad — MANUAL_CONTROL at 25 Hz.

For flying the operator modes (Position, Altitude) without a gamepad.  Sticks
follow MAVLink's MANUAL_CONTROL (and PX4's) conventions: x pitch (+ forward),
y roll (+ right), r yaw (+ right) in [-1000, 1000]; z throttle 0..1000 with
500 the centre (hold height; above climbs, below descends).

Keys (shown again on screen)::

    w / s      pitch forward / back      (W / S: full stick)
    a / d      roll left / right         (A / D: full stick)
    q / e      yaw left / right          (Q / E: full stick)
    r / f      throttle up / down 10 %   (arrow up / down too); it stays where put
    space      all sticks to centre, throttle to 50 % (hold)
    p          Position mode             o   Altitude mode
    h          Hold                      t   Takeoff
    l          Land                      b   Return (back home)
    z          arm                       x   disarm
    Esc, Ctrl-C, Ctrl-D   quit (sticks centred first)

A terminal has no key-up events: a pitch, roll or yaw key deflects its stick
while the key's auto-repeat keeps coming and the stick springs back to centre
:data:`RELEASE_S` after the last repeat (longer than the usual auto-repeat
delay).  :class:`Sticks` (keys to axes) and :class:`Pacer` (the 25 Hz rate)
are pure, on an injected clock; :func:`run` drives them with any key source.
"""

from __future__ import annotations

import logging
import os
import select
import sys
from dataclasses import dataclass

from .errors import UserError
from .link import mavlink
from .telemetry import Telemetry
from .vehicle import Command, add_connection_arguments, connect, set_mode_command

log = logging.getLogger(__name__)

RATE_HZ = 25.0
RELEASE_S = 0.6                 # auto-repeat delay is typically 0.25..0.5 s
DEFLECTION = 0.5                # lower-case keys: half stick
THROTTLE_STEP = 0.1

AXIS_KEYS = {  # key -> (axis, sign, full)
    "w": ("pitch", +1, False), "s": ("pitch", -1, False),
    "W": ("pitch", +1, True), "S": ("pitch", -1, True),
    "d": ("roll", +1, False), "a": ("roll", -1, False),
    "D": ("roll", +1, True), "A": ("roll", -1, True),
    "e": ("yaw", +1, False), "q": ("yaw", -1, False),
    "E": ("yaw", +1, True), "Q": ("yaw", -1, True),
}
THROTTLE_KEYS = {"r": +1, "f": -1, "UP": +1, "DOWN": -1}
ACTION_KEYS = {
    "p": ("mode", "position"), "o": ("mode", "altitude"), "h": ("mode", "hold"),
    "t": ("takeoff", None), "l": ("land", None), "b": ("return", None),
    "z": ("arm", True), "x": ("arm", False),
    "ESC": ("quit", None), "\x03": ("quit", None), "\x04": ("quit", None),
}
KEY_TABLE = """keys:
  w / s      pitch forward / back      (W / S: full stick)
  a / d      roll left / right         (A / D: full stick)
  q / e      yaw left / right          (Q / E: full stick)
  r / f      throttle up / down 10 %   (arrow up / down too); it stays where put
  space      all sticks to centre, throttle to 50 % (hold height)
  p          Position mode             o   Altitude mode
  h          Hold                      t   Takeoff
  l          Land                      b   Return (back home)
  z          arm                       x   disarm
  Esc, Ctrl-C, Ctrl-D   quit (sticks centred first)

Pitch, roll and yaw keys spring back to centre 0.6 s after the key's
auto-repeat stops (a terminal has no key-up events)."""
HELP = ("w/s pitch  a/d roll  q/e yaw (caps: full)  r/f or arrows throttle  space centre  "
        "p position  o altitude  h hold  t takeoff  l land  b return  z arm  x disarm  "
        "Esc quit")


@dataclass
class _Axis:
    value: float = 0.0
    until: float = 0.0


class Sticks:
    """Key presses to stick positions; time is passed in (seconds, any origin)."""

    def __init__(self, deflection: float = DEFLECTION, release_s: float = RELEASE_S):
        self.deflection = deflection
        self.release_s = release_s
        self.axes = {name: _Axis() for name in ("pitch", "roll", "yaw")}
        self.throttle = 0.5

    def press(self, key: str, now: float):
        """Apply a key; returns an action (``("mode", "position")``, ...) or None."""
        if key in AXIS_KEYS:
            name, sign, full = AXIS_KEYS[key]
            ax = self.axes[name]
            ax.value = sign * (1.0 if full else self.deflection)
            ax.until = now + self.release_s
            return None
        if key in THROTTLE_KEYS:
            self.throttle = min(max(round(self.throttle + THROTTLE_KEYS[key] * THROTTLE_STEP,
                                          3), 0.0), 1.0)
            return None
        if key == " ":
            self.centre()
            return None
        return ACTION_KEYS.get(key)

    def centre(self) -> None:
        for ax in self.axes.values():
            ax.value = 0.0
        self.throttle = 0.5

    def position(self, now: float) -> dict:
        """Stick positions now: pitch, roll, yaw in [-1, 1], throttle in [0, 1]."""
        out = {name: (ax.value if now < ax.until else 0.0) for name, ax in self.axes.items()}
        out["throttle"] = self.throttle
        return out

    def manual_control(self, now: float) -> tuple[int, int, int, int]:
        """(x, y, z, r) of MANUAL_CONTROL."""
        p = self.position(now)
        return (int(round(p["pitch"] * 1000)), int(round(p["roll"] * 1000)),
                int(round(p["throttle"] * 1000)), int(round(p["yaw"] * 1000)))


class Pacer:
    """Due times at a fixed rate, without drift, without bursts after a stall."""

    def __init__(self, rate_hz: float = RATE_HZ):
        self.period = 1.0 / rate_hz
        self.next = None

    def due(self, now: float) -> bool:
        if self.next is None:
            self.next = now
        if now + 1e-9 < self.next:
            return False
        self.next += self.period
        if self.next < now:                  # fell behind (stalled): restart from now
            self.next = now + self.period
        return True

    def wait(self, now: float) -> float:
        return 0.0 if self.next is None else max(self.next - now, 0.0)


# --- keys from a terminal ---------------------------------------------------------------------
_ESCAPES = {"\x1b[A": "UP", "\x1b[B": "DOWN", "\x1b[C": "RIGHT", "\x1b[D": "LEFT"}


def decode_keys(data: str) -> list[str]:
    """Keys in a chunk of terminal input (arrow escape sequences recognised)."""
    keys, k = [], 0
    while k < len(data):
        ch = data[k]
        if ch == "\x1b":
            seq = data[k:k + 3]
            if seq in _ESCAPES:
                keys.append(_ESCAPES[seq])
                k += 3
                continue
            keys.append("ESC")
            k += 1
            continue
        keys.append(ch)
        k += 1
    return keys


class TerminalKeys:
    """Raw-mode keyboard of the controlling terminal (restored on exit)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdin
        self.fd = self.stream.fileno()
        self.saved = None

    def __enter__(self):
        import termios
        import tty
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)             # keys at once, no echo
        attrs = termios.tcgetattr(self.fd)
        attrs[3] &= ~termios.ISIG          # Ctrl-C arrives as a key: centre the sticks, quit
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        return self

    def __exit__(self, *exc):
        import termios
        if self.saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)

    def read(self, timeout: float) -> list[str]:
        r, _, _ = select.select([self.fd], [], [], max(timeout, 0.0))
        if not r:
            return []
        data = os.read(self.fd, 64).decode(errors="ignore")
        if not data:
            return ["\x04"]
        return decode_keys(data)


# --- the loop ---------------------------------------------------------------------------------
def action_command(target, kind: str, arg):
    """(MAV_CMD, params) for a mode/arm key, or None."""
    nan = float("nan")
    if kind == "mode":
        return set_mode_command(target, arg)
    if kind == "arm":
        return mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1 if arg else 0,)
    if kind == "takeoff":
        return mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, nan)
    if kind == "land":
        return mavlink.MAV_CMD_NAV_LAND, ()
    if kind == "return":
        return mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()
    return None


def run(link, target, keys, *, clock=None, duration: float | None = None, show=None) -> int:
    """MANUAL_CONTROL at 25 Hz from ``keys.read(timeout)`` until quit (or ``duration``).

    Mode and arm keys send their command without stopping the sticks (the vehicle times
    out sticks that stop: COM_RC_LOSS_T); the COMMAND_ACK is awaited in the same loop.
    Returns the number of MANUAL_CONTROL messages sent.
    """
    clock = clock or link.clock
    sticks = Sticks()
    pacer = Pacer()
    sent = 0
    start = clock()
    pending = None                  # (label, Command, statustexts seen before)
    status = ""
    tel = Telemetry(target.system, target.component)
    while duration is None or clock() - start < duration:
        for key in keys.read(min(pacer.wait(clock()), 0.04)):
            action = sticks.press(key, clock())
            if action is None:
                continue
            kind, arg = action
            if kind == "quit":
                _send(link, target, Sticks().manual_control(0.0))
                return sent + 1
            cmd = action_command(target, kind, arg)
            if cmd is not None:
                c = Command(target.system, target.component, *cmd)
                for out in c.start(clock()):
                    link.send(out, target.system)
                label = f"{kind} {arg}" if isinstance(arg, str) else kind
                pending = (label, c, len(target.statustexts))
                status = f"{label}: sent"
        for m in link.recv(0.0):
            target.note(m)
            tel.update(m, clock())
            if pending is not None and m.get_srcSystem() == target.system:
                pending[1].on_message(m, clock())
        if pending is not None:
            label, c, since = pending
            for out in c.on_tick(clock()):
                link.send(out, target.system)
            if c.done:
                why = "" if c.accepted else target.last_refusal(since)
                result = c.describe().split(": ", 1)[-1].replace("MAV_RESULT_", "").lower()
                status = f"{label}: {result}" + (f" ({why})" if why else "")
                pending = None
        now = clock()
        if pacer.due(now):
            _send(link, target, sticks.manual_control(now))
            sent += 1
            if show is not None:
                show(sticks.position(now), target, status, tel)
    return sent


def _send(link, target, axes) -> None:
    x, y, z, r = axes
    link.send(mavlink.MAVLink_manual_control_message(target.system, x, y, z, r, 0),
              target.system)


def _screen(stream):
    def show(pos, target, status, tel):
        alt = tel.altitude_rel_m
        stream.write("\r\x1b[K" + f"{target.mode:<9} {'ARMED' if target.armed else 'disarmed':<9}"
                     + (f" alt {alt:5.1f} m" if alt is not None else "")
                     + f"  pitch {pos['pitch']:+.1f} roll {pos['roll']:+.1f} yaw "
                       f"{pos['yaw']:+.1f} throttle {pos['throttle']:.0%}  {status}")
        stream.flush()
    return show


def _cmd_joystick(args) -> int:
    if not sys.stdin.isatty():
        raise UserError("joystick needs a terminal (stdin is not a TTY)")
    link, target = connect(args)
    with link:
        print(f"joystick: vehicle {target.system}, MANUAL_CONTROL at {RATE_HZ:g} Hz")
        print(HELP)
        with TerminalKeys() as keys:
            run(link, target, keys, show=_screen(sys.stdout))
        print()
    return 0


def register(sub) -> None:
    import argparse
    p = sub.add_parser("joystick", help="fly the operator modes from the keyboard",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Keyboard to MANUAL_CONTROL at 25 Hz, for the operator "
                                   "modes (Position,\nAltitude) without a gamepad.",
                       epilog=KEY_TABLE)
    add_connection_arguments(p)
    p.set_defaults(func=_cmd_joystick)
