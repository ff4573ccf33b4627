"""An in-memory datagram wire: what loopback UDP is to the two processes, in one process.

A :class:`MemoryWire` holds ports, each with an address (the (host, port) pair
the same endpoint binds over UDP) and a queue of datagrams.  ``sendto`` appends
the bytes, unchanged, to the queue of the port bound at the destination address;
``recv`` takes the oldest one with its sender's address.  Datagram boundaries
are kept, so the links above parse each datagram on its own exactly as they do
a UDP one.  A datagram for an address where no port is bound is dropped and
counted (:attr:`MemoryWire.undelivered`), as loopback drops one for a closed
port; a closed port drops what arrives.

A :class:`MemoryPort` has the members of the plant's and the autopilot's
``DatagramTransport`` protocols (``sitl.link``, ``autopilot.mavlink_io``;
the two packages share no code, so each declares its own): ``address``,
``sendto``, ``recv``, ``close``.  It has no ``fileno``: nothing waits on it.
The loop that owns the wire (:mod:`gcs_tools.inprocess`) decides who reads
next, so there are no threads, no sockets and no sleeps.
"""

from __future__ import annotations

from collections import deque


class MemoryPort:
    """One endpoint of a :class:`MemoryWire` (a DatagramTransport)."""

    def __init__(self, wire: "MemoryWire", address: tuple):
        self.wire = wire
        self.address = address
        self.inbox: deque = deque()
        self.closed = False
        self.sent = 0
        self.received = 0

    def sendto(self, data: bytes, addr: tuple) -> None:
        if self.closed:
            raise OSError(f"memory port {self.address} is closed")
        self.sent += 1
        self.wire.deliver(bytes(data), self.address, tuple(addr))

    def recv(self) -> tuple[bytes, tuple] | None:
        if not self.inbox:
            return None
        self.received += 1
        return self.inbox.popleft()

    def pending(self) -> int:
        return len(self.inbox)

    def close(self) -> None:
        self.closed = True
        self.inbox.clear()


class MemoryWire:
    """Ports by address; datagrams delivered in the order they are sent."""

    def __init__(self):
        self.ports: dict[tuple, MemoryPort] = {}
        self.undelivered = 0

    def port(self, address: tuple) -> MemoryPort:
        """Bind a new port at ``address`` (host, port); an address is bound once."""
        address = tuple(address)
        if address in self.ports:
            raise OSError(f"memory address {address[0]}:{address[1]} already bound")
        port = self.ports[address] = MemoryPort(self, address)
        return port

    def deliver(self, data: bytes, sender: tuple, addr: tuple) -> None:
        port = self.ports.get(addr)
        if port is None or port.closed:
            self.undelivered += 1
            return
        port.inbox.append((data, sender))
