"""Where a service's answers go: the small interface every service writes to.

Services never touch sockets.  They hand pymavlink message objects to an
outbox with an address class:

- ``reply(src, msg)``: back to the peer (link and UDP address) a request came from;
- ``link_broadcast(link, msg)``: to every peer of one ground-station link
  (telemetry streams, whose rates are per link as in PX4);
- ``broadcast(msg)``: to every peer of every ground-station link;
- ``statustext(severity, text)``: a STATUSTEXT broadcast (split into chunks
  above 50 characters);
- ``to_plant(msg)``: to the plant's component over the HIL link.

:class:`RecordingOutbox` keeps everything in a list, for the unit tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Source:
    """Who sent a message: link index, UDP address, MAVLink system and component."""
    link: int
    addr: tuple
    sysid: int
    compid: int


@dataclass
class RecordingOutbox:
    sent: list = field(default_factory=list)     # (how, to, msg)

    def reply(self, src, msg) -> None:
        self.sent.append(("reply", src, msg))

    def link_broadcast(self, link, msg) -> None:
        self.sent.append(("link", link, msg))

    def broadcast(self, msg) -> None:
        self.sent.append(("all", None, msg))

    def statustext(self, severity: int, text: str) -> None:
        self.sent.append(("text", severity, text))

    def to_plant(self, msg) -> None:
        self.sent.append(("plant", None, msg))

    def of_type(self, kind: str) -> list:
        return [m for how, _, m in self.sent if how != "text" and m.get_type() == kind]

    def texts(self) -> list[str]:
        return [m for how, _, m in self.sent if how == "text"]

    def clear(self) -> None:
        self.sent.clear()
