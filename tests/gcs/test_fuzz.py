"""Fuzz: 100 000 random datagrams and 100 000 CRC-valid MAVLink 2 frames with random payloads,
to the ground-station port and to the HIL port, while the vehicle hovers; afterwards it is
still where it was, the heartbeat still runs at 1 Hz +- 10 % and a command round trip works."""

from __future__ import annotations

import math
import random
import socket
import struct
import time

import pytest
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import all as mavlink

from .sim import Sim

M = mavlink
INSTANCE = 8
HOLD_CUSTOM_MODE = 4 << 16 | 3 << 24        # PX4 AUTO.LOITER (main 4, sub-mode 3)
N_RANDOM = 100_000
N_FRAMES = 100_000
RATE_PER_S = 40_000          # both kinds to both targets, paced so the receivers do the work


def random_datagram(rng: random.Random) -> bytes:
    n = rng.choice((1, 2, 8, 12, 20, 40, 100, 280))
    data = bytearray(rng.randbytes(rng.randint(1, n)))
    if rng.random() < 0.3:
        data[0] = 0xFD if rng.random() < 0.7 else 0xFE        # looks like a start marker
    return bytes(data)


def random_frame(rng: random.Random, ids, avoid_sysid: int) -> bytes:
    """A MAVLink 2 frame with a good CRC, a known message id and random payload bytes."""
    msgid = rng.choice(ids)
    cls = mavlink.mavlink_map[msgid]
    length = rng.randint(1, cls.unpacker.size)
    sysid = rng.randrange(256)
    if sysid == avoid_sysid:
        sysid = 200
    header = bytes([0xFD, length, 0, 0, rng.randrange(256), sysid, rng.randrange(256),
                    msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    payload = rng.randbytes(length)
    crc = mcrf4xx(bytes([cls.crc_extra]), mcrf4xx(header[1:] + payload, 0xFFFF))
    return header + payload + struct.pack("<H", crc)


def heartbeat_intervals(g, n: int = 7) -> list[float]:
    times = []
    while len(times) < n:
        hb = g.recv("HEARTBEAT", 3.0)
        assert hb is not None
        times.append(time.monotonic())
    return [b - a for a, b in zip(times, times[1:])]


@pytest.mark.slow
def test_fuzzed_ports_keep_the_vehicle_flying_and_answering(tmp_path):
    rng = random.Random(2024)
    with Sim(tmp_path, INSTANCE) as sim:
        g = sim.gcs()
        assert g.recv("HEARTBEAT", 10.0)
        g.mav.param_set_send(sim.sysid, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32)
        assert g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
        assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                         math.nan).result == M.MAV_RESULT_ACCEPTED
        hover = g.wait(lambda p: abs(p.relative_alt - 3000) < 150, 60.0, "GLOBAL_POSITION_INT")
        assert hover is not None, sim.logs()
        # the takeoff's end (Takeoff -> Hold) sends a heartbeat at once: before the fuzz, so
        # the heartbeat intervals measured after it are the 1 Hz stream's alone
        assert g.wait(lambda m: m.custom_mode == HOLD_CUSTOM_MODE, 60.0, "HEARTBEAT"), \
            sim.logs()

        targets = [("127.0.0.1", sim.api_local), ("127.0.0.1", sim.hil_port)]
        hil_ap = sim.autopilot_hil_port()
        if hil_ap:                   # the autopilot's own HIL socket is reachable too
            targets.append(("127.0.0.1", hil_ap))
        ids = sorted(mavlink.mavlink_map)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 0
        t0 = time.monotonic()
        for k in range(N_RANDOM + N_FRAMES):
            data = random_datagram(rng) if k % 2 == 0 else random_frame(rng, ids, sim.sysid)
            for target in targets:
                s.sendto(data, target)
                sent += 1
            if k % 2000 == 0:
                g.beat()             # the ground station stays alive meanwhile
                lag = k * len(targets) / RATE_PER_S - (time.monotonic() - t0)
                if lag > 0:
                    time.sleep(lag)
        fuzz_s = time.monotonic() - t0
        s.close()
        assert sim.alive(), sim.logs()

        g.drain(0.5)
        intervals = heartbeat_intervals(g)
        mean = sum(intervals) / len(intervals)
        assert mean == pytest.approx(1.0, rel=0.10), intervals
        assert all(0.8 < dt < 1.2 for dt in intervals), intervals
        assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                         ).result == M.MAV_RESULT_ACCEPTED
        assert g.recv("AUTOPILOT_VERSION", 3.0) is not None
        pos = g.recv("GLOBAL_POSITION_INT", 3.0)
        assert abs(pos.relative_alt - 3000) < 300, pos          # still hovering
        hb = g.recv("HEARTBEAT", 3.0)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        g.mav.param_request_read_send(sim.sysid, 1, b"QS_RX_BAD", -1)
        bad = g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "QS_RX_BAD")
        bad_frames = struct.unpack("<i", struct.pack("<f", bad.param_value))[0]
        print(f"fuzz: {sent} datagrams in {fuzz_s:.1f} s; the autopilot counted "
              f"{bad_frames} bad frames; heartbeat intervals {[round(x, 3) for x in intervals]}")
        assert bad_frames > N_RANDOM // 4          # it really parsed (and refused) them
        g.close()
