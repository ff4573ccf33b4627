"""The autopilot's MAVLink 2 sockets: pymavlink as codec, one UDP socket per link.

Each datagram is parsed on its own (a truncated or hostile datagram never
corrupts the next); bad frames are counted and dropped.  The plant side has
its own copy of this adapter: ``sitl`` and ``autopilot`` meet only over
MAVLink, never through shared code.
"""

from __future__ import annotations

import logging
import socket

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)


class _Sink:
    def write(self, _data):
        return 0


class MavSocket:
    """A UDP socket bound to (host, port); ``port=0`` picks a free one."""

    def __init__(self, host: str, port: int, system_id: int, component_id: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise OSError(f"cannot bind UDP {host}:{port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(_Sink(), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.bad_frames = 0
        self.datagrams = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError as exc:
            log.debug("send to %s: %s", addr, exc)

    def send(self, msg, addr) -> bytes:
        data = msg.pack(self.mav)
        self.sendto(data, addr)
        return data

    def datagrams_pending(self):
        """Yield (messages, addr) per pending datagram."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            self.datagrams += 1
            yield self.parse(data), addr

    def parse(self, data: bytes) -> list:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        errors = mav.total_receive_errors
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:                  # garbage must never stop the vehicle
            msgs = []
            self.bad_frames += 1
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.bad_frames += len(msgs) - len(good) + mav.total_receive_errors - errors
        if mav.buf_len() > 0:
            self.bad_frames += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        return good
