"""A telemetry log (``.tlog``) of every MAVLink packet exchanged with ground stations.

The format pymavlink, ``mavlogdump.py`` and MAVExplorer read: before each
packet, its wall-clock time as an 8-byte big-endian count of microseconds
since 1970.  One record per MAVLink packet, in both directions, as the bytes
went over the wire (signed frames with their signature).  Datagrams that do
not frame as MAVLink at all are not packets and are only counted: writing
them would break the record structure a reader relies on.
"""

from __future__ import annotations

import logging
import struct
import time
from pathlib import Path

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")


class Tlog:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb", buffering=1 << 16)
        self.packets = 0

    def write(self, packet: bytes, t_s: float | None = None) -> None:
        if self._f is None:
            return
        t = time.time() if t_s is None else t_s
        self._f.write(_STAMP.pack(int(t * 1e6)) + packet)
        self.packets += 1

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
            except OSError as exc:
                log.warning("tlog %s: %s", self.path, exc)

    def close(self) -> None:
        if self._f is not None:
            self.flush()
            self._f.close()
            self._f = None
