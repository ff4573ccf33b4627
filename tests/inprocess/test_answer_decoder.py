"""The plant's fast decoder of HIL_ACTUATOR_CONTROLS gives what pymavlink gives, or steps aside.

(The per-frame answer's decode was the largest MAVLink cost of the in-process frame.)
"""

from __future__ import annotations

import random

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.memwire import MemoryWire
from sitl.link import AnswerDecoder, UdpLink

FIELDS = ("time_usec", "controls", "flags", "mode")


def _reference(data: bytes):
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    return mav.parse_buffer(data) or []


def test_it_decodes_every_answer_as_pymavlink_does():
    rng = random.Random(3)
    dec = AnswerDecoder()
    sender = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    for k in range(300):
        # zeros at the end exercise MAVLink 2's payload truncation (pymavlink truncates)
        controls = [rng.choice((0.0, rng.uniform(-1, 1))) for _ in range(16)]
        data = sender.hil_actuator_controls_encode(rng.randrange(2 ** 64), controls,
                                                   rng.choice((0, 129)),
                                                   rng.choice((0, 1))).pack(sender)
        ours = dec.decode(data)
        (theirs,) = _reference(data)
        assert ours is not None
        for name in FIELDS:
            assert getattr(ours, name) == getattr(theirs, name), (k, name)
        assert ours.get_type() == theirs.get_type() == "HIL_ACTUATOR_CONTROLS"
        assert (ours.get_srcSystem(), ours.get_srcComponent()) == (7, 1)


def test_anything_else_goes_to_pymavlink_and_bad_frames_are_counted():
    dec = AnswerDecoder()
    m = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    answer = m.hil_actuator_controls_encode(5, [0.5] * 16, 129, 1).pack(m)
    heartbeat = m.heartbeat_encode(2, 12, 0, 0, 3).pack(m)
    corrupt = answer[:-1] + bytes([answer[-1] ^ 0xFF])
    assert dec.decode(heartbeat) is None
    assert dec.decode(answer + heartbeat) is None         # two frames: not ours alone
    assert dec.decode(corrupt) is None
    assert dec.decode(answer[:-3]) is None                # truncated
    link = UdpLink("", 0, 1, 25, transport=MemoryWire().port(("127.0.0.1", 1)))
    assert [x.get_type() for x in link.parse(answer + heartbeat)] == [
        "HIL_ACTUATOR_CONTROLS", "HEARTBEAT"]
    assert link.parse(corrupt) == [] and link.counters.bad_frames == 1
