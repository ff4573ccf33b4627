"""Fuzz every port of a hovering vehicle; print crashes, heartbeat rate, command round trip.

``quadsitl up`` (real time by default, ``--lockstep`` for lockstep) with the truth
estimator takes off to 3 m; then ``--random`` random datagrams and ``--frames``
CRC-valid MAVLink 2 frames go to every port the vehicle has: the autopilot's two
ground-station ports, the plant's HIL port and the autopilot's own HIL socket.  The
frames cycle through every message id of the dialect (random payload, random source
and target ids, so some claim to be the vehicle itself).  Afterwards::

    crashes            processes that died (0 expected)
    heartbeat          mean and range of 10 HEARTBEAT intervals, from 1 s after the
                       flood (1 Hz expected)
    command round trip p50 / p99 over 200 COMMAND_LONGs (COMMAND_ACK back)
    altitude           before and after (the hover holds unless a failsafe acted)
    failsafes taken    the autopilot's failsafe announcements meanwhile (a flood that
                       drowns the ground station's heartbeat for COM_DL_LOSS_T is a
                       datalink loss, and the vehicle returns)
    counters           QS_RX_BAD (autopilot), SIM_RX_BAD / SIM_RX_FOREIGN (plant)

    python benchmarks/fuzz.py [--random N] [--frames N] [--rate R] [--lockstep]
                              [--instance I] [--run-dir DIR]

The defaults are the full-size run: 10^5 of each at 40 000 datagrams per second.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from fastcrc.crc16 import mcrf4xx  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

mavutil.set_dialect("all")
M = mavlink
REPO = Path(__file__).resolve().parents[1]


def random_datagram(rng: random.Random) -> bytes:
    """Random bytes, a third of them starting with a MAVLink start marker."""
    n = rng.choice((1, 2, 8, 12, 20, 40, 100, 280))
    data = bytearray(rng.randbytes(rng.randint(1, n)))
    if rng.random() < 0.3:
        data[0] = 0xFD if rng.random() < 0.7 else 0xFE
    return bytes(data)


def valid_frame(rng: random.Random, msgid: int) -> bytes:
    """A MAVLink 2 frame of ``msgid`` with a good CRC and a random (truncated) payload."""
    cls = mavlink.mavlink_map[msgid]
    length = rng.randint(1, cls.unpacker.size)
    header = bytes([0xFD, length, 0, 0, rng.randrange(256), rng.randrange(256),
                    rng.randrange(256), msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    payload = rng.randbytes(length)
    crc = mcrf4xx(bytes([cls.crc_extra]), mcrf4xx(header[1:] + payload, 0xFFFF))
    return header + payload + struct.pack("<H", crc)


def fuzz(targets, n_random: int, n_frames: int, rate_per_s: float, seed: int = 2025,
         tick=None) -> tuple[int, float]:
    """Send the datagrams to every target, paced; ``tick()`` every 2000 (heartbeats).
    Returns (datagrams sent, seconds)."""
    rng = random.Random(seed)
    ids = sorted(mavlink.mavlink_map)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent, k_frame = 0, 0
    t0 = time.monotonic()
    n = n_random + n_frames
    for k in range(n):
        if k % 2 == 0 and k // 2 < n_random or k // 2 >= n_frames:
            data = random_datagram(rng)
        else:
            data = valid_frame(rng, ids[k_frame % len(ids)])
            k_frame += 1
        for target in targets:
            s.sendto(data, target)
            sent += 1
        if k % 2000 == 0:
            if tick is not None:
                tick()
            lag = sent / rate_per_s - (time.monotonic() - t0)
            if lag > 0:
                time.sleep(lag)
    s.close()
    return sent, time.monotonic() - t0


class Vehicle:
    """``quadsitl up`` for one instance, and a pymavlink ground station on its API port."""

    def __init__(self, instance: int, run_dir: Path, lockstep: bool):
        self.instance = instance
        self.sysid = 1 + instance
        self.run_dir = run_dir
        argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--estimator", "truth",
                "--instance", str(instance), "--run-dir", str(run_dir)]
        if lockstep:
            argv.append("--lockstep")
        env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1",
                   QUADSITL_STATE_DIR=str(run_dir / "state"))
        run_dir.mkdir(parents=True, exist_ok=True)
        self.out = open(run_dir / "up.out", "w")
        self.proc = subprocess.Popen(argv, stdout=self.out, stderr=subprocess.STDOUT, env=env,
                                     cwd=REPO, start_new_session=True)
        deadline = time.monotonic() + 300
        while not (run_dir / "ready-autopilot").exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("quadsitl up did not come up: see " + str(run_dir))
            time.sleep(0.1)
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + instance}",
                                            source_system=245, source_component=190)
        self._beat = -1e9

    def beat(self) -> None:
        if time.monotonic() - self._beat >= 1.0:
            self._beat = time.monotonic()
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, kind, timeout=3.0, cond=None, comp=1):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.beat()
            m = self.m.recv_match(type=kind, blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != self.sysid or m.get_srcComponent() != comp:
                continue
            if cond is None or cond(m):
                return m
        return None

    def command_rtt(self, command: int, *params) -> float | None:
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        self.m.mav.command_long_send(self.sysid, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", 2.0, lambda a: a.command == command)
        return None if ack is None else time.monotonic() - t0

    def param(self, name: str, comp: int = 1):
        self.m.mav.param_request_read_send(self.sysid, comp, name.encode(), -1)
        p = self.recv("PARAM_VALUE", 3.0, lambda v: v.param_id == name, comp=comp)
        return None if p is None else p.param_value

    def children_alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.m.close()
        self.out.close()

    def autopilot_hil_port(self) -> int | None:
        for line in (self.run_dir / "plant.log").read_text().splitlines():
            if "autopilot at" in line:
                return int(line.rsplit(":", 1)[1].split()[0])
        return None


def heartbeat_intervals(v: Vehicle, n: int = 11) -> list[float]:
    times = []
    while len(times) < n:
        if v.recv("HEARTBEAT", 3.0) is None:
            break
        times.append(time.monotonic())
    return [b - a for a, b in zip(times, times[1:])]


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(math.ceil(q / 100 * len(xs))) - 1)] if xs else math.nan


def as_int32(value: float | None) -> int | None:
    """A byte-wise INT32 parameter value."""
    return None if value is None else struct.unpack("<i", struct.pack("<f", value))[0]


def run(n_random: int, n_frames: int, rate: float, lockstep: bool, instance: int,
        run_dir: Path, n_commands: int = 200) -> dict:
    v = Vehicle(instance, run_dir, lockstep)
    try:
        assert v.recv("HEARTBEAT", 20.0) is not None, "no heartbeat"
        v.m.mav.param_set_send(v.sysid, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32)
        v.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
        # as on PX4: NAV_TAKEOFF selects Takeoff, arming then climbs (both retried while
        # the estimator converges)
        for command, params in ((M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan,
                                                         math.nan, math.nan)),
                                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,))):
            for _ in range(30):
                p = list(params) + [0.0] * (7 - len(params))
                v.m.mav.command_long_send(v.sysid, 1, command, 0, *p)
                ack = v.recv("COMMAND_ACK", 2.0, lambda a, c=command: a.command == c)
                if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
                    break
                time.sleep(0.5)
        hover = v.recv("GLOBAL_POSITION_INT", 120.0, lambda p: abs(p.relative_alt - 3000) < 150)
        assert hover is not None, "did not reach the 3 m hover"
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            v.recv("HEARTBEAT", 0.5)                      # settle, heartbeats going
        alt_before = v.recv("GLOBAL_POSITION_INT").relative_alt * 1e-3
        ports = [18570 + instance, 14580 + instance, 4560 + instance]
        hil_ap = v.autopilot_hil_port()
        if hil_ap:
            ports.append(hil_ap)
        sent, seconds = fuzz([("127.0.0.1", p) for p in ports], n_random, n_frames, rate,
                             tick=v.beat)
        crashed = not v.children_alive()
        end = time.monotonic() + 1.0
        while time.monotonic() < end and not crashed:
            v.recv("HEARTBEAT", 0.2)           # 1 s to work off what the flood left queued
        intervals = heartbeat_intervals(v) if not crashed else []
        rtts = [v.command_rtt(31999) for _ in range(n_commands)] if not crashed else []
        pos = v.recv("GLOBAL_POSITION_INT") if not crashed else None
        return {
            "ports": ports, "sent": sent, "seconds": seconds, "crashed": crashed,
            "intervals": intervals, "rtt": [r for r in rtts if r is not None],
            "lost_acks": sum(r is None for r in rtts),
            "alt_before": alt_before, "alt_after": None if pos is None else pos.relative_alt * 1e-3,
            "qs_rx_bad": None if crashed else as_int32(v.param("QS_RX_BAD")),
            "sim_rx_bad": None if crashed else v.param("SIM_RX_BAD", comp=25),
            "sim_rx_foreign": None if crashed else v.param("SIM_RX_FOREIGN", comp=25),
        }
    finally:
        v.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--random", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--rate", type=float, default=40_000.0, help="datagrams per second")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--instance", type=int, default=31)
    ap.add_argument("--run-dir", default=None)
    args = ap.parse_args()
    run_dir = Path(args.run_dir or tempfile.mkdtemp(prefix="quadsitl-fuzz-"))
    r = run(args.random, args.frames, args.rate, args.lockstep, args.instance, run_dir)
    iv = r["intervals"]
    rtt_ms = [x * 1e3 for x in r["rtt"]]
    print(f"fuzz: {args.random} random datagrams + {args.frames} CRC-valid frames (every "
          f"message id) to {len(r['ports'])} ports {r['ports']}: {r['sent']} datagrams in "
          f"{r['seconds']:.1f} s ({'lockstep' if args.lockstep else 'real time'})")
    print(f"crashes: {int(r['crashed'])}")
    if iv:
        print(f"heartbeat: mean {sum(iv) / len(iv):.3f} s over {len(iv)} intervals, "
              f"{min(iv):.3f} .. {max(iv):.3f} s")
    if rtt_ms:
        print(f"command round trip: p50 {percentile(rtt_ms, 50):.2f} ms, p99 "
              f"{percentile(rtt_ms, 99):.2f} ms, max {max(rtt_ms):.2f} ms over {len(rtt_ms)} "
              f"({r['lost_acks']} without an ACK)")
    print(f"altitude: {r['alt_before']:.2f} m before, "
          f"{r['alt_after'] if r['alt_after'] is None else round(r['alt_after'], 2)} m after")
    print(f"counters: QS_RX_BAD {r['qs_rx_bad']}, SIM_RX_BAD {r['sim_rx_bad']}, "
          f"SIM_RX_FOREIGN {r['sim_rx_foreign']}")
    events = [line.split(" INFO: ", 1)[-1] for line in
              (run_dir / "autopilot.log").read_text(errors="replace").splitlines()
              if "autopilot.commander INFO: Failsafe" in line or "Sensor frames" in line]
    print(f"failsafes taken: {events if events else 'none'}")
    print(f"logs: {run_dir}")


if __name__ == "__main__":
    main()
