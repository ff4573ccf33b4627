"""STATUSTEXT chunks joined (gcs_tools.statustext), with the autopilot's own chunker."""

from __future__ import annotations

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.statustext import StatusTextJoiner

ENC = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def wire(text: bytes, sid: int, seq: int, severity: int = 4):
    """A STATUSTEXT as it arrives: packed and parsed again."""
    m = ENC.statustext_encode(severity, text, sid, seq)
    dec = mavlink.MAVLink(None)
    return dec.parse_char(m.pack(ENC))


def chunks(text: str, sid: int):
    data = text.encode()
    parts = [data[k:k + 50] for k in range(0, len(data), 50)]
    if len(parts[-1]) == 50:
        parts.append(b"")
    return [wire(p, sid, seq) for seq, p in enumerate(parts)]


def test_long_texts_come_out_whole_short_ones_at_once():
    j = StatusTextJoiner()
    long_text = ("Armed without a ground station link: the datalink failsafe "
                 "(NAV_DLL_ACT return) watches a ground station from its first heartbeat")
    out = []
    for m in chunks(long_text, 7):
        out += j.feed(m)
    assert out == [(4, long_text)]
    exact = "x" * 100                               # an exact multiple: an empty last chunk
    out = []
    for m in chunks(exact, 8):
        out += j.feed(m)
    assert out == [(4, exact)]
    assert j.feed(wire(b"Armed", 0, 0, 6)) == [(6, "Armed")]


def test_a_lost_last_chunk_is_given_out_marked():
    j = StatusTextJoiner()
    first = chunks("y" * 80, 9)[0]                   # only the first of two chunks arrives
    assert j.feed(first) == []
    out = j.feed(wire(b"next", 10, 0))
    assert out == [(4, "y" * 50 + "..."), (4, "next")]
