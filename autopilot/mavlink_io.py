"""The autopilot's MAVLink 2 links: pymavlink as codec over a datagram transport.

Each datagram is parsed on its own (a truncated or hostile datagram never
corrupts the next); bad frames are counted and dropped.  The plant side has
its own copy of this adapter: ``sitl`` and ``autopilot`` meet only over
MAVLink, never through shared code.

The transport is a seam (:class:`DatagramTransport`): a bound UDP socket
(:class:`UdpTransport`, what the process uses) or any object with the same
members, e.g. the in-process loop's memory wire (``gcs_tools.inprocess``),
which carries the same frame bytes without a socket.
"""

from __future__ import annotations

import keyword
import logging
import socket
import struct
from typing import Protocol

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)


class _Sink:
    def write(self, _data):
        return 0


class DatagramTransport(Protocol):
    """What a link needs of the wire below it: whole datagrams in and out.

    ``address`` is the transport's own (host, port); ``sendto`` may raise
    :class:`OSError` (the link counts and logs it); ``recv`` returns the next
    pending datagram and its sender, or None when nothing is pending (never
    blocks); ``close`` releases it.
    """

    address: tuple

    def sendto(self, data: bytes, addr: tuple) -> None: ...

    def recv(self) -> tuple[bytes, tuple] | None: ...

    def close(self) -> None: ...


