"""Test harness: the plant as a real process and a small autopilot stand-in over real UDP."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

REPO = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class PlantProcess:
    """``python -m sitl`` with the given arguments, stopped with SIGTERM on exit."""

    def __init__(self, run_dir: Path, *args: str, port: int | None = None):
        self.port = port or free_udp_port()
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.args = [sys.executable, "-m", "sitl", "--port", str(self.port),
                     "--run-dir", str(self.run_dir), *args]
        self.proc = None

    def __enter__(self) -> "PlantProcess":
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.log = open(self.run_dir / "plant.log", "w")
        self.proc = subprocess.Popen(self.args, stdout=self.log, stderr=subprocess.STDOUT,
                                     env=env, cwd=REPO)
        return self

    def wait(self, timeout: float = 120.0) -> int:
        return self.proc.wait(timeout)

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()

    def output(self) -> str:
        return (self.run_dir / "plant.log").read_text()


class Responder:
    """Answers every HIL_SENSOR frame with HIL_ACTUATOR_CONTROLS from ``policy``.

    ``policy(t_s, latest)`` returns (controls[4] in [0, 1], armed); ``latest``
    maps message type to the last message of that type in the frame.
    """

    def __init__(self, plant_port: int, policy=None, system_id: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", plant_port)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.policy = policy or (lambda t, latest: ([0.0] * 4, False))
        self.latest = {}
        self.frames = []          # time_usec of every HIL_SENSOR seen
        self.counts = {}
        self.messages = []        # (type, msg) of everything seen, when record_all

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def hello(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                            mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0))

    def receive(self, timeout: float):
        self.sock.settimeout(timeout)
        try:
            data, _ = self.sock.recvfrom(65535)
        except socket.timeout:
            return []
        msgs = self.mav.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def run(self, until_s: float, wall_timeout: float = 120.0, record_all: bool = False):
        """Answer frames until simulated time until_s (or the wall timeout)."""
        self.hello()
        deadline = time.monotonic() + wall_timeout
        last_hello = time.monotonic()
        while time.monotonic() < deadline:
            msgs = self.receive(0.2)
            if not msgs and time.monotonic() - last_hello > 0.2:
                self.hello()
                last_hello = time.monotonic()
            for m in msgs:
                kind = m.get_type()
                self.latest[kind] = m
                self.counts[kind] = self.counts.get(kind, 0) + 1
                if record_all:
                    self.messages.append((kind, m))
                if kind == "HIL_SENSOR":
                    t_us = m.time_usec
                    self.frames.append(t_us)
                    controls, armed = self.policy(t_us * 1e-6, self.latest)
                    self.send(self.mav.hil_actuator_controls_encode(
                        t_us, list(controls) + [0.0] * 12,
                        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 1))
                    if t_us * 1e-6 >= until_s:
                        return
        raise TimeoutError(f"plant did not reach t = {until_s} s "
                           f"(last frame {self.frames[-1:]} us)")

    def close(self) -> None:
        self.sock.close()
