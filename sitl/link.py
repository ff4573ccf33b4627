"""The plant's MAVLink 2 link: pymavlink as the codec over a datagram transport.

Datagram-bounded parsing: every datagram is parsed on its own, so a
truncated or hostile datagram can never corrupt the next one.  Frames with
a bad CRC, unknown message ids or garbage are dropped and counted, never
raised to the caller.

The transport below the codec is a seam (:class:`DatagramTransport`): a UDP
socket (:class:`UdpTransport`, what ``quadsitl plant`` binds) or any object
with the same four members, e.g. the in-process loop's memory wire
(``gcs_tools.inprocess``), which carries the same frame bytes without a
socket.  Encoders, decoders and counters are the link's and do not change
with the transport.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import struct
import time
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)

MAX_DATAGRAM = 65535


@dataclass
class LinkCounters:
    datagrams: int = 0
    messages: int = 0
    bad_frames: int = 0       # CRC errors, truncated or unparsable bytes
    bad_payloads: int = 0     # decoded but rejected by the application (NaN, wrong sizes)
    sent: int = 0


class _NullFile:
    def write(self, _data):
        return 0


class FramePacker:
    """MAVLink 2 frames packed straight from field values, without pymavlink objects.

    ``encoder(name)`` returns a function taking the arguments of pymavlink's
    ``<name>_encode`` in the same order (omitted trailing arguments take the
    same defaults) and returning the frame's bytes: 2-3 µs a message against
    about 8 µs for ``<name>_encode`` and ``msg.pack``.  Layout, field order,
    array lengths and ``crc_extra`` all come from pymavlink's definitions, and
    the link's sequence counter is shared.  Frames are not truncated (MAVLink 2
    permits full payloads) and never signed, so this serves only the HIL link.
    """

    _header = struct.Struct("<BBBBBBBHB")
    _crc_tail = struct.Struct("<H")

    def __init__(self, mav):
        from fastcrc.crc16 import mcrf4xx
        self._crc = mcrf4xx
        self.mav = mav

    def encoder(self, name: str):
        """The packing function of message ``name`` (e.g. ``"HIL_SENSOR"``)."""
        import inspect
        cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
        if "s" in cls.unpacker.format or "c" in cls.unpacker.format:
            raise ValueError(f"{name} has text fields: pack it with pymavlink")
        params = list(inspect.signature(getattr(self.mav, f"{name.lower()}_encode"))
                      .parameters.values())
        position = {p.name: i for i, p in enumerate(params)}
        # the payload's values in wire order (sorted by type size, extensions last), from
        # the arguments in the order of <name>_encode: written out per message and compiled
        # once (a loop over the fields cost twice as much, for every message of a frame)
        args = [f"a{i}" for i in range(len(params))]
        signature = ", ".join(a if p.default is inspect.Parameter.empty else f"{a}=d{i}"
                              for i, (a, p) in enumerate(zip(args, params)))
        values = ", ".join(("*" if n else "") + args[position[f]]
                           for f, n in zip(cls.ordered_fieldnames, cls.array_lengths))
        scope = {"pack_payload": cls.unpacker.pack, "frame": self._frame,
                 "crc_extra": bytes([cls.crc_extra]), "msgid": cls.id,
                 **{f"d{i}": p.default for i, p in enumerate(params)}}
        fn = f"encode_{name.lower()}"
        exec(f"def {fn}({signature}):\n"                    # noqa: S102 - names from the dialect
             f"    return frame(msgid, crc_extra, pack_payload({values}))\n", scope)
        return scope[fn]

    def _frame(self, msgid: int, crc_extra: bytes, payload: bytes) -> bytes:
        mav = self.mav
        header = self._header.pack(253, len(payload), 0, 0, mav.seq, mav.srcSystem,
                                   mav.srcComponent, msgid & 0xFFFF, msgid >> 16)
        mav.seq = (mav.seq + 1) % 256
        crc = self._crc(crc_extra, self._crc(payload, self._crc(header[1:], 0xFFFF)))
        return header + payload + self._crc_tail.pack(crc)


class DatagramTransport(Protocol):
    """What the link needs of the wire below it: whole datagrams in and out.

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
    """A bound, non-blocking UDP socket (:class:`DatagramTransport`; selectable)."""

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise OSError(f"cannot bind UDP {host}:{port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def sendto(self, data: bytes, addr: tuple) -> None:
        self.sock.sendto(data, addr)

    def recv(self) -> tuple[bytes, tuple] | None:
        while True:
            try:
                return self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as exc:        # ICMP port unreachable surfaces here on Linux
                log.debug("recv: %s", exc)

    def close(self) -> None:
        self.sock.close()


class AnswerDecoder:
    """HIL_ACTUATOR_CONTROLS, the autopilot's 250 Hz answer, decoded without pymavlink's
    parser (about 30 µs a datagram on a busy 2-core VM, against a few µs here).

    Only a datagram that is exactly one unsigned MAVLink 2 frame of that message is
    decoded here, with its CRC checked against pymavlink's ``crc_extra`` and its payload
    unpacked with pymavlink's own ``struct`` layout (a truncated payload padded with
    zeros, as MAVLink 2 says); :meth:`decode` returns None for anything else, which then
    goes to pymavlink.  The record reads like pymavlink's message for what the server
    asks of it: ``get_type()``, ``get_srcSystem()``, ``get_srcComponent()`` and the
    fields.
    """

    _HEADER = 10

    def __init__(self):
        from fastcrc.crc16 import mcrf4xx
        cls = mavlink.MAVLink_hil_actuator_controls_message
        self._crc = mcrf4xx
        self._crc_extra = bytes([cls.crc_extra])
        self._msgid = cls.id
        self._size = cls.unpacker.size
        self._unpack = cls.unpacker.unpack
        self._groups = tuple(zip(cls.ordered_fieldnames, cls.array_lengths))
        name = cls.msgname

        class Answer:
            __slots__ = tuple(cls.ordered_fieldnames) + ("_src",)

            def get_type(self):
                return name

            def get_srcSystem(self):
                return self._src[0]

            def get_srcComponent(self):
                return self._src[1]

        self._record = Answer

    def decode(self, data: bytes):
        n = len(data)
        if n < self._HEADER + 2 or data[0] != 0xFD or data[2] != 0:   # v2, unsigned
            return None
        length = data[1]
        end = self._HEADER + length + 2
        if end != n or length > self._size or \
                (data[7] | (data[8] << 8) | (data[9] << 16)) != self._msgid:
            return None
        crc = self._crc(self._crc_extra, self._crc(data[1:end - 2], 0xFFFF))
        if crc != data[end - 2] | (data[end - 1] << 8):
            return None                   # pymavlink counts it as a bad frame
        payload = data[self._HEADER:self._HEADER + length]
        if length < self._size:
            payload = payload + bytes(self._size - length)
        values = self._unpack(payload)
        rec = self._record()
        k = 0
        for field, count in self._groups:
            if count:
                setattr(rec, field, list(values[k:k + count]))
                k += count
            else:
                setattr(rec, field, values[k])
                k += 1
        rec._src = (data[5], data[6])
        return rec


class UdpLink:
    """MAVLink 2 as (system_id, component_id) over a transport: a UDP socket bound to
    (host, port) unless ``transport`` is given (then host and port are not used)."""

    def __init__(self, host: str, port: int, system_id: int, component_id: int,
                 transport: DatagramTransport | None = None):
        self.transport = transport if transport is not None else UdpTransport(host, port)
        self.address = self.transport.address
        self.mav = mavlink.MAVLink(_NullFile(), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.packer = FramePacker(self.mav)
        self._answers = AnswerDecoder()
        self.counters = LinkCounters()

    @property
    def selectable(self) -> bool:
        """Whether :meth:`wait` can block on this link (a UDP socket)."""
        return isinstance(self.transport, UdpTransport)

    def close(self) -> None:
        self.transport.close()

    def pack(self, msg) -> bytes:
        return msg.pack(self.mav)

    def send_bytes(self, data: bytes, addr) -> None:
        try:
            self.transport.sendto(data, addr)
            self.counters.sent += 1
        except OSError as exc:        # peer gone (ECONNREFUSED on loopback): not our problem
            log.debug("send to %s failed: %s", addr, exc)

    def send(self, msgs, addr) -> None:
        """Send one or several messages in a single datagram."""
        self.send_bytes(b"".join(m.pack(self.mav) for m in msgs), addr)

    def wait(self, timeout_s: float, spin_until: float = -math.inf, also=()) -> bool:
        """Block until a datagram is readable (here or on the links ``also``) or the
        timeout passes.

        Until ``spin_until`` (``time.monotonic()``) it polls instead of blocking: a
        process blocked in ``select`` takes 50-100 µs to wake up on a VM, about as long
        as a lockstep partner takes to answer.  (No ``sched_yield`` between polls: it
        cost 5 % of the lockstep rate, and the scheduler preempts a polling process for
        a woken one anyway.)
        """
        sock = [self.transport, *(link.transport for link in also)]
        now = time.monotonic()
        if now < spin_until:
            deadline = now + timeout_s
            while True:
                if select.select(sock, [], [], 0.0)[0]:
                    return True
                now = time.monotonic()
                if now >= spin_until or now >= deadline:
                    break
            timeout_s = deadline - now
        r, _, _ = select.select(sock, [], [], max(0.0, timeout_s))
        return bool(r)

    def receive(self):
        """All messages of all pending datagrams, as (msg, addr) pairs."""
        out = []
        recv = self.transport.recv
        while True:
            got = recv()
            if got is None:
                return out
            data, addr = got
            self.counters.datagrams += 1
            out.extend((m, addr) for m in self.parse(data))

    def parse(self, data: bytes):
        """Decode one datagram; bad frames are counted and skipped."""
        answer = self._answers.decode(data)
        if answer is not None:            # the per-frame answer: its fast path
            self.counters.messages += 1
            return [answer]
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:                 # pymavlink raises on some garbage; never crash on input
            msgs = []
            self.counters.bad_frames += 1
        good = []
        for m in msgs:
            # counted here only (not also through pymavlink's total_receive_errors, which
            # robust parsing bumps for every BAD_DATA); an unknown message id (pymavlink's
            # MAVLink_unknown, CRC unchecked for want of a CRC_EXTRA) is bad, not good
            if m.get_type() == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                self.counters.bad_frames += 1
            else:
                good.append(m)
        # leftover bytes (a truncated frame) are garbage too
        if mav.buf_len() > 0:
            self.counters.bad_frames += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        self.counters.messages += len(good)
        return good
