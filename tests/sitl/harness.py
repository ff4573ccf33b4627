"""Test harness: a small autopilot stand-in and tools over real UDP, for the plant as a
real process (:class:`gcs_tools.testing.SitlPlant`, on a leased instance: system 1+N, HIL
port 4560+N, control port 4600+N).

- :class:`Responder` is the autopilot stand-in: it answers each HIL_SENSOR frame with
  HIL_ACTUATOR_CONTROLS from a policy, records what it saw and can stop in front of a
  given simulated time (the plant then waits, in lockstep, for as long as the test
  needs: that is where a test changes a parameter at a defined simulated time).
- :class:`SimClient` is a ground-side tool talking to the plant's own component
  (SIM_* parameters, commands) from its own socket.
- :class:`LossyProxy` sits between a responder and the plant and drops datagrams.

No wall-clock sleeps: every wait is a socket receive with a timeout.
"""

from __future__ import annotations

import gc
import random
import select
import socket
import subprocess
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.testing import SitlPlant

REPO = Path(__file__).resolve().parents[2]
PLANT_COMPONENT = mavlink.MAV_COMP_ID_USER1     # 25, the plant's own component
FRAME_US = 4000                                 # 250 Hz sensor frames (the default)
REFERENCE_SEED = 3                              # the shared reference run (conftest.py)
REFERENCE_DURATION_S = 1.5


def airborne(z_m: float = -10.0, attitude_e123_deg=(0.0, 0.0, 0.0),
             velocity_ned_m_s=(0.0, 0.0, 0.0)) -> dict:
    """An initial state (``SitlPlant(initial_state=...)``): in the air at height -z_m,
    rotors at the hover trim."""
    return {"position_ned_m": [0.0, 0.0, float(z_m)],
            "velocity_ned_m_s": list(map(float, velocity_ned_m_s)),
            "attitude_e123_deg": list(map(float, attitude_e123_deg)), "airborne": True}


def reference_plant(run_dir, *plant_args) -> SitlPlant:
    """The plant of the shared reference run (conftest.py ``reference_run``): lockstep,
    seed 3, airborne at 10 m, 1.5 s; ``plant_args`` are further ``python -m sitl``
    arguments that must not change its truth log."""
    return SitlPlant(run_dir, seed=REFERENCE_SEED, initial_state=airborne(),
                     plant_args=("--duration", REFERENCE_DURATION_S, *plant_args))


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    """SIGTERM, and SIGKILL if it has not ended within ``timeout_s``."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def parse_datagram(mav, data: bytes) -> list:
    """All good messages of one datagram (the parser is reset per datagram)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    msgs = mav.parse_buffer(data) or []
    mav.buf = bytearray()
    mav.buf_index = 0
    return [m for m in msgs if m.get_type() != "BAD_DATA"]


def battery_voltage_V(latest: dict, default: float = 12.6) -> float:
    """Bus voltage from the last BATTERY_STATUS (cell 0 carries the whole pack, mV)."""
    bat = latest.get("BATTERY_STATUS")
    return bat.voltages[0] * 1e-3 if bat is not None else default


def voltage_policy(u_V):
    """Hold motor voltages ``u_V`` (V, 4) open loop: controls = u / V_bus, armed."""
    u_V = [float(u) for u in u_V]

    def policy(t_s, latest):
        v_bus = battery_voltage_V(latest)
        return [u / v_bus for u in u_V], True
    return policy


def constant_policy(controls, armed: bool = True):
    """The same four controls every frame."""
    controls = [float(c) for c in controls]
    return lambda t_s, latest: (controls, armed)


def feedback_policy(u_V, v_nominal_V: float = 12.46, gain: float = 0.5, g: float = 9.81):
    """Hover voltages at a nominal bus voltage, corrected by this frame's accelerometer.

    controls = (u / V_nom) (1 + gain (a_z + g) / g), a_z the HIL_SENSOR z specific force:
    the commands depend on the (noisy) sensors, so the trajectory depends on the seed
    and on every byte of the exchange, and on nothing older than the frame itself (a
    restarted responder computes the same answers).
    """
    base = [float(u) / v_nominal_V for u in u_V]

    def policy(t_s, latest):
        az = latest["HIL_SENSOR"].zacc
        k = 1.0 + gain * (az + g) / g
        return [b * k for b in base], True
    return policy


