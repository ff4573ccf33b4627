"""The autopilot's HIL hot-path codec (autopilot.mavlink_io): the fast frame decoder
and the actuator packer agree with pymavlink, field for field, and bad bytes are
counted, never passed on."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import all as mavlink

from autopilot.mavlink_io import ActuatorPacker, MavSocket


def pymavlink_decode(data: bytes):
    mav = mavlink.MAVLink(None)
    msgs = mav.parse_buffer(data) or []
    return msgs, mav.total_receive_errors


def test_actuator_frame_decodes_to_what_pymavlink_encodes():
    sock = MavSocket("127.0.0.1", 0, 3, 1)
    ref = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    try:
        packer = ActuatorPacker(sock)
        assert packer.fast
        controls = [0.35, 0.36, 0.0, 1.0] + [0.0] * 12
        sock.mav.seq = ref.seq = 255
        for mode in (mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0):
            data = packer.pack(123456789012, controls, mode, 1)
            want = ref.hil_actuator_controls_encode(123456789012, controls, mode, 1).pack(ref)
            ref.seq = (ref.seq + 1) % 256
            (got,), errors = pymavlink_decode(data)
            (exp,), _ = pymavlink_decode(want)
            assert errors == 0 and got.get_type() == "HIL_ACTUATOR_CONTROLS"
            assert (got.time_usec, got.mode, got.flags, got.get_seq()) == \
                (exp.time_usec, exp.mode, exp.flags, exp.get_seq())
            assert [float(c) for c in got.controls] == [float(c) for c in exp.controls]
            assert (got.get_srcSystem(), got.get_srcComponent()) == (3, 1)
        assert sock.mav.seq == 1                        # shared counter, wrapped
    finally:
        sock.close()


def test_frame_decoder_matches_pymavlink_and_counts_a_bad_crc():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    msgs = [mav.raw_rpm_encode(2, 3448.5),
            mav.odometry_encode(4000, 1, 12, 1.0, -2.0, -3.0, [1.0, 0, 0, 0], 0.5, 0, 0,
                                0.1, 0, 0, [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20,
                                0, 1, 100),
            mav.hil_sensor_encode(4000, 0.1, 0, -9.81, 0, 0, 0.01, 0.2, 0, 0.4, 1013.0, 0,
                                  0.1, 20.0, 0x1FFF)]
    frames = [m.pack(mav) for m in msgs]
    sock = MavSocket("127.0.0.1", 0, 1, 1)
    try:
        sock.use_frame_decoder()
        out = sock.decode(b"".join(frames))
        assert [m.get_type() for m in out] == ["RAW_RPM", "ODOMETRY", "HIL_SENSOR"]
        ref, _ = pymavlink_decode(b"".join(frames))
        for fast, slow in zip(out, ref):
            for name in slow.fieldnames:
                a, b = getattr(fast, name), getattr(slow, name)
                a, b = (list(a), b) if isinstance(b, list) else ([a], [b])
                assert len(a) == len(b) and all(
                    x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b)), name
        bad = bytearray(frames[1])
        bad[15] ^= 0xFF                                  # the ODOMETRY payload, CRC now wrong
        out = sock.decode(frames[0] + bytes(bad) + frames[2])
        assert [m.get_type() for m in out] == ["RAW_RPM", "HIL_SENSOR"]
        assert sock.bad_frames == 1
    finally:
        sock.close()
