"""The ground-station links: one bound UDP socket each, PX4 SITL's ports.

=========  ======================  ====================  ===========================
link       local (bound) port      sends to              for
=========  ======================  ====================  ===========================
``gcs``    127.0.0.1:18570+i       127.0.0.1:14550       QGroundControl, MAVProxy
``api``    127.0.0.1:14580+i       127.0.0.1:14540+i     MAVSDK, pymavlink scripts
=========  ======================  ====================  ===========================

Besides its default remote, a link answers every peer that sends it a valid
MAVLink message (so several ground stations, or a script connecting with
``udpout:127.0.0.1:18570``, are served at once); a peer silent for
:data:`PEER_TIMEOUT_S` is forgotten.

Receiving: each datagram is parsed on its own (garbage never corrupts the
next datagram); frames that do not parse, fail their CRC, carry a message id
we cannot check (no CRC extra: never delivered), or fail signing are dropped
and counted.  At most :attr:`GcsLink.budget` datagrams are taken per loop
turn, so a flood from the ground can never starve the control loop: the
rest waits in the kernel's buffer (and what overflows it is lost there).
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import all as mavlink

from ..mavlink_io import DatagramTransport, UdpTransport, parse_datagram

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 30.0
MAX_PEERS = 16


class _Sink:
    def write(self, _data):
        return 0


def new_mav(system_id: int, component_id: int):
    mav = mavlink.MAVLink(_Sink(), srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


class LinkCounters:
    def __init__(self):
        self.datagrams = 0
        self.messages = 0
        self.bad_frames = 0         # garbage, bad CRC, truncated
        self.unknown_ids = 0        # framed, but a message id we cannot CRC-check
        self.signing_rejected = 0
        self.sent = 0
        self.send_errors = 0
        self.deferred = 0           # loop turns that left datagrams for the next turn


class GcsLink:
    def __init__(self, index: int, kind: str, bind_host: str, local_port: int, remote,
                 system_id: int, component_id: int, clock, verifier=None, tlog=None,
                 budget: int = 64, transport: DatagramTransport | None = None):
        """``transport``: the datagrams' wire (default a UDP socket bound to
        ``bind_host:local_port``; the in-process loop passes a memory one)."""
        self.index = index
        self.kind = kind
        self.clock = clock
        if transport is None:
            try:
                transport = UdpTransport(bind_host, local_port, f"the {kind} link to UDP")
            except OSError as exc:
                raise OSError(f"{exc} (another autopilot with this --instance running?)"
                              ) from None
        self.transport = transport
        self.address = transport.address
        self.remote = tuple(remote) if remote else None
        self.peers: dict[tuple, float] = {}
        self.rx = new_mav(system_id, component_id)          # framing only, never keyed
        self.tx = new_mav(system_id, component_id)
        self.relay = new_mav(system_id, component_id)       # re-signs what we route
        self.verifier = verifier
        if verifier is not None:
            verifier.sign_outgoing(self.tx, index)
            verifier.sign_outgoing(self.relay, index)
        self.tlog = tlog
        self.budget = budget
        self.counters = LinkCounters()

    def fileno(self) -> int:
        """The UDP socket's descriptor (the process's select loop; UDP transport only)."""
        return self.transport.fileno()

    def close(self) -> None:
        self.transport.close()

    # --- receiving -------------------------------------------------------------------------
    def datagrams_pending(self):
        """Yield (messages, addr) for at most ``budget`` pending datagrams."""
        recv = self.transport.recv
        for _ in range(self.budget):
            got = recv()
            if got is None:
                return
            data, addr = got
            self.counters.datagrams += 1
            msgs = self.parse(data)
            if msgs:
                self._heard(addr)
            yield msgs, addr
        self.counters.deferred += 1

    def parse(self, data: bytes) -> list:
        msgs, bad = parse_datagram(self.rx, data)
        c = self.counters
        c.bad_frames += bad
        good = []
        for m in msgs:
            kind = m.get_type()
            if self.tlog is not None:
                self.tlog.write(bytes(m.get_msgbuf()))
            if kind.startswith("UNKNOWN_"):
                c.unknown_ids += 1
                continue
            if self.verifier is not None and self.verifier.check(m) is not None:
                c.signing_rejected += 1
                continue
            good.append(m)
        c.messages += len(good)
        return good

    def _heard(self, addr) -> None:
        if addr == self.remote:
            return
        if addr not in self.peers and len(self.peers) >= MAX_PEERS:
            del self.peers[min(self.peers, key=self.peers.get)]
        self.peers[addr] = self.clock()

    # --- sending ---------------------------------------------------------------------------
    def destinations(self) -> list:
        now = self.clock()
        for addr in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT_S]:
            del self.peers[addr]
        out = list(self.peers)
        if self.remote is not None:
            out.append(self.remote)
        return out

    def send(self, msg, addr=None) -> None:
        """Pack ``msg`` as ours (signed when signing is on) and send it to ``addr`` or to
        every peer of the link."""
        self.send_bytes(msg.pack(self.tx), addr)

    def forward(self, msg, addr=None) -> None:
        """Send a message routed from another link: its bytes unchanged; re-packed under
        its own source ids (and signed) when signing is on and the frame is unsigned, or
        when it is one of the HIL link's decoded records, which keep no bytes."""
        data = msg.get_msgbuf() if hasattr(msg, "get_msgbuf") else None
        if data is None or (self.verifier is not None and not (
                data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & mavlink.MAVLINK_IFLAG_SIGNED)):
            from .router import as_pymavlink
            pm = as_pymavlink(msg)
            self.relay.srcSystem = msg.get_srcSystem()
            self.relay.srcComponent = msg.get_srcComponent()
            data = pm.pack(self.relay)
        self.send_bytes(bytes(data), addr)

    def send_bytes(self, data: bytes, addr=None) -> None:
        targets = [addr] if addr is not None else self.destinations()
        if not targets:
            return
        if self.tlog is not None:
            self.tlog.write(data)
        for target in targets:
            try:
                self.transport.sendto(data, target)
                self.counters.sent += 1
            except OSError as exc:
                self.counters.send_errors += 1
                log.debug("send to %s: %s", target, exc)

    def refresh_signing(self) -> None:
        if self.verifier is not None:
            self.verifier.refresh(self.tx)
            self.verifier.refresh(self.relay)
