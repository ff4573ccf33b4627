"""Simulated seconds per wall second of the plant process in lockstep (issue 3).

Starts ``python -m sitl --lockstep`` as a real process (airborne at the hover trim by
default, 1 kHz physics, 250 Hz frames) and answers every sensor frame at once from a
minimal responder: it reads only the frame's last message (HIL_SENSOR) from the raw
datagram and sends a pre-packed HIL_ACTUATOR_CONTROLS with that ``time_usec``, so the
figure is the plant's plus the loopback exchange, not a responder's parsing.  The
plant polls for the answer for up to 2 ms before it blocks (its default ``--spin-us``);
the responder either blocks in ``recv`` like an ordinary autopilot or busy-polls.

Then it times the plant's own per-frame work in this process (the same Plant and
PlantServer objects, no socket): frame() + sensor encode, and commands + physics +
truth log, to separate the plant from the link.

    python benchmarks/plant_lockstep.py [--duration 20] [--ground]
"""

from __future__ import annotations

import argparse
import socket
import struct
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

HIL_SENSOR_ID = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
ACT = mavlink.MAVLink_hil_actuator_controls_message


def actuator_packer(controls, system_id: int = 1, component_id: int = 1):
    """time_usec -> HIL_ACTUATOR_CONTROLS frame bytes (MAVLink 2, packed by hand)."""
    head = struct.Struct("<BBBBBBBBBB")
    # wire order: time_usec u64, flags u64, controls f32[16], mode u8
    body = struct.Struct("<QQ16fB")
    tail = list(controls) + [0.0] * (16 - len(controls))
    seq = [0]

    def pack(t_us: int) -> bytes:
        payload = body.pack(t_us, 1, *tail, mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        h = head.pack(0xFD, len(payload), 0, 0, seq[0] & 0xFF, system_id, component_id,
                      ACT.id & 0xFF, (ACT.id >> 8) & 0xFF, ACT.id >> 16)
        seq[0] += 1
        crc = mavlink.x25crc(h[1:] + payload + bytes([ACT.crc_extra])).crc
        return h + payload + struct.pack("<H", crc)
    return pack


def last_hil_sensor_time(data: bytes) -> int | None:
    """time_usec of the datagram's last frame if it is a HIL_SENSOR (MAVLink 2)."""
    i, last = 0, None
    n = len(data)
    while i + 12 <= n and data[i] == 0xFD:
        length = data[i + 1]
        size = 12 + length + (13 if data[i + 2] & 1 else 0)
        last = i
        i += size
    if last is None:
        return None
    msgid = data[last + 7] | data[last + 8] << 8 | data[last + 9] << 16
    if msgid != HIL_SENSOR_ID:
        return None
    payload = data[last + 10:last + 18].ljust(8, b"\0")      # MAVLink 2 zero truncation
    return int.from_bytes(payload, "little")


def run_process(duration_s: float, ground: bool, controls, spin: bool) -> tuple[float, int]:
    """(wall seconds from the first frame to the plant's exit, frames answered).

    The plant is :class:`gcs_tools.testing.SitlPlant` on an instance of its own; the
    responder speaks as its autopilot (system 1+N, component 1).  ``spin``: the responder
    polls its socket without blocking, so its CPU never idles and wakes at once (on this
    VM a blocked process takes ~0.1 ms to wake up per datagram); otherwise it blocks in
    recv like an ordinary autopilot.
    """
    from gcs_tools.testing import SitlPlant
    initial = None if ground else {"position_ned_m": [0.0, 0.0, -10.0], "airborne": True}
    with tempfile.TemporaryDirectory() as tmp:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        try:
            with SitlPlant(tmp, initial_state=initial,
                           plant_args=("--duration", duration_s)) as sp:
                plant = ("127.0.0.1", sp.port)
                mav = mavlink.MAVLink(None, srcSystem=sp.system_id, srcComponent=1)
                hello = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0).pack(mav)
                pack = actuator_packer(controls, system_id=sp.system_id)
                if spin:
                    sock.setblocking(False)
                else:
                    sock.settimeout(0.2)
                frames, t0, idle_since = 0, None, time.monotonic()
                while True:
                    try:
                        data = sock.recv(65535)
                    except (socket.timeout, BlockingIOError):
                        if spin and time.monotonic() - idle_since < 0.2:
                            continue
                        if not sp.running():
                            break
                        sock.sendto(hello, plant)
                        idle_since = time.monotonic()
                        continue
                    idle_since = time.monotonic() if spin else 0.0
                    t_us = last_hil_sensor_time(data)
                    if t_us is None:
                        continue
                    if t0 is None:
                        t0 = time.perf_counter()
                    sock.sendto(pack(t_us), plant)
                    frames += 1
                    if t_us >= int(round(duration_s * 1e6)) - 4000:
                        break
                sp.wait(30)
                wall = time.perf_counter() - t0
        finally:
            sock.close()
        return wall, frames


