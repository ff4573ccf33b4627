"""The ground tools' MAVLink 2 link: pymavlink as codec, our own small transport.

Why not ``mavutil.mavlink_connection`` for UDP: a listening ``udpin`` socket on
14550 hears *every* simulated vehicle (PX4's port layout sends all instances to
14550), and mavutil answers whichever peer spoke last.  This adapter remembers
the address of each system id and sends a message for system N to N's address.

Connection strings (as MAVProxy / pymavlink spell them)::

    udpin:HOST:PORT   listen on HOST:PORT, answer each vehicle where it came from
    udp:HOST:PORT     the same (pymavlink's meaning of ``udp:``)
    udpout:HOST:PORT  send to HOST:PORT from an ephemeral port, listen there
    anything else     handed to pymavlink (tcp:HOST:PORT, a serial device, ...)

Every received message can also be written to a ``.tlog`` (pymavlink's format:
a big-endian 64-bit microsecond wall-clock timestamp before each raw frame),
which ``quadsitl plot`` and MAVExplorer read.

Clock: :class:`Link` takes a ``clock`` (monotonic seconds) so the protocol
drivers above it can be run on a fake clock in tests.
"""

from __future__ import annotations

import logging
import os
import select
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

log = logging.getLogger(__name__)

DEFAULT_CONNECT = "udpin:127.0.0.1:14550"
GCS_SYSTEM_ID = 255                                  # as QGroundControl and MAVProxy
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
HEARTBEAT_PERIOD_S = 1.0


class LinkError(Exception):
    """The link could not be opened or used (a bad connection string, a busy port)."""


class _Sink:
    def write(self, _data):
        return 0


@dataclass
class SourceStats:
    """What one (system, component) sent us: counts, MAVLink sequence gaps, timing."""
    received: int = 0
    lost: int = 0
    last_seq: int | None = None
    first_seen: float = 0.0
    last_seen: float = 0.0
    recent: list = field(default_factory=list)    # (time, received, lost) once a second

    def on_message(self, seq: int, now: float) -> None:
        if self.last_seq is not None:
            gap = (seq - self.last_seq - 1) % 256
            if gap < 128:                       # a larger "gap" is a restart or a reorder
                self.lost += gap
        self.last_seq = seq
        self.received += 1
        if self.received == 1:
            self.first_seen = now
        self.last_seen = now
        if not self.recent or now - self.recent[-1][0] >= 1.0:
            self.recent.append((now, self.received, self.lost))
            del self.recent[:-11]

    def rate_and_loss(self, now: float) -> tuple[float, float]:
        """(messages per second, lost fraction) over the last ~10 s."""
        if not self.recent:
            return 0.0, 0.0
        t0, r0, l0 = self.recent[0]
        dt = max(now - t0, 1e-6)
        got, lost = self.received - r0, self.lost - l0
        total = got + lost
        return got / dt, (lost / total if total else 0.0)


def parse_connect(url: str) -> tuple[str, str, int]:
    """(kind, host, port) of a UDP connection string; kind 'other' for the rest.

    ``udpin:HOST:0`` listens on a port the system picks (``Link.sock.getsockname()``).
    """
    for prefix, kind in (("udpin:", "udpin"), ("udp:", "udpin"), ("udpout:", "udpout")):
        if url.startswith(prefix):
            rest = url[len(prefix):]
            host, sep, port = rest.rpartition(":")
            lowest = 0 if kind == "udpin" else 1
            if not sep or not port.isdigit() or not lowest <= int(port) < 65536:
                raise LinkError(f"bad connection string {url!r}: expected {prefix}HOST:PORT")
            return kind, host or "0.0.0.0", int(port)
    return "other", url, 0


