"""Client side of the MAVLink mission protocol (mission, fence, rally), as state machines.

Each transfer is a small state machine that takes messages and the time and
returns the messages to send; it never touches a socket or a clock, so its
timeouts and retries are tested on a fake clock (``tests/gcs_tools``) and
:func:`run_transfer` drives it over a :class:`gcs_tools.link.Link`::

    upload:    COUNT(n) ─▶ ◀─ REQUEST_INT(0) ─▶ ITEM_INT(0) ... ◀─ REQUEST_INT(n-1)
               ─▶ ITEM_INT(n-1) ◀─ ACK
    download:  REQUEST_LIST ─▶ ◀─ COUNT(n) ─▶ REQUEST_INT(0) ◀─ ITEM_INT(0) ...
               ─▶ ACK(ACCEPTED)
    clear:     CLEAR_ALL ─▶ ◀─ ACK

Timeouts and retries are the protocol's recommended ones (mavlink.io, Mission
Protocol, "Timeouts and Retries"): 1500 ms by default, 250 ms while waiting
for a mission item, at most 5 retries; then the transfer ends with
:attr:`Status.TIMEOUT`.  A MISSION_ACK with an error ends it at once
(:attr:`Status.REJECTED`, the MAV_MISSION_RESULT kept in ``result``).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

from .link import mavlink
from .telemetry import EARTH_RADIUS_M

log = logging.getLogger(__name__)

TIMEOUT_DEFAULT_S = 1.5
TIMEOUT_ITEM_S = 0.25
MAX_RETRIES = 5

MISSION_TYPE_NAMES = {mavlink.MAV_MISSION_TYPE_MISSION: "mission",
                      mavlink.MAV_MISSION_TYPE_FENCE: "fence",
                      mavlink.MAV_MISSION_TYPE_RALLY: "rally"}

RESULT_TEXT = {
    mavlink.MAV_MISSION_ACCEPTED: "accepted",
    mavlink.MAV_MISSION_ERROR: "generic error",
    mavlink.MAV_MISSION_UNSUPPORTED_FRAME: "coordinate frame not supported",
    mavlink.MAV_MISSION_UNSUPPORTED: "command or mission type not supported",
    mavlink.MAV_MISSION_NO_SPACE: "too many items for the vehicle",
    mavlink.MAV_MISSION_INVALID: "an item is invalid",
    mavlink.MAV_MISSION_INVALID_PARAM1: "param1 invalid",
    mavlink.MAV_MISSION_INVALID_PARAM2: "param2 invalid",
    mavlink.MAV_MISSION_INVALID_PARAM3: "param3 invalid",
    mavlink.MAV_MISSION_INVALID_PARAM4: "param4 invalid",
    mavlink.MAV_MISSION_INVALID_PARAM5_X: "param5 / x (latitude) invalid",
    mavlink.MAV_MISSION_INVALID_PARAM6_Y: "param6 / y (longitude) invalid",
    mavlink.MAV_MISSION_INVALID_PARAM7: "param7 / z (altitude) invalid",
    mavlink.MAV_MISSION_INVALID_SEQUENCE: "item out of sequence",
    mavlink.MAV_MISSION_DENIED: "denied (e.g. the vehicle is flying this mission)",
    mavlink.MAV_MISSION_OPERATION_CANCELLED: "operation cancelled",
}


class Status(enum.Enum):
    RUNNING = "running"
    SUCCESS = "success"
    REJECTED = "rejected"          # a MISSION_ACK with an error (``result``)
    TIMEOUT = "timeout"            # no answer after MAX_RETRIES resends


@dataclass(frozen=True)
class WireItem:
    """One MISSION_ITEM_INT as it crosses the wire (x, y: degE7 in global frames)."""
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1

    @classmethod
    def at_offset(cls, home, n_m: float, e_m: float, up_m: float,
                  command: int = mavlink.MAV_CMD_NAV_WAYPOINT, param1: float = 0.0,
                  param2: float = 0.0, param3: float = 0.0,
                  param4: float = math.nan) -> "WireItem":
        """An item ``n_m`` north and ``e_m`` east of ``home`` (lat, lon, alt), ``up_m``
        above it (GLOBAL_RELATIVE_ALT_INT; the ground tools' sphere); yaw unset."""
        lat0, lon0 = home[0], home[1]
        lat = lat0 + math.degrees(n_m / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(e_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return cls(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, param1, param2, param3,
                   param4, int(round(lat * 1e7)), int(round(lon * 1e7)), float(up_m))

    @classmethod
    def from_message(cls, m) -> "WireItem":
        return cls(m.frame, m.command, m.param1, m.param2, m.param3, m.param4,
                   m.x, m.y, m.z, m.autocontinue)

    def message(self, target_system: int, target_component: int, seq: int,
                mission_type: int):
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, seq, self.frame, self.command, 0,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, mission_type)


class _Transfer:
    """What the three transfers share: target, mission type, timer and retries."""

    name = "transfer"

    def __init__(self, target_system: int, target_component: int, mission_type: int):
        self.ts = target_system
        self.tc = target_component
        self.mission_type = mission_type
        self.status = Status.RUNNING
        self.result: int | None = None       # MAV_MISSION_RESULT of a rejection
        self.deadline = float("inf")
        self.retries = 0
        self._resend = None                  # message to resend on timeout
        self._timeout = TIMEOUT_DEFAULT_S
        self.waiting_for = ""

    @property
    def done(self) -> bool:
        return self.status is not Status.RUNNING

    def _arm(self, msg, now: float, timeout: float, waiting_for: str, fresh: bool = True):
        self._resend = msg
        self._timeout = timeout
        self.deadline = now + timeout
        self.waiting_for = waiting_for
        if fresh:
            self.retries = 0
        return [msg]

    def _finish(self, status: Status, result: int | None = None):
        self.status = status
        self.result = result
        self.deadline = float("inf")
        return []

    def _ours(self, m) -> bool:
        return getattr(m, "mission_type", 0) == self.mission_type

    def on_tick(self, now: float) -> list:
        """Resend after a timeout; give up after MAX_RETRIES resends."""
        if self.done or now < self.deadline:
            return []
        if self.retries >= MAX_RETRIES:
            log.debug("%s: no answer (%s) after %d retries", self.name, self.waiting_for,
                      self.retries)
            return self._finish(Status.TIMEOUT)
        self.retries += 1
        self.deadline = now + self._timeout
        log.debug("%s: timeout waiting for %s, retry %d", self.name, self.waiting_for,
                  self.retries)
        return [self._resend]

    def reason(self) -> str:
        """One line for the user about how the transfer ended."""
        kind = MISSION_TYPE_NAMES.get(self.mission_type, str(self.mission_type))
        if self.status is Status.SUCCESS:
            return f"{kind} {self.name}: done"
        if self.status is Status.TIMEOUT:
            return (f"{kind} {self.name}: no {self.waiting_for} from the vehicle after "
                    f"{MAX_RETRIES} retries")
        if self.status is Status.REJECTED:
            name = mavlink.enums["MAV_MISSION_RESULT"].get(self.result)
            name = name.name if name else str(self.result)
            return (f"{kind} {self.name}: the vehicle refused it: {name} "
                    f"({RESULT_TEXT.get(self.result, 'unknown result')})")
        return f"{kind} {self.name}: in progress"


class Upload(_Transfer):
    """Send a list of :class:`WireItem` (an empty list clears that mission type)."""

    name = "upload"

    def __init__(self, target_system, target_component, mission_type, items):
        super().__init__(target_system, target_component, mission_type)
        self.items = list(items)
        self.sent_max = -1             # highest seq sent (for progress)

    def start(self, now: float) -> list:
        msg = mavlink.MAVLink_mission_count_message(self.ts, self.tc, len(self.items),
                                                    self.mission_type)
        return self._arm(msg, now, TIMEOUT_DEFAULT_S,
                         "MISSION_ACK" if not self.items else "MISSION_REQUEST_INT")

    def on_message(self, m, now: float) -> list:
        if self.done:
            return []
        kind = m.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and self._ours(m):
            seq = m.seq
            if not 0 <= seq < len(self.items):
                return []                              # nonsense request: ignore
            self.sent_max = max(self.sent_max, seq)
            item = self.items[seq].message(self.ts, self.tc, seq, self.mission_type)
            last = seq == len(self.items) - 1
            # Waiting for the next request (or the ACK after the last item); a resend
            # of this item makes the vehicle re-request what it is missing.
            return self._arm(item, now, TIMEOUT_DEFAULT_S,
                             "MISSION_ACK" if last else "MISSION_REQUEST_INT")
        if kind == "MISSION_ACK" and self._ours(m):
            if m.type == mavlink.MAV_MISSION_ACCEPTED:
                if self.items and self.sent_max < len(self.items) - 1:
                    return []        # an ACK of an earlier operation; keep going
                return self._finish(Status.SUCCESS)
            return self._finish(Status.REJECTED, m.type)
        return []

    def progress(self) -> tuple[int, int]:
        return self.sent_max + 1, len(self.items)


class Download(_Transfer):
    """Read the vehicle's list of one mission type."""

    name = "download"

    def __init__(self, target_system, target_component, mission_type):
        super().__init__(target_system, target_component, mission_type)
        self.count: int | None = None
        self.items: list[WireItem] = []

    def start(self, now: float) -> list:
        msg = mavlink.MAVLink_mission_request_list_message(self.ts, self.tc, self.mission_type)
        return self._arm(msg, now, TIMEOUT_DEFAULT_S, "MISSION_COUNT")

    def _request(self, seq: int, now: float, fresh: bool = True) -> list:
        msg = mavlink.MAVLink_mission_request_int_message(self.ts, self.tc, seq,
                                                          self.mission_type)
        return self._arm(msg, now, TIMEOUT_ITEM_S, f"MISSION_ITEM_INT {seq}", fresh)

    def _ack(self) -> list:
        return [mavlink.MAVLink_mission_ack_message(self.ts, self.tc,
                                                    mavlink.MAV_MISSION_ACCEPTED,
                                                    self.mission_type)]

    def on_message(self, m, now: float) -> list:
        if self.done:
            return []
        kind = m.get_type()
        if kind == "MISSION_COUNT" and self._ours(m):
            if self.count is not None:
                return []                  # a repeated COUNT: we are already requesting
            self.count = m.count
            if m.count == 0:
                self._finish(Status.SUCCESS)
                return self._ack()
            return self._request(0, now)
        if kind == "MISSION_ITEM_INT" and self._ours(m) and self.count is not None:
            expected = len(self.items)
            if m.seq != expected:
                # Out of sequence: drop it; a later one means ours was lost, ask again
                # (counted as a retry, so a confused vehicle cannot keep us forever).
                if m.seq > expected and self.retries < MAX_RETRIES:
                    self.retries += 1
                    return self._request(expected, now, fresh=False)
                return []
            self.items.append(WireItem.from_message(m))
            if len(self.items) == self.count:
                self._finish(Status.SUCCESS)
                return self._ack()
            return self._request(len(self.items), now)
        if kind == "MISSION_ACK" and self._ours(m) and m.type != mavlink.MAV_MISSION_ACCEPTED:
            return self._finish(Status.REJECTED, m.type)
        return []

    def progress(self) -> tuple[int, int]:
        return len(self.items), self.count or 0


class Clear(_Transfer):
    """MISSION_CLEAR_ALL for one mission type."""

    name = "clear"

    def start(self, now: float) -> list:
        msg = mavlink.MAVLink_mission_clear_all_message(self.ts, self.tc, self.mission_type)
        return self._arm(msg, now, TIMEOUT_DEFAULT_S, "MISSION_ACK")

    def on_message(self, m, now: float) -> list:
        if self.done or m.get_type() != "MISSION_ACK" or not self._ours(m):
            return []
        if m.type == mavlink.MAV_MISSION_ACCEPTED:
            return self._finish(Status.SUCCESS)
        return self._finish(Status.REJECTED, m.type)

    def progress(self) -> tuple[int, int]:
        return 0, 0


def run_transfer(link, transfer, on_progress=None):
    """Drive a transfer over a link until it ends; returns it (see ``.status``)."""
    for msg in transfer.start(link.clock()):
        link.send(msg, transfer.ts)
    while not transfer.done:
        wait = min(max(transfer.deadline - link.clock(), 0.0), 0.5)
        for m in link.recv(wait):
            if m.get_srcSystem() != transfer.ts or m.get_srcComponent() != transfer.tc:
                continue
            for out in transfer.on_message(m, link.clock()):
                link.send(out, transfer.ts)
        for out in transfer.on_tick(link.clock()):
            link.send(out, transfer.ts)
        if on_progress is not None:
            on_progress(transfer)
    return transfer
