"""Processes and small MAVLink peers for the reliability tests (real processes, real UDP).

- :class:`Peer`: a socket posing as an autopilot (or as a stranger): answers the plant's
  sensor frames with HIL_ACTUATOR_CONTROLS, sends HEARTBEATs, counts what it got; the plant
  alone is ``gcs_tools.testing.SitlPlant``.
- :func:`up`: ``quadsitl up`` for one instance, in real time or lockstep
  (``gcs.sim.Sim``, the plugin's vehicle), with the pymavlink ground station of that harness.

Every wait is a socket receive with a wall-clock time-out; nothing sleeps blindly.
"""

from __future__ import annotations

import select
import socket
import time
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

from gcs.sim import Sim

M = mavlink


class Peer:
    """A UDP socket speaking as (system_id, component_id) to ``target``.

    ``answer=True``: each new HIL_SENSOR is answered with HIL_ACTUATOR_CONTROLS carrying
    ``controls`` (a fraction of the bus voltage) and the armed flag ``armed``; a resent
    frame gets the same answer again.  It says HEARTBEAT (as a quadrotor autopilot) when
    :meth:`hello` is called.
    """

    def __init__(self, target, *, system_id: int, component_id: int = 1,
                 controls=(0.0, 0.0, 0.0, 0.0), armed: bool = False, answer: bool = True):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.target = target
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.controls = list(controls) + [0.0] * (16 - len(controls))
        self.armed = armed
        self.answer = answer
        self.frames: list[int] = []          # distinct HIL_SENSOR time_usec
        self.other: list = []                # anything else received
        self._last_hello = -1e9

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.target)

    def hello(self) -> None:
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, 0, 0,
                                            M.MAV_STATE_STANDBY))
        self._last_hello = time.monotonic()

    def actuators(self, t_us: int) -> None:
        self.send(self.mav.hil_actuator_controls_encode(
            t_us, self.controls, M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0, 1))

    def take(self) -> None:
        """Read every pending datagram (answering frames if told to)."""
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            self.rx.buf = bytearray()
            self.rx.buf_index = 0
            msgs = [m for m in (self.rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            for m in msgs:
                if m.get_type() == "HIL_SENSOR":
                    if not self.frames or m.time_usec > self.frames[-1]:
                        self.frames.append(m.time_usec)
                    if self.answer:
                        self.actuators(m.time_usec)
                else:
                    self.other.append(m)

    def close(self) -> None:
        self.sock.close()


def pump(peers, wall_s: float, hello_s: float = 0.2, until=None) -> None:
    """Serve ``peers`` for ``wall_s`` wall seconds (or until ``until()`` is true); each says
    HEARTBEAT every ``hello_s`` while it gets no frames (as the autopilot does), and
    ``every(peer)`` hooks run per turn."""
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        now = time.monotonic()
        for p in peers:
            if now - p._last_hello >= hello_s and getattr(p, "say_hello", True):
                p.hello()
        r, _, _ = select.select(peers, [], [], 0.02)
        for p in r:
            p.take()
        if until is not None and until():
            return


def up(run_dir: Path, instance: int, *autopilot_args: str, lockstep: bool = True,
       up_args: tuple = (), state_dir: Path | None = None) -> Sim:
    """``quadsitl up`` with ``--estimator truth``; real time when ``lockstep`` is False."""
    return Sim(run_dir, instance, *autopilot_args, up_args=up_args, state_dir=state_dir,
               lockstep=lockstep)