class Responder:
    """Answers every HIL_SENSOR frame with HIL_ACTUATOR_CONTROLS from ``policy``.

    ``policy(t_s, latest)`` returns (controls[4], armed); ``latest`` maps message type to
    the last message of that type received (this frame's, for the frame's messages).
    The answer to a frame is computed once and resent unchanged if the plant resends the
    frame (its answer was lost), so a policy may keep state.

    ``frames`` lists the ``time_usec`` of every distinct frame in arrival order,
    ``received`` every HIL_SENSOR including resends; ``counts`` counts messages of
    distinct frames only.  ``hook(responder, t_us)``, if given, runs once per distinct
    frame just before it is answered.  It speaks as the autopilot of the plant's instance:
    ``system_id`` is the plant's (``SitlPlant.system_id``), component 1.
    """

    def __init__(self, plant_port: int, policy=None, *, system_id: int, hook=None,
                 record: bool = False, address=("127.0.0.1", None), hello_s: float = 0.2):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = (address[0], address[1] or plant_port)
        self.system_id = system_id      # the plant's: 1 + its instance
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.policy = policy or (lambda t, latest: ([0.0] * 4, False))
        self.hook = hook
        self.record = record
        self.latest = {}
        self.frames = []          # distinct HIL_SENSOR time_usec, arrival order
        self.received = []        # every HIL_SENSOR time_usec, resends included
        self.counts = {}
        self.frame_msgs = {}      # t_us -> list of messages of that frame (record=True)
        self.other = []           # messages outside frames (PARAM_VALUE, COMMAND_ACK, ...)
        self.answers = {}         # t_us -> (controls, armed) sent
        self.pending = None       # a frame received but deliberately not answered yet
        self._answer_bytes = {}
        self._last_hello = -1e9
        self.hello_s = hello_s    # heartbeat period while no frame comes
        self.arrival_wall = {}    # t_us -> time.monotonic() when that frame first arrived
        self.hello_wall = []      # time.monotonic() of every heartbeat sent
        self.answer_wall = {}     # t_us -> time.monotonic() when its answer first left

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_bytes(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def hello(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                            mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0))
        self._last_hello = time.monotonic()
        self.hello_wall.append(self._last_hello)

    def actuator_bytes(self, t_us: int, controls, armed: bool) -> bytes:
        msg = self.mav.hil_actuator_controls_encode(
            t_us, list(controls) + [0.0] * (16 - len(controls)),
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 1)
        return msg.pack(self.mav)

    def _answer(self, t_us: int) -> None:
        data = self._answer_bytes.get(t_us)
        if data is None:
            if self.hook is not None:
                self.hook(self, t_us)
            controls, armed = self.policy(t_us * 1e-6, self.latest)
            self.answers[t_us] = (list(controls), bool(armed))
            data = self.actuator_bytes(t_us, controls, armed)
            self._answer_bytes = {t_us: data}
        self.sock.sendto(data, self.addr)
        self.answer_wall.setdefault(t_us, time.monotonic())

    def _datagram(self, data: bytes):
        """Take one datagram in; returns the time_usec of its HIL_SENSOR or None."""
        msgs = parse_datagram(self.rx, data)
        sensor = next((m for m in msgs if m.get_type() == "HIL_SENSOR"), None)
        if sensor is None:
            self.other.extend(msgs)
            for m in msgs:
                self.latest[m.get_type()] = m
            return None
        t_us = sensor.time_usec
        self.received.append(t_us)
        if not self.frames or t_us > self.frames[-1]:
            self.frames.append(t_us)
            self.arrival_wall[t_us] = time.monotonic()
            for m in msgs:
                kind = m.get_type()
                self.latest[kind] = m
                self.counts[kind] = self.counts.get(kind, 0) + 1
            if self.record:
                self.frame_msgs[t_us] = msgs
        return t_us

    def run(self, until_s: float = float("inf"), wall_timeout: float = 120.0,
            plant: SitlPlant | None = None) -> None:
        """Answer every frame before ``until_s``; return on the first frame at or after it.

        That frame stays unanswered (``pending``), so in lockstep the plant waits at that
        simulated time until the next :meth:`run`.  With ``plant`` given, also return
        when the plant process has exited (e.g. its ``--duration`` ran out).

        The garbage collector is off meanwhile: a real-time plant does not wait, and a
        collection in a long pytest process pauses this responder for tens of ms.
        """
        enabled = gc.isenabled()
        gc.disable()
        try:
            self._run(until_s, wall_timeout, plant)
        finally:
            if enabled:
                gc.enable()

    def _run(self, until_s: float, wall_timeout: float, plant: SitlPlant | None) -> None:
        until_us = int(round(until_s * 1e6)) if until_s != float("inf") else 1 << 62
        if self.pending is not None:
            if self.pending >= until_us:
                return
            t_us, self.pending = self.pending, None
            self._answer(t_us)
        if not self.frames:
            self.hello()
        deadline = time.monotonic() + wall_timeout
        self.sock.setblocking(False)
        while True:
            now = time.monotonic()
            if now > deadline:
                raise TimeoutError(f"plant did not reach t = {until_s} s in {wall_timeout} s "
                                   f"(last frame {self.frames[-1:]} us)")
            r, _, _ = select.select([self.sock], [], [], self.hello_s)
            if not r:
                if plant is not None and not plant.running():
                    return
                if time.monotonic() - self._last_hello >= self.hello_s:
                    self.hello()      # announce ourselves (start, or after a restart)
                continue
            while True:
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                t_us = self._datagram(data)
                if t_us is None:
                    continue
                if t_us != self.frames[-1]:
                    continue          # an old resend: its answer is no use any more
                if t_us >= until_us:
                    self.pending = t_us
                    return
                self._answer(t_us)

    def listen(self, plant: SitlPlant, wall_timeout: float = 60.0) -> None:
        """Take frames in (``frames``, ``arrival_wall``) without answering, until ``plant`` exits."""
        deadline = time.monotonic() + wall_timeout
        self.sock.setblocking(False)
        while plant.running():
            if time.monotonic() > deadline:
                raise TimeoutError(f"plant still running after {wall_timeout} s")
            if not select.select([self.sock], [], [], 0.05)[0]:
                continue
            while True:
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                self._datagram(data)

    def schedule_origin_wall(self, speed: float) -> float:
        """The wall time W0 at which a plant paced at ``speed`` was at t = 0 (estimate, ≥ W0)."""
        return min(w - t * 1e-6 / speed for t, w in self.arrival_wall.items())

    def schedule_lateness_s(self, speed: float) -> dict:
        """t_us -> how late (wall s) each frame arrived behind the plant's pacing schedule.

        A plant paced at ``speed`` sends frame t at wall W0 + t/speed or later, never earlier
        (sitl/server.py ``_run_realtime``); W0 is estimated by the earliest arrival.  The
        lateness is the plant's own delay plus this process's: both are what a busy machine
        adds, in wall seconds.  (If the plant re-anchored its schedule, > 0.5 s behind, the
        later frames count as late: an over-estimate.)
        """
        w0 = self.schedule_origin_wall(speed)
        return {t: w - t * 1e-6 / speed - w0 for t, w in self.arrival_wall.items()}

    def local_lateness_s(self, speed: float, t_us: int, window_s: float = 1.0,
                         wall: dict | None = None) -> float:
        """Like :meth:`schedule_lateness_s` for one frame, against the schedule of the
        frames of the ``window_s`` simulated seconds before it: a plant that re-anchored
        its schedule earlier is not counted late for it.  ``wall=self.answer_wall``
        measures when the frame's answer left instead of when the frame arrived."""
        offsets = [w - t * 1e-6 / speed for t, w in self.arrival_wall.items()
                   if t_us - window_s * 1e6 <= t <= t_us]
        return (wall or self.arrival_wall)[t_us] - t_us * 1e-6 / speed - min(offsets)

    def run_to_exit(self, plant: SitlPlant, wall_timeout: float = 120.0) -> None:
        """Answer frames until the plant process exits (``--duration``)."""
        self.run(float("inf"), wall_timeout, plant)
        plant.wait(10)

    def close(self) -> None:
        self.sock.close()


