"""The plant's frame packer (sitl.link.FramePacker): the bytes it writes without
pymavlink message objects decode, through pymavlink's own parser, to exactly the
fields pymavlink's ``<name>_encode`` gives, CRC and sequence included."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import all as mavlink

from sitl.link import FramePacker
from sitl.server import FRAME_MESSAGES

NAN21 = [math.nan] + [0.25] * 20

# Arguments of each <name>_encode, extension fields included, with every field non-zero
# where it can be so that a swapped or dropped field shows.
ARGS = {
    "RAW_RPM": (3, 3448.25),
    "ESC_TELEMETRY_1_TO_4": ((1, 2, 3, 4), (446, 447, 448, 449), (180, 181, 182, 183),
                             (5, 6, 7, 8), (3448, 3449, 3450, 3451), (9, 10, 11, 12)),
    "ODOMETRY": (123456789, 1, 12, 1.5, -2.25, -10.125, (0.9, 0.1, -0.2, 0.3), 0.5, -0.75,
                 0.125, 0.01, -0.02, 0.03, NAN21, NAN21, 7, 1, 100),
    "HIL_GPS": (123456789, 3, 502885000, 186773000, 230000, 80, 120, 150, 100, -50, 20,
                9000, 12, 1, 4500),
    "HIL_STATE_QUATERNION": (123456789, (0.9, 0.1, -0.2, 0.3), 0.1, -0.2, 0.3, 502885000,
                             186773000, 230000, 100, -200, 300, 500, 510, -10, 20, -1000),
    "BATTERY_STATUS": (0, 1, 1, 32767, [12600] + [65535] * 9, 1000, 10, -1, 99, 3600, 1,
                       (1, 2, 3, 4), 1, 2),
    "HEARTBEAT": (2, 8, 4, 5, 4, 3),
    "HIL_SENSOR": (123456789, 0.1, -0.2, -9.81, 0.01, -0.02, 0.03, 0.2, -0.1, 0.4, 1013.25,
                   0.0, 230.5, 20.0, 0x1FFF, 0),
}


def decode(data: bytes):
    mav = mavlink.MAVLink(None)
    msgs = mav.parse_buffer(data)
    assert msgs is not None and len(msgs) == 1 and mav.total_receive_errors == 0
    return msgs[0]


def fields(msg) -> dict:
    out = {}
    for name in msg.fieldnames:
        v = getattr(msg, name)
        out[name] = [float(x) if isinstance(x, float) else x for x in v] \
            if isinstance(v, (list, tuple)) else v
    return out


def same(a: dict, b: dict) -> bool:
    """Field-wise equality with NaN equal to NaN."""
    def eq(x, y):
        if isinstance(x, list):
            return len(x) == len(y) and all(eq(p, q) for p, q in zip(x, y))
        return (isinstance(x, float) and math.isnan(x) and math.isnan(y)) or x == y
    return a.keys() == b.keys() and all(eq(a[k], b[k]) for k in a)


@pytest.mark.parametrize("name", FRAME_MESSAGES)
def test_packed_frame_decodes_to_what_pymavlink_encodes(name):
    assert set(ARGS) == set(FRAME_MESSAGES)
    ours = mavlink.MAVLink(None, srcSystem=3, srcComponent=25)
    ref = mavlink.MAVLink(None, srcSystem=3, srcComponent=25)
    ours.seq = ref.seq = 254
    encode = FramePacker(ours).encoder(name)
    for _ in range(3):                              # the sequence wraps 254, 255, 0
        data = encode(*ARGS[name])
        expected = getattr(ref, f"{name.lower()}_encode")(*ARGS[name]).pack(ref)
        ref.seq = (ref.seq + 1) % 256               # as MAVLink.send does after pack
        got, want = decode(data), decode(expected)
        assert got.get_type() == name
        assert same(fields(got), fields(want))
        assert (got.get_seq(), got.get_srcSystem(), got.get_srcComponent()) == \
            (want.get_seq(), 3, 25)
        # a full payload, never truncated: MAVLink 2 header + payload + CRC
        assert len(data) == 12 + type(want).unpacker.size
    assert ours.seq == ref.seq == 1


def test_omitted_extension_fields_take_pymavlink_defaults():
    mav = mavlink.MAVLink(None)
    hb = decode(FramePacker(mav).encoder("HEARTBEAT")(2, 8, 4, 5, 4))
    assert hb.mavlink_version == 3                  # heartbeat_encode's default
    gps = decode(FramePacker(mav).encoder("HIL_GPS")(*ARGS["HIL_GPS"][:13]))
    assert (gps.id, gps.yaw, gps.satellites_visible) == (0, 0, 12)


def test_text_messages_are_left_to_pymavlink():
    with pytest.raises(ValueError, match="STATUSTEXT has text fields"):
        FramePacker(mavlink.MAVLink(None)).encoder("STATUSTEXT")


def test_a_corrupted_packed_frame_fails_pymavlink_crc():
    data = bytearray(FramePacker(mavlink.MAVLink(None)).encoder("HIL_SENSOR")(
        *ARGS["HIL_SENSOR"]))
    data[20] ^= 0x01
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(bytes(data)) or []
    assert [m.get_type() for m in msgs] in ([], ["BAD_DATA"])
    assert mav.total_receive_errors >= 1
