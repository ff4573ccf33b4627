"""The command protocol: COMMAND_LONG and COMMAND_INT in, one COMMAND_ACK out for each.

https://mavlink.io/en/services/command.html.  A state machine on an injected
clock (wall seconds):

- every command addressed to us is answered with COMMAND_ACK: ACCEPTED,
  DENIED (invalid parameters: NaN, out of range, not an integer where one is
  needed), UNSUPPORTED (a command we do not implement), FAILED,
  TEMPORARILY_REJECTED, or IN_PROGRESS for a long one;
- a retransmission (COMMAND_LONG with a raised ``confirmation`` and the same
  parameters within :data:`RETRY_WINDOW_S`; COMMAND_INT, which has no
  confirmation field, identical within :data:`INT_RETRY_WINDOW_S`) is not
  executed again: the ACK already given is sent again (for a long command
  still running, IN_PROGRESS with its current progress);
- a long command (a handler that returns a :class:`Pending`) is acknowledged
  with IN_PROGRESS and its progress every :data:`PROGRESS_PERIOD_S` until it
  finishes, then with its final result; one that finishes within the first
  period gets only the final ACK; a ``single_ack`` one (MAV_CMD_INJECT_FAILURE,
  carried out by the plant) only ever gets the final ACK.

Reserved parameters: a parameter the MAVLink definition of the command marks
"Empty" or "Reserved" must be 0 or NaN (for COMMAND_INT's integer x and y: 0
or INT32_MAX, "not given"); anything else is DENIED before the command runs,
with a STATUSTEXT naming the parameter.  QGroundControl sends 0 and MAVSDK NaN
there, so their commands pass; a value there is a sender's mistake (a command
meant for a newer definition, or a shifted parameter list), and guessing what
it meant is worse than saying no.

Handlers take a :class:`Command` (COMMAND_LONG and COMMAND_INT normalised)
and return an :class:`~autopilot.vehicle_api.Outcome`, an ``(Outcome,
followup)`` pair (``followup()`` runs after the ACK is sent: REQUEST_MESSAGE
must ACK before it emits), or a :class:`Pending`.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import Outcome, Result

log = logging.getLogger(__name__)

RETRY_WINDOW_S = 5.0
INT_RETRY_WINDOW_S = 1.5
PROGRESS_PERIOD_S = 0.5
MAX_RECORDS = 256

MAV_RESULT = {
    Result.ACCEPTED: mavlink.MAV_RESULT_ACCEPTED,
    Result.DENIED: mavlink.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: mavlink.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: mavlink.MAV_RESULT_FAILED,
    Result.TEMPORARILY_REJECTED: mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.IN_PROGRESS: mavlink.MAV_RESULT_IN_PROGRESS,
}
RESULT_FROM_MAV = {v: k for k, v in MAV_RESULT.items()}


def _reserved(command: int) -> tuple:
    """The 1-based parameters the MAVLink definition of ``command`` marks Empty or
    Reserved (pymavlink's enum metadata of the dialect in use)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    if entry is None:
        return ()
    return tuple(i for i, text in sorted(entry.param.items())
                 if text.strip().lower().startswith(("empty", "reserved")))


RESERVED: dict[int, tuple] = {}
INT32_MAX = 2 ** 31 - 1


def reserved_violation(cmd: "Command") -> str | None:
    """Why a reserved parameter of ``cmd`` is not 0 or NaN, or None."""
    idx = RESERVED.get(cmd.command)
    if idx is None:
        idx = RESERVED[cmd.command] = _reserved(cmd.command)
    for i in idx:
        v = float(cmd.params[i - 1])
        if cmd.is_int and i in (5, 6):
            if v not in (0.0, float(INT32_MAX)):
                return f"{'xy'[i - 5]} = {v:.0f} is reserved (0)"
        elif v != 0.0 and not math.isnan(v):
            return f"param{i} = {v!r} is reserved (0 or NaN)"
    return None


def _params_key(params) -> bytes:
    # NaN != NaN, so compare the parameters' bytes (a retransmission repeats them exactly).
    return struct.pack("<7d", *params)


class BadParam(Exception):
    """A command parameter that is NaN, out of range or of the wrong kind: DENIED."""


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG or COMMAND_INT, normalised.  ``params[4:6]`` of a COMMAND_INT
    are its integer x and y (degE7 for global frames)."""
    command: int
    params: tuple
    src: object
    is_int: bool = False
    frame: int | None = None
    confirmation: int = 0

    @classmethod
    def from_msg(cls, msg, src) -> "Command":
        if msg.get_type() == "COMMAND_INT":
            return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     float(msg.x), float(msg.y), msg.z), src, True, msg.frame, 0)
        return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                 msg.param6, msg.param7), src, False, None, msg.confirmation)

    def p(self, i: int) -> float:
        """Parameter i (1-based) as given (may be NaN)."""
        return float(self.params[i - 1])

    def finite(self, i: int, lo: float = -math.inf, hi: float = math.inf) -> float:
        v = self.p(i)
        if not math.isfinite(v) or not (lo <= v <= hi):
            raise BadParam(f"param{i} = {v!r} outside [{lo:g}, {hi:g}]")
        return v

    def optional(self, i: int, lo: float = -math.inf, hi: float = math.inf) -> float | None:
        """A parameter where NaN means 'not given'; infinities and out-of-range are bad."""
        v = self.p(i)
        if math.isnan(v):
            return None
        return self.finite(i, lo, hi)

    def integer(self, i: int, lo: int, hi: int) -> int:
        v = self.finite(i, lo, hi)
        if v != int(v):
            raise BadParam(f"param{i} = {v!r} is not an integer")
        return int(v)

    def position(self):
        """(lat_deg, lon_deg, alt_m) of params 5-7, None for each not given.

        COMMAND_INT: x, y in degE7 for the global frames (0 or INT32_MAX: not given);
        COMMAND_LONG: degrees, NaN: not given."""
        if self.is_int:
            lat = None if self.params[4] in (0.0, 2147483647.0) else self.params[4] * 1e-7
            lon = None if self.params[5] in (0.0, 2147483647.0) else self.params[5] * 1e-7
        else:
            lat, lon = self.optional(5, -90.0, 90.0), self.optional(6, -180.0, 180.0)
        if lat is not None and not -90.0 <= lat <= 90.0:
            raise BadParam(f"latitude {lat!r} outside [-90, 90]")
        if lon is not None and not -180.0 <= lon <= 180.0:
            raise BadParam(f"longitude {lon!r} outside [-180, 180]")
        return lat, lon, self.optional(7, -1000.0, 100000.0)


class Pending:
    """A long-running command.  ``poll(now_s)`` returns an Outcome when finished,
    else the progress in percent (0-100, or 255 when unknown)."""

    timeout_s: float = 30.0
    # True: one ACK only, the final one (no IN_PROGRESS): a command that finishes in well
    # under its timeout (PlantCommand), for clients that take the first ACK as the answer
    single_ack: bool = False

    def poll(self, now_s: float):          # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class _Record:
    t_s: float
    params: tuple
    frame: int | None
    result: int
    progress: int = 0
    pending: Pending | None = None
    started_s: float = 0.0
    reported_s: float = 0.0


Handler = Callable[[Command], object]


class CommandService:
    def __init__(self, clock, out, mav):
        self.clock = clock
        self.out = out
        self.mav = mav
        self.handlers: dict[int, Handler] = {}
        self._records: dict[tuple, _Record] = {}
        self._pending: list[tuple] = []          # (key, src, record)
        self.executed = 0
        self.retransmissions = 0
        self.denied = 0
        self.unsupported = 0
        self.errors = 0

    def register(self, command: int, handler: Handler) -> None:
        self.handlers[command] = handler

    def _ack(self, src, command: int, result: int, progress: int = 0) -> None:
        self.out.reply(src, self.mav.command_ack_encode(command, result, progress, 0,
                                                        src.sysid, src.compid))

    def handle(self, msg, src) -> None:
        cmd = Command.from_msg(msg, src)
        now = self.clock()
        key = (src.sysid, src.compid, cmd.command)
        rec = self._records.get(key)
        same = _params_key(cmd.params)
        if rec is not None and rec.params == same and rec.frame == cmd.frame and (
                (not cmd.is_int and cmd.confirmation > 0 and now - rec.t_s < RETRY_WINDOW_S)
                or (cmd.is_int and now - rec.t_s < INT_RETRY_WINDOW_S)):
            self.retransmissions += 1
            rec.t_s = now
            if rec.pending is not None:
                if not rec.pending.single_ack:
                    self._ack(src, cmd.command, mavlink.MAV_RESULT_IN_PROGRESS, rec.progress)
            else:
                self._ack(src, cmd.command, rec.result)
            return
        result, followup, pending = self._execute(cmd)
        rec = _Record(now, same, cmd.frame, result, started_s=now, reported_s=now)
        if pending is not None:
            # A new (not retransmitted) command replaces a still-running one of the same id.
            self._pending = [p for p in self._pending if p[0] != key]
            rec.pending = pending
            first = self._poll_one(pending, now)
            if isinstance(first, Outcome):
                rec.pending = None
                rec.result = MAV_RESULT[first.result]
            else:
                rec.progress = first
                rec.result = mavlink.MAV_RESULT_IN_PROGRESS
                self._pending.append((key, src, rec))
        self._remember(key, rec)
        if rec.pending is None or not rec.pending.single_ack:
            self._ack(src, cmd.command, rec.result, rec.progress if rec.pending else 0)
        if followup is not None:
            try:
                followup()
            except Exception:                      # noqa: BLE001 - never die on a peer's input
                self.errors += 1
                log.exception("follow-up of command %d failed", cmd.command)

    def _execute(self, cmd: Command):
        handler = self.handlers.get(cmd.command)
        if handler is None:
            self.unsupported += 1
            return mavlink.MAV_RESULT_UNSUPPORTED, None, None
        bad = reserved_violation(cmd)
        if bad is not None:
            self.denied += 1
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING,
                                f"Command {cmd.command} denied: {bad}")
            return mavlink.MAV_RESULT_DENIED, None, None
        try:
            out = handler(cmd)
        except BadParam as exc:
            self.denied += 1
            self.out.statustext(mavlink.MAV_SEVERITY_WARNING,
                                f"Command {cmd.command} denied: {exc}")
            return mavlink.MAV_RESULT_DENIED, None, None
        except Exception:                          # noqa: BLE001
            self.errors += 1
            log.exception("command %d failed", cmd.command)
            return mavlink.MAV_RESULT_FAILED, None, None
        self.executed += 1
        followup = None
        if isinstance(out, tuple):
            out, followup = out
        if isinstance(out, Pending):
            return mavlink.MAV_RESULT_IN_PROGRESS, None, out
        if isinstance(out, Outcome):
            return MAV_RESULT[out.result], followup, None
        raise TypeError(f"handler of command {cmd.command} returned {out!r}")

    def _poll_one(self, pending: Pending, now: float):
        try:
            return pending.poll(now)
        except Exception:                          # noqa: BLE001
            self.errors += 1
            log.exception("long command failed")
            return Outcome(Result.FAILED, "internal error")

    def _remember(self, key, rec) -> None:
        self._records[key] = rec
        if len(self._records) > MAX_RECORDS:
            oldest = min(self._records, key=lambda k: self._records[k].t_s)
            del self._records[oldest]

    def tick(self) -> None:
        """Poll long commands: progress ACKs, final ACK, time-outs."""
        if not self._pending:
            return
        now = self.clock()
        for item in list(self._pending):
            key, src, rec = item
            pending = rec.pending
            status = self._poll_one(pending, now)
            if not isinstance(status, Outcome) and now - rec.started_s > pending.timeout_s:
                status = Outcome(Result.FAILED, "timed out")
            if isinstance(status, Outcome):
                rec.pending = None
                rec.result = MAV_RESULT[status.result]
                self._pending.remove(item)
                self._ack(src, key[2], rec.result)
            else:
                rec.progress = int(status)
                if now - rec.reported_s >= PROGRESS_PERIOD_S and not pending.single_ack:
                    rec.reported_s = now
                    self._ack(src, key[2], mavlink.MAV_RESULT_IN_PROGRESS, rec.progress)


class PlantCommand(Pending):
    """A command carried out by the plant's component (MAV_CMD_INJECT_FAILURE sent to
    the autopilot, as MAVSDK's failure plugin does): sent from us to the plant,
    finished by the plant's COMMAND_ACK, resent once, FAILED after ``timeout_s``.
    Answered once, with the plant's result (PX4 answers MAV_CMD_INJECT_FAILURE once
    too); the plant answers within milliseconds, well inside MAVLink's 1 s retry."""

    timeout_s = 1.5
    single_ack = True
    RESEND_S = 0.3

    def __init__(self, msg, send: Callable, clock):
        self.msg = msg
        self.send = send
        self.clock = clock
        self.result: Outcome | None = None
        self.sent_s = clock()
        self.resends = 0
        send(msg)

    def on_ack(self, result: int) -> None:
        self.result = Outcome(RESULT_FROM_MAV.get(result, Result.FAILED))

    def poll(self, now_s: float):
        if self.result is not None:
            return self.result
        if self.resends == 0 and now_s - self.sent_s > self.RESEND_S:
            self.resends = 1
            self.send(self.msg)
        return 255
