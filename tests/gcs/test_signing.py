"""MAVLink 2 signing against ``quadsitl up --lockstep ... --signing-key FILE``."""

from __future__ import annotations

import hashlib
import time

import pytest
from pymavlink.dialects.v20 import all as mavlink

from .sim import Sim

M = mavlink
INSTANCE = 7
PASSPHRASE = "quadsitl signing test"
EPOCH_2015_S = 1420070400


def now_ts() -> int:
    return int((time.time() - EPOCH_2015_S) * 1e5)


def read_counter(g, name: str):
    g.mav.param_request_read_send(g.target, 1, name.encode(), -1)
    p = g.recv("PARAM_VALUE", 3.0, lambda v: v.param_id == name)
    import struct
    return struct.unpack("<i", struct.pack("<f", p.param_value))[0]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("signing")
    keyfile = d / "key.txt"
    keyfile.write_text(PASSPHRASE + "\n")
    with Sim(d, INSTANCE, "--signing-key", str(keyfile), signing_key=KEY) as s:
        yield s


KEY = hashlib.sha256(PASSPHRASE.encode()).digest()


def signed_gcs(sim):
    g = sim.gcs()
    g.m.setup_signing(KEY, sign_outgoing=True, link_id=3, initial_timestamp=now_ts())
    return g


def test_unsigned_command_is_rejected_and_telemetry_is_signed(sim):
    g = sim.gcs()
    try:
        hb = g.recv("HEARTBEAT", 10.0)
        assert hb is not None
        assert hb.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED      # the vehicle signs
        g.mav.command_long_send(sim.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert g.recv("COMMAND_ACK", 2.0) is None              # unsigned: dropped
        g.mav.param_request_read_send(sim.sysid, 1, b"QS_RX_SIGREJ", -1)
        assert g.recv("PARAM_VALUE", 2.0) is None
    finally:
        g.close()


def test_signed_command_and_counters(sim):
    g = signed_gcs(sim)
    try:
        hb = g.recv("HEARTBEAT", 10.0)
        assert hb is not None and hb._signed                   # verified with our key
        assert g.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        rejected = read_counter(g, "QS_RX_SIGREJ")
        assert rejected >= 2                                    # the unsigned test's frames
        raw = g.mav.radio_status_encode(200, 190, 80, 5, 5, 0, 0).pack(
            mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
        g.m.write(raw)                                          # unsigned RADIO_STATUS: taken
        cmd = g.mav.command_long_encode(sim.sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        unsigned = cmd.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
        g.m.write(unsigned)
        time.sleep(0.3)
        assert read_counter(g, "QS_RX_SIGREJ") == rejected + 1
        # the plant's (unsigned) answers are routed back signed: this pymavlink accepts
        # only frames signed with the key
        g.mav.param_request_read_send(sim.sysid, 25, b"SIM_WIND_SPD", -1)
        p = g.recv("PARAM_VALUE", 3.0, lambda v: v.param_id == "SIM_WIND_SPD", comp=25)
        assert p is not None and p._signed
    finally:
        g.close()


def test_replayed_frame_is_rejected(sim):
    g = signed_gcs(sim)
    try:
        assert g.recv("HEARTBEAT", 10.0)
        frame = g.mav.command_long_encode(sim.sysid, 1, 31998, 0, 0, 0, 0, 0, 0, 0, 0).pack(g.mav)
        g.m.write(frame)
        assert g.recv("COMMAND_ACK", 3.0, lambda a: a.command == 31998) is not None
        g.m.write(frame)                                        # the same bytes again
        assert g.recv("COMMAND_ACK", 1.5, lambda a: a.command == 31998) is None
    finally:
        g.close()


def test_forged_future_timestamp_does_not_lock_out_the_ground_station(sim):
    g = signed_gcs(sim)
    try:
        assert g.recv("HEARTBEAT", 10.0)
        assert g.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        forger = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        forger.signing.secret_key = b"\x13" * 32           # not the key
        forger.signing.link_id = 3                          # the real GCS's stream ...
        forger.signing.sign_outgoing = True
        forger.signing.timestamp = now_ts() + 10 ** 12      # ... far in the future
        for _ in range(5):
            g.m.write(forger.command_long_encode(sim.sysid, 1, 31997, 0, 0, 0, 0, 0, 0, 0, 0)
                      .pack(forger))
        assert g.recv("COMMAND_ACK", 1.0, lambda a: a.command == 31997) is None
        for _ in range(3):                                  # the real one still gets through
            assert g.command(31999, retries=1).result == M.MAV_RESULT_UNSUPPORTED
    finally:
        g.close()