class Link:
    """A MAVLink 2 endpoint for a ground tool (system 255, component 190 by default)."""

    def __init__(self, url: str = DEFAULT_CONNECT, *, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = GCS_COMPONENT_ID, clock=time.monotonic,
                 heartbeat: bool = True, tlog: str | Path | None = None):
        self.url = url
        self.clock = clock
        self.send_heartbeat = heartbeat
        self.mav = mavlink.MAVLink(_Sink(), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.peers: dict[int, tuple] = {}          # system id -> (host, port) last heard from
        self.stats: dict[tuple, SourceStats] = {}
        self.bad_frames = 0
        self._heartbeat_at = -1e9
        self._tlog = open(tlog, "wb") if tlog else None
        self._other = None
        self._listeners: list = []
        self.sock = None
        kind, host, port = parse_connect(url)
        self.kind = kind
        if kind == "other":
            self._open_other(url, system_id, component_id)
            return
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            if kind == "udpin":
                self.sock.bind((host, port))
                self.remote = None
            else:
                self.remote = (socket.gethostbyname(host), port)
                local = "127.0.0.1" if self.remote[0].startswith("127.") else "0.0.0.0"
                self.sock.bind((local, 0))
        except OSError as exc:
            self.sock.close()
            hint = (" (is another ground station, or another quadsitl tool, listening "
                    "there? use --connect to pick another port)") if kind == "udpin" else ""
            raise LinkError(f"cannot use {url}: {exc.strerror}{hint}") from None
        self.sock.setblocking(False)

    def _open_other(self, url, system_id, component_id) -> None:
        from pymavlink import mavutil
        try:
            self._other = mavutil.mavlink_connection(url, dialect="all",
                                                     source_system=system_id,
                                                     source_component=component_id)
        except Exception as exc:                     # pymavlink raises many kinds
            raise LinkError(f"cannot open {url}: {exc}") from None

    def add_listener(self, listener) -> None:
        """``listener(msg)`` is called with every message this link receives, whoever
        reads it: a recorder sees the messages a command's wait for its ACK consumed."""
        self._listeners.append(listener)

    # --- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        if self._other is not None:
            self._other.close()
            self._other = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- sending ----------------------------------------------------------------------------
    def send(self, msg, target_system: int | None = None) -> None:
        """Pack and send; to ``target_system``'s address when known, else to every peer."""
        data = msg.pack(self.mav)
        if self._other is not None:
            self._other.write(data)
            return
        if self.kind == "udpout":
            addrs = [self.remote]
        else:
            if target_system is None:
                target_system = getattr(msg, "target_system", None)
            addr = self.peers.get(target_system) if target_system else None
            addrs = [addr] if addr else sorted(set(self.peers.values()))
        for addr in addrs:
            try:
                self.sock.sendto(data, addr)
            except OSError as exc:
                log.debug("send to %s: %s", addr, exc)

    def _service(self, now: float) -> None:
        # udpin: the first heartbeat goes out as soon as a peer is known (the period
        # counts from a heartbeat sent, not from a turn that had no one to send to)
        if self.send_heartbeat and now - self._heartbeat_at >= HEARTBEAT_PERIOD_S \
                and (self.peers or self.kind != "udpin"):
            self.heartbeat_now(now)

    def heartbeat_now(self, now: float | None = None) -> None:
        """Send our GCS heartbeat at once (a tool does so before its first command)."""
        self._heartbeat_at = self.clock() if now is None else now
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                            mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                            mavlink.MAV_STATE_ACTIVE))

    # --- receiving --------------------------------------------------------------------------
    def recv(self, timeout: float = 0.0) -> list:
        """Messages that arrive within ``timeout`` seconds (returns at the first datagram)."""
        now = self.clock()
        self._service(now)
        if self._other is not None:
            return self._recv_other(timeout)
        try:
            readable, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        except (OSError, ValueError):
            return []
        if not readable:
            return []
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            msgs = self._parse(data)
            now = self.clock()
            for m in msgs:
                self._note(m, now)
                self.peers[m.get_srcSystem()] = addr
            out += msgs
        return out

    def _recv_other(self, timeout: float) -> list:
        deadline = self.clock() + timeout
        out = []
        while True:
            m = self._other.recv_msg()
            if m is not None and m.get_type() != "BAD_DATA":
                self._note(m, self.clock())
                out.append(m)
                continue
            if out or self.clock() >= deadline:
                return out
            time.sleep(0.005)

    def _parse(self, data: bytes) -> list:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:                      # a hostile datagram must not stop the tool
            self.bad_frames += 1
            msgs = []
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.bad_frames += len(msgs) - len(good)
        mav.buf = bytearray()
        mav.buf_index = 0
        return good

    def _note(self, m, now: float) -> None:
        key = (m.get_srcSystem(), m.get_srcComponent())
        st = self.stats.get(key)
        if st is None:
            st = self.stats[key] = SourceStats()
        st.on_message(m.get_seq(), now)
        for listener in self._listeners:
            listener(m)
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(m.get_msgbuf()))

    def sign_with(self, key: bytes, link_id: int = 0) -> None:
        """Sign every frame this link sends with ``key`` (MAVLink 2 message signing, the
        32-byte secret key a signed vehicle was given); frames it receives must then be
        signed with the same key."""
        signing = self.mav.signing
        signing.secret_key = bytes(key)
        signing.link_id = link_id
        signing.sign_outgoing = True
        # the timestamp: 10 µs units since 2015-01-01, never going back
        signing.timestamp = max(signing.timestamp, int((time.time() - 1420070400) * 1e5))

    # --- helpers for the tools --------------------------------------------------------------
    def wait_vehicle(self, system_id: int | None = None, timeout: float = 30.0):
        """The first autopilot HEARTBEAT (of ``system_id`` if given); None after timeout."""
        deadline = self.clock() + timeout
        other = None                 # a vehicle heartbeat from a component other than 1
        while True:
            left = deadline - self.clock()
            if left <= 0:
                return other
            for m in self.recv(min(left, 0.5)):
                if m.get_type() != "HEARTBEAT" or not is_vehicle_heartbeat(m):
                    continue
                if system_id is not None and m.get_srcSystem() != system_id:
                    continue
                if m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                    return m
                if other is None:    # give the autopilot component a moment to speak
                    other = m
                    deadline = min(deadline, self.clock() + 1.5)


def is_vehicle_heartbeat(m) -> bool:
    """A heartbeat from a vehicle's autopilot (not a GCS, not a peripheral)."""
    return (m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
            and m.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                               mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB))


def decode_text(value) -> str:
    """A char[] field as pymavlink may hand it over (str or bytes), NUL-stripped."""
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("ascii", errors="replace")
    return value.split("\x00", 1)[0]


def raw_payload(m) -> bytes | None:
    """The payload bytes of a received message (MAVLink 1 or 2), or None if not known."""
    try:
        buf = bytes(m.get_msgbuf())
    except Exception:
        return None
    if len(buf) >= 12 and buf[0] == 0xFD:
        return buf[10:10 + buf[1]]
    if len(buf) >= 8 and buf[0] == 0xFE:
        return buf[6:6 + buf[1]]
    return None