class SimClient:
    """A tool on its own socket addressing the plant's component (params, commands) on
    its control port (``SitlPlant.control_port``) as system ``target_system`` (the
    plant's, ``SitlPlant.system_id``)."""

    def __init__(self, plant_port: int, system_id: int = 255,
                 component_id: int = mavlink.MAV_COMP_ID_MISSIONPLANNER, *,
                 target_system: int, target_component: int = PLANT_COMPONENT):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", plant_port)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.ts, self.tc = target_system, target_component
        self.seen = []

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def _wait_for(self, match, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                return None
            for m in parse_datagram(self.rx, data):
                self.seen.append(m)
                if match(m):
                    return m

    def _request(self, msg, match, timeout: float = 6.0, tries: int = 12):
        for _ in range(tries):
            self.send(msg)
            reply = self._wait_for(match, timeout / tries)
            if reply is not None:
                return reply
        raise TimeoutError(f"no answer to {msg.get_type()}")

    @staticmethod
    def _name(m) -> str:
        pid = m.param_id
        return (pid.decode() if isinstance(pid, bytes) else pid).rstrip("\x00")

    def param_set(self, name: str, value: float):
        """PARAM_SET; returns the PARAM_VALUE echo (the value in force afterwards)."""
        return self._request(
            self.mav.param_set_encode(self.ts, self.tc, name.encode(), float(value),
                                      mavlink.MAV_PARAM_TYPE_REAL32),
            lambda m: m.get_type() == "PARAM_VALUE" and self._name(m) == name)

    def param_get(self, name: str) -> float:
        return self._request(
            self.mav.param_request_read_encode(self.ts, self.tc, name.encode(), -1),
            lambda m: m.get_type() == "PARAM_VALUE" and self._name(m) == name).param_value

    def param_list(self, timeout: float = 3.0) -> list:
        """PARAM_REQUEST_LIST; every PARAM_VALUE received until the count is complete."""
        self.send(self.mav.param_request_list_encode(self.ts, self.tc))
        got = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self._wait_for(lambda m: m.get_type() == "PARAM_VALUE",
                               deadline - time.monotonic())
            if m is None:
                break
            got.append(m)
            if len({x.param_index for x in got}) >= m.param_count:
                break
        return got

    def command_long(self, command: int, *params: float, target_component=None):
        """COMMAND_LONG; returns the COMMAND_ACK for it."""
        p = list(params) + [0.0] * (7 - len(params))
        tc = self.tc if target_component is None else target_component
        return self._request(
            self.mav.command_long_encode(self.ts, tc, command, 0, *p),
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)

    def command_int(self, command: int, *params: float, frame=mavlink.MAV_FRAME_LOCAL_NED):
        """COMMAND_INT (param1-4, x, y, z); returns the COMMAND_ACK for it."""
        p = list(params) + [0.0] * (7 - len(params))
        return self._request(
            self.mav.command_int_encode(self.ts, self.tc, frame, command, 0, 0, *p[:4],
                                        int(p[4]), int(p[5]), p[6]),
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)

    def close(self) -> None:
        self.sock.close()


class LossyProxy:
    """UDP proxy between an autopilot stand-in and the plant dropping datagrams.

    The responder sends to :attr:`port`; datagrams go on to the plant from the proxy's
    own socket and the plant's answers come back to the last responder address.  Each
    direction drops a datagram with probability ``loss`` from its own seeded RNG.
    """

    def __init__(self, plant_port: int, loss: float = 0.1, seed: int = 0):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # responder side
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)    # plant side
        self.back.bind(("127.0.0.1", 0))
        for s in (self.front, self.back):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.plant = ("127.0.0.1", plant_port)
        self.loss = loss
        self.rng_up = random.Random(seed)          # responder -> plant
        self.rng_down = random.Random(seed + 1)    # plant -> responder
        self.client = None
        self.passed = {"up": 0, "down": 0}
        self.dropped = {"up": 0, "down": 0}
        # drops on the lockstep's critical path: a frame (HIL_SENSOR) or an answer
        # (HIL_ACTUATOR_CONTROLS) whose very bytes had not got through before.  A resend is
        # byte-identical to its original, so dropping a copy of one that already passed
        # (a resend the wall clock fired on a busy machine) costs nothing.
        self.critical_dropped = {"up": 0, "down": 0}
        self._passed_critical = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    @property
    def port(self) -> int:
        return self.front.getsockname()[1]

    def __enter__(self) -> "LossyProxy":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)
        self.front.close()
        self.back.close()

    @staticmethod
    def _msgids(data: bytes):
        pos = 0
        while pos + 10 <= len(data) and data[pos] == 0xFD:
            yield data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16
            pos += 12 + data[pos + 1] + (13 if data[pos + 2] & 1 else 0)

    def _forward(self, direction: str, rng: random.Random, data: bytes, sock, addr) -> None:
        critical_id = (mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS if direction == "up"
                       else mavlink.MAVLINK_MSG_ID_HIL_SENSOR)
        critical = critical_id in self._msgids(data)
        if rng.random() < self.loss:
            self.dropped[direction] += 1
            if critical and data not in self._passed_critical:
                self.critical_dropped[direction] += 1
            return
        if critical:
            self._passed_critical.add(data)
        self.passed[direction] += 1
        try:
            sock.sendto(data, addr)
        except OSError:
            pass

    def _loop(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.1)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                    self._forward("up", self.rng_up, data, self.back, self.plant)
                elif self.client is not None:
                    self._forward("down", self.rng_down, data, self.front, self.client)