def plant_cost(ground: bool, controls, frames: int = 2000) -> tuple[float, float]:
    """µs per frame of (frame + encode, commands + physics + log) in this process, with the
    process run's commands (on the ground: motors off, the vehicle at rest)."""
    from sitl.model import load_vehicle
    from sitl.plant import InitialState, Plant
    from sitl.server import PlantServer, ServerConfig
    with tempfile.TemporaryDirectory() as tmp:
        plant = Plant(load_vehicle(None), seed=0, initial=None if ground else
                      InitialState(p_ned=(0.0, 0.0, -10.0), airborne=True))
        server = PlantServer(plant, ServerConfig(port=0, lockstep=True, run_dir=Path(tmp)))
        server.controls = list(controls)
        server.armed = any(c > 0.0 for c in controls)
        for _ in range(20):                             # warm the kernels and caches
            server._encode_frame()
            server._apply_and_advance()
        t_enc = t_phys = 0.0
        for _ in range(frames):
            a = time.perf_counter()
            server._encode_frame()
            b = time.perf_counter()
            server._apply_and_advance()
            t_phys += time.perf_counter() - b
            t_enc += b - a
        server.truth.close()
        server.link.close()
    return t_enc / frames * 1e6, t_phys / frames * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--ground", action="store_true",
                    help="rest on the ground, motors off, instead of hovering (the plant finds "
                         "the vehicle at rest and skips its physics: docs/architecture.md)")
    args = ap.parse_args()
    from sitl.model import Model
    u_h = Model().trim_hover().voltage_V[0]
    controls = [0.0] * 4 if args.ground else [u_h / 12.46] * 4
    where = "resting on the ground" if args.ground else "hovering at the trim"

    print(f"plant process in lockstep, {where}, 1 kHz physics, 250 Hz frames:")
    per = {}
    for spin in (False, True):
        wall, frames = run_process(args.duration, args.ground, controls, spin)
        per[spin] = wall / frames
        how = "busy-polling responder " if spin else "blocking responder     "
        print(f"  {how}: {args.duration:g} simulated s in {wall:.2f} wall s = "
              f"{args.duration / wall:5.1f}x real time ({per[spin] * 1e6:.0f} us per frame "
              f"exchange, {frames} frames)")
    enc, phys = plant_cost(args.ground, controls)
    print(f"  plant's own work per frame (in-process, no socket): sensors + MAVLink encode "
          f"{enc:.0f} us, commands + physics (4 steps) + truth log {phys:.0f} us, total "
          f"{enc + phys:.0f} us = ceiling {4000 / (enc + phys):.1f}x")
    print(f"  the rest (UDP, wake-ups, decoding the answer, the responder): "
          f"{per[False] * 1e6 - enc - phys:.0f} us blocking, "
          f"{per[True] * 1e6 - enc - phys:.0f} us busy-polling, per frame")
    print("  goal: >= 20x real time")


if __name__ == "__main__":
    main()
