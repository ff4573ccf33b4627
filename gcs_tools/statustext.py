"""STATUSTEXT chunks joined into whole texts (MAVLink 2's ``id`` / ``chunk_seq``).

A text longer than the 50-character field is sent as chunks with one non-zero
``id`` and ``chunk_seq`` 0, 1, ...; the last chunk is the first one shorter
than 50 characters (an empty one ends an exact multiple).  ``id == 0`` is a
text of one message.  A chunk series interrupted by a new ``id`` (a lost last
chunk) is given out as it stands, marked with "...", so nothing is lost.
"""

from __future__ import annotations

from .link import decode_text

FIELD_LEN = 50


class StatusTextJoiner:
    """Feed every STATUSTEXT; get (severity, text) back when a text is whole."""

    def __init__(self):
        self._pending: dict[int, tuple[int, int, list[str]]] = {}   # src -> (id, sev, parts)

    def feed(self, m) -> list[tuple[int, str]]:
        text = decode_text(m.text)
        sid = int(getattr(m, "id", 0) or 0)
        src = m.get_srcSystem() * 256 + m.get_srcComponent()
        out = []
        pending = self._pending.get(src)
        if pending is not None and pending[0] != sid:
            del self._pending[src]
            out.append((pending[1], "".join(pending[2]) + "..."))
        if sid == 0:
            return out + [(m.severity, text)]
        if pending is None or pending[0] != sid:
            pending = (sid, m.severity, [])
            self._pending[src] = pending
        pending[2].append(text)
        if len(text) < FIELD_LEN:
            del self._pending[src]
            out.append((pending[1], "".join(pending[2])))
        return out