class UdpTransport:
    """A bound, non-blocking UDP socket (:class:`DatagramTransport`, and selectable:
    ``fileno``); ``port=0`` picks a free one.  ``what`` names it in a bind error."""

    def __init__(self, host: str, port: int, what: str = "UDP"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise OSError(f"cannot bind {what} {host}:{port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def sendto(self, data: bytes, addr: tuple) -> None:
        self.sock.sendto(data, addr)

    def recv(self) -> tuple[bytes, tuple] | None:
        while True:
            try:
                return self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:               # ICMP port unreachable surfaces here on Linux
                continue

    def close(self) -> None:
        self.sock.close()


class MavSocket:
    """A MAVLink link over ``transport``, by default a UDP socket bound to (host, port)
    (``port=0`` picks a free one)."""

    def __init__(self, host: str, port: int, system_id: int, component_id: int,
                 transport: DatagramTransport | None = None):
        self.transport = transport if transport is not None else UdpTransport(host, port)
        self.mav = mavlink.MAVLink(_Sink(), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.bad_frames = 0
        self.datagrams = 0
        self.decode = self.parse          # per-datagram decoder (see use_frame_decoder)

    def use_frame_decoder(self) -> None:
        """Decode datagrams with the fast :class:`FrameDecoder` (the plant's HIL frames)."""
        self.decode = FrameDecoder(self).parse

    def fileno(self) -> int:
        """The UDP socket's descriptor (the process's select loop; UDP transport only)."""
        return self.transport.fileno()

    def close(self) -> None:
        self.transport.close()

    def sendto(self, data: bytes, addr) -> None:
        try:
            self.transport.sendto(data, addr)
        except OSError as exc:
            log.debug("send to %s: %s", addr, exc)

    def send(self, msg, addr) -> bytes:
        data = msg.pack(self.mav)
        self.sendto(data, addr)
        return data

    def datagrams_pending(self):
        """Yield (messages, addr) per pending datagram."""
        recv = self.transport.recv
        while True:
            got = recv()
            if got is None:
                return
            data, addr = got
            self.datagrams += 1
            yield self.decode(data), addr

    def parse(self, data: bytes) -> list:
        good, bad = parse_datagram(self.mav, data)
        self.bad_frames += bad
        return good


def parse_datagram(mav, data: bytes) -> tuple[list, int]:
    """Decode one datagram on its own with pymavlink's parser ``mav``.

    Returns the good messages and the number of bad frames (CRC errors,
    garbage, a truncated tail); the parser keeps nothing for the next datagram.
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    errors = mav.total_receive_errors
    bad = 0
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:                      # garbage must never stop the vehicle
        msgs = []
        bad += 1
    good = [m for m in msgs if m.get_type() != "BAD_DATA"]
    bad += len(msgs) - len(good) + mav.total_receive_errors - errors
    if mav.buf_len() > 0:
        bad += 1
    mav.buf = bytearray()
    mav.buf_index = 0
    return good, bad


class ActuatorPacker:
    """HIL_ACTUATOR_CONTROLS, the 250 Hz answer, packed without a pymavlink object.

    pymavlink's ``hil_actuator_controls_encode`` and ``pack`` cost ~9 µs; this
    packs the same MAVLink 2 frame (pymavlink's ``struct`` layout and
    ``crc_extra``, the socket's sequence counter, the payload not truncated) in
    ~2 µs.  A signing link goes through pymavlink.
    """

    _header = struct.Struct("<BBBBBBBHB")
    _tail = struct.Struct("<H")

    def __init__(self, sock: MavSocket):
        from fastcrc.crc16 import mcrf4xx
        self._crc = mcrf4xx
        self.sock = sock
        cls = mavlink.MAVLink_hil_actuator_controls_message
        self.fast = tuple(cls.ordered_fieldnames) == ("time_usec", "flags", "controls", "mode")
        self._payload = cls.unpacker.pack
        self._crc_extra = bytes([cls.crc_extra])
        self._id = cls.id

    def pack(self, t_us: int, controls, mode: int, flags: int) -> bytes:
        """Frame bytes of HIL_ACTUATOR_CONTROLS (``controls``: 16 values)."""
        mav = self.sock.mav
        if not self.fast or mav.signing.sign_outgoing:
            return mav.hil_actuator_controls_encode(t_us, controls, mode, flags).pack(mav)
        payload = self._payload(t_us, flags, *controls, mode)
        header = self._header.pack(253, len(payload), 0, 0, mav.seq, mav.srcSystem,
                                   mav.srcComponent, self._id & 0xFFFF, self._id >> 16)
        mav.seq = (mav.seq + 1) % 256
        crc = self._crc(self._crc_extra, self._crc(payload, self._crc(header[1:], 0xFFFF)))
        return header + payload + self._tail.pack(crc)


class FrameDecoder:
    """Fast decoding of the plant's frame datagrams (the 250 Hz hot path).

    pymavlink's generic parser costs ~9 µs a message; a frame holds about
    eight.  This decoder walks the MAVLink 2 frames itself, checks each CRC
    (with pymavlink's ``crc_extra``) and unpacks the payload with pymavlink's
    own ``struct`` layout into light records that read like pymavlink
    messages (``m.time_usec``, ``m.get_type()``).  Anything unusual — MAVLink
    1, a signed frame, a message with text fields — goes to pymavlink.
    """

    _HEADER = 10

    def __init__(self, fallback: MavSocket):
        from fastcrc.crc16 import mcrf4xx
        self._crc = mcrf4xx
        self.fallback = fallback
        self._types: dict = {}

    def _record_type(self, msgid: int):
        rec = self._types.get(msgid)
        if rec is not None or msgid in self._types:
            return rec
        cls = mavlink.mavlink_map.get(msgid)
        if cls is None or "s" in cls.unpacker.format or "c" in cls.unpacker.format:
            self._types[msgid] = None
            return None
        rec = _RecordType(cls)
        self._types[msgid] = rec
        return rec

    def parse(self, data: bytes) -> list:
        out = []
        n = len(data)
        pos = 0
        crc = self._crc
        while pos < n:
            if data[pos] != 0xFD or pos + 12 > n:
                return self.fallback.parse(data[pos:]) if out == [] else out + \
                    self.fallback.parse(data[pos:])
            length = data[pos + 1]
            if data[pos + 2] & 0x01:                  # signed: let pymavlink check it
                return out + self.fallback.parse(data[pos:])
            end = pos + self._HEADER + length + 2
            if end > n:
                self.fallback.bad_frames += 1
                return out
            msgid = data[pos + 7] | (data[pos + 8] << 8) | (data[pos + 9] << 16)
            rec = self._record_type(msgid)
            if rec is None:
                out += self.fallback.parse(data[pos:end])
                pos = end
                continue
            body = data[pos + 1:pos + self._HEADER + length]
            if crc(rec.crc_extra, crc(body, 0xFFFF)) != data[end - 2] | (data[end - 1] << 8):
                self.fallback.bad_frames += 1
                pos = end
                continue
            payload = data[pos + self._HEADER:pos + self._HEADER + length]
            out.append(rec.make(payload, data[pos + 5], data[pos + 6]))
            pos = end
        return out


class _RecordType:
    """Record class for one message id, built from pymavlink's definition."""

    def __init__(self, cls):
        self.name = cls.msgname
        self.size = cls.unpacker.size
        self.unpack = cls.unpacker.unpack
        self.crc_extra = bytes([cls.crc_extra])
        names = list(cls.ordered_fieldnames)
        lengths = list(cls.array_lengths)
        name = self.name

        class Record:
            __slots__ = tuple(names) + ("_src",)

            def get_type(self):
                return name

            def get_srcSystem(self):
                return self._src[0]

            def get_srcComponent(self):
                return self._src[1]

        Record.__name__ = f"Fast_{name}"
        self.cls = Record
        self.make = self._maker(Record, names, lengths)

    def _maker(self, cls, names: list, lengths: list):
        """``make(payload, src_system, src_component)``: the record of one payload.

        Written out per message type (one line per field) and compiled once: a loop of
        ``setattr`` over the fields cost about three times as much, for every message of
        every frame.  MAVLink 2 trims trailing zeros, so a short payload is padded."""
        lines = ["def make(payload, src_system, src_component):",
                 "    n = len(payload)",
                 "    if n < size:",
                 "        payload = payload + bytes(size - n)",
                 "    elif n > size:",
                 "        payload = payload[:size]",
                 "    v = unpack(payload)",
                 "    rec = new(cls)"]
        k = 0
        for field_name, ln in zip(names, lengths):
            value = f"v[{k}:{k + ln}]" if ln else f"v[{k}]"
            k += ln or 1
            if field_name.isidentifier() and not keyword.iskeyword(field_name):
                lines.append(f"    rec.{field_name} = {value}")
            else:
                lines.append(f"    setattr(rec, {field_name!r}, {value})")
        lines += ["    rec._src = (src_system, src_component)", "    return rec"]
        scope = {"size": self.size, "unpack": self.unpack, "cls": cls, "new": object.__new__}
        exec("\n".join(lines), scope)              # noqa: S102 - field names from the dialect
        return scope["make"]
