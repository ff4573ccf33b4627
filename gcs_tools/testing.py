"""Fly quadsitl from a test: a lockstep vehicle on ports of its own, driven over MAVLink.

:class:`SitlVehicle` starts ``quadsitl up --lockstep`` as a real process on an
instance whose ports are free, and talks to it the way any ground tool does:
MAVLink 2 over UDP through pymavlink. It is what the pytest plugin
(:mod:`gcs_tools.pytest_plugin`) hands to a test, and it works without pytest
too (:class:`SitlPlant` is the plant alone, for a test that brings its own
autopilot)::

    with SitlVehicle(run_dir="runs/t1", seed=3) as v:
        v.arm()
        v.takeoff(5.0)
        v.wait_until(lambda s: s.relative_alt_m > 4.5, sim_s=30, what="reach 4.5 m")

Ports and links
    The vehicle is instance N (system id 1+N), with PX4's layout: plant HIL port
    4560+N, API port 14540+N, ground-station link 18570+N. The API port is left
    to the code under test (``api_url`` for MAVSDK, ``pymavlink_url`` for
    pymavlink). This object listens on a UDP port of its own, to which the
    autopilot's ground-station link sends (``--gcs-port``), so it never takes a
    port a user's tool wants and never hears another vehicle. It sends no
    HEARTBEAT: it is an observer and a command client, not a ground station
    whose loss could trigger a failsafe. Another ground tool may join the
    ground-station link at ``gcs_url``.

Instances
    A free instance is taken under an exclusive lock file per instance in the
    temporary directory, and only if its ports bind. Concurrent test
    processes (pytest-xdist workers, two CI jobs) therefore never pick the same
    instance, and a ``quadsitl up`` or PX4 SITL already running is stepped
    around.

Time
    Every wait is on the vehicle's simulated clock (``time_boot_ms`` of its
    telemetry), so a wait means the same on a busy and an idle machine. A wall
    clock limit only guards against a simulator that stopped advancing.

Lifetime
    ``quadsitl up`` runs in a process group of its own and gets SIGTERM if this
    process dies, by any signal (Linux ``PR_SET_PDEATHSIG``); ``close()`` stops
    it and frees its ports.
"""

from __future__ import annotations

import atexit
import ctypes
import errno
import fcntl
import inspect
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from . import px4
from .link import Link, decode_text, mavlink
from .vehicle import Target, run_command, set_mode_command

PLANT_COMPONENT = 25                 # the plant's SIM_* parameters (MAV_COMP_ID_USER1)
READY_TIMEOUT_S = 300.0              # the first start compiles the model's kernels
STOP_TIMEOUT_S = 20.0
# PX4's layout allows instances 0..39; 10 is skipped because its API port is 14550,
# the ground-station port; 0 is left to the user's own `quadsitl up`.
INSTANCES = [i for i in range(1, 40) if i != 10]
# Leased vehicles look here first: the top of the range, away from the low instances a
# user's own ``quadsitl up`` (0, --instances N from 0) and fixed-instance tests use, so
# that a leased vehicle seldom makes one of those wait for its lock.
LEASE_FIRST = [i for i in INSTANCES if i >= 30]
_LEASE_REST = [i for i in INSTANCES if i not in LEASE_FIRST]
# An instance's ports, each base + instance; a lease takes an instance only if all of them
# bind. The first four are PX4 SITL's layout. "plant control" is the SIM_* port that only a
# SitlPlant opens (quadsitl up leaves it closed): 4600+i follows the 40 HIL ports 4560..4599,
# is no port of PX4's, and is below Linux's default ephemeral range (32768-60999), so no
# socket bound to port 0 ever takes it.
PORT_BASES = {"plant HIL": 4560, "ground-station link": 18570, "API link": 14580,
              "API remote": 14540, "plant control": 4600}


class SitlError(RuntimeError):
    """The simulator could not be started, or stopped while in use."""


class WaitTimeout(AssertionError):
    """What a test waited for did not happen within its simulated time."""


class CommandRefused(AssertionError):
    """The vehicle refused a command (or never answered it)."""


# --- instances ---------------------------------------------------------------------------------
def port_free(port: int) -> bool:
    """True if UDP ``port`` on loopback can be bound now."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def instance_ports(instance: int) -> dict[str, int]:
    return {name: base + instance for name, base in PORT_BASES.items()}


def _udp_bound(ports) -> bool:
    """True if every UDP port of ``ports`` has a socket bound to it (Linux's /proc/net/udp),
    or if that cannot be read here."""
    found, readable = set(), False
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        readable = True
        found.update(int(row.split()[1].rsplit(":", 1)[1], 16) for row in rows)
    return not readable or set(ports) <= found


class InstanceLease:
    """An instance number held under an exclusive lock until :meth:`release`.

    ``InstanceLease()`` takes a free instance (locked by nobody, its ports free), from
    :data:`LEASE_FIRST` if one is free there, else from the rest of :data:`INSTANCES`.
    ``InstanceLease(instance=N)`` waits up to ``wait_s`` for instance N's lock: for a
    launch that must use N (a fixed port in a test, ``--instances 3`` taking 0..2), so
    that no lease-taking vehicle is started on N meanwhile (pytest-xdist workers)."""

    def __init__(self, lock_dir: str | Path | None = None, instance: int | None = None,
                 wait_s: float = 600.0):
        lock_dir = Path(lock_dir or Path(tempfile.gettempdir()) / "quadsitl-instances")
        lock_dir.mkdir(parents=True, exist_ok=True)
        self._fd = None
        if instance is not None:
            self._hold(lock_dir, int(instance), wait_s)
            return
        # start the scan at a place of this process's own, so that workers starting
        # together rarely contend for the same lock
        start = os.getpid() % len(LEASE_FIRST)
        for i in LEASE_FIRST[start:] + LEASE_FIRST[:start] + _LEASE_REST:
            fd = os.open(lock_dir / f"instance{i}.lock", os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
                    continue
                raise
            if all(port_free(p) for p in instance_ports(i).values()):
                self.instance, self._fd = i, fd
                return
            os.close(fd)                       # ports taken by a process not of ours
        raise SitlError(f"no free quadsitl instance: instances {INSTANCES[0]}..{INSTANCES[-1]} "
                        "are all locked or have a port in use")

    def _hold(self, lock_dir: Path, instance: int, wait_s: float) -> None:
        fd = os.open(lock_dir / f"instance{instance}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                    os.close(fd)
                    raise
            if time.monotonic() > deadline:
                os.close(fd)
                raise SitlError(f"quadsitl instance {instance} stayed locked for {wait_s:g} s "
                                "(another test run holds it)")
            time.sleep(0.1)
        self.instance, self._fd = instance, fd

    def __enter__(self) -> "InstanceLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)                 # closing the file drops the lock
            self._fd = None


def hold_instances(first: int, count: int = 1, wait_s: float = 600.0) -> list[InstanceLease]:
    """The locks of instances ``first .. first+count-1`` (``quadsitl up --instance FIRST
    --instances COUNT``), each waited for; release each when the launch has stopped."""
    held: list[InstanceLease] = []
    try:
        for i in range(first, first + count):
            held.append(InstanceLease(instance=i, wait_s=wait_s))
    except BaseException:
        for lease in held:
            lease.release()
        raise
    return held


def write_starting_params(state_dir: str | Path, instance: int, params: dict) -> Path:
    """The autopilot's parameter file for ``instance`` under ``state_dir`` (its
    ``--state-dir``), holding ``params``: in force from the first frame, and kept apart
    from every other run's.  Returns the file's path."""
    path = Path(state_dir) / f"instance{instance}" / "params.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(params, indent=1, sort_keys=True) + "\n")
    return path


def _log_tail(run_dir: Path, names, lines: int) -> str:
    """The last ``lines`` lines of each log ``names`` in ``run_dir`` that exists, each
    under a header with its path."""
    out = []
    for name in names:
        path = run_dir / name
        try:
            text = path.read_text(errors="replace").splitlines()[-lines:]
        except OSError:
            continue
        out.append(f"--- {path} (last {len(text)} lines)")
        out.extend(text)
    return "\n".join(out)


def _stop(proc: subprocess.Popen | None) -> None:
    """SIGTERM to the process group of ``proc`` (started with :func:`_die_with_parent`),
    SIGKILL if it has not ended within :data:`STOP_TIMEOUT_S`, then to anything of the
    group still alive."""
    if proc is None:
        return
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux), own process group."""
    os.setpgrp()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)         # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass                                           # not Linux: close() still stops it


# --- what the vehicle says ------------------------------------------------------------------
class VehicleState:
    """The newest of what the vehicle reported, on its own clock (``t_s``).

    Numbers are NaN until the message that carries them arrives, so a predicate such
    as ``lambda s: s.relative_alt_m > 4.5`` is simply false until then.
    """

    def __init__(self) -> None:
        nan3 = (math.nan, math.nan, math.nan)
        self.t_s = 0.0                          # the vehicle's (simulated) time
        self.armed = False
        self.mode = "unknown"                   # PX4 name: 'hold', 'mission', 'land', ...
        self.system_status: int | None = None   # MAV_STATE
        self.landed_state: int | None = None    # MAV_LANDED_STATE
        self.position_ned_m: tuple = nan3       # LOCAL_POSITION_NED, the estimate
        self.velocity_ned_m_s: tuple = nan3
        self.lat_deg = math.nan
        self.lon_deg = math.nan
        self.alt_m = math.nan                   # AMSL
        self.relative_alt_m = math.nan          # above home
        self.home_ned_m: tuple = nan3           # HOME_POSITION x, y, z
        self.home_alt_m = math.nan              # HOME_POSITION altitude, AMSL
        self.battery_remaining = math.nan       # fraction 0..1
        self.mission_current: int | None = None
        self.mission_reached: list[int] = []    # MISSION_ITEM_REACHED seqs, in order
        self.statustexts: list[tuple[float, int, str]] = []   # (t_s, severity, text)

    @property
    def landed(self) -> bool:
        return self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND

    @property
    def in_air(self) -> bool:
        return self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR

    def describe(self) -> str:
        p = self.position_ned_m
        pos = "unknown" if math.isnan(p[0]) else f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m NED"
        landed = {None: "unknown"}.get(self.landed_state) or mavlink.enums[
            "MAV_LANDED_STATE"][self.landed_state].name.replace("MAV_LANDED_STATE_", "").lower()
        text = f"; last STATUSTEXT: '{self.statustexts[-1][2]}'" if self.statustexts else ""
        return (f"t = {self.t_s:.2f} s, mode {self.mode}, {'armed' if self.armed else 'disarmed'}"
                f", {landed}, position {pos}{text}")

    def note(self, m, system: int, autopilot_component: int) -> None:
        if m.get_srcSystem() != system:
            return
        kind = m.get_type()
        ours = m.get_srcComponent() == autopilot_component
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None and ours:
            self.t_s = max(self.t_s, tb * 1e-3)
        if kind == "HEARTBEAT" and ours:
            self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.system_status = m.system_status
            if m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.mode = (px4.mode_name(m.custom_mode) if m.autopilot == mavlink.MAV_AUTOPILOT_PX4
                             else f"custom {m.custom_mode}")
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif kind == "LOCAL_POSITION_NED":
            self.position_ned_m = (m.x, m.y, m.z)
            self.velocity_ned_m_s = (m.vx, m.vy, m.vz)
        elif kind == "GLOBAL_POSITION_INT":
            self.lat_deg, self.lon_deg = m.lat * 1e-7, m.lon * 1e-7
            self.alt_m, self.relative_alt_m = m.alt * 1e-3, m.relative_alt * 1e-3
        elif kind == "HOME_POSITION":
            self.home_ned_m = (m.x, m.y, m.z)
            self.home_alt_m = m.altitude * 1e-3
        elif kind == "SYS_STATUS" and m.battery_remaining >= 0:
            self.battery_remaining = m.battery_remaining / 100.0
        elif kind == "MISSION_CURRENT":
            self.mission_current = m.seq
        elif kind == "MISSION_ITEM_REACHED":
            if not self.mission_reached or self.mission_reached[-1] != m.seq:
                self.mission_reached.append(m.seq)
        elif kind == "STATUSTEXT":
            self.statustexts.append((self.t_s, m.severity, decode_text(m.text)))
            del self.statustexts[:-200]


# The harness's own system id: not 255, the ground stations' (QGroundControl, MAVProxy,
# pymavlink scripts), so the vehicle tells the harness and a user's tool apart, as it tells
# two ground stations apart, and a notice said to the first ground station heard (a damaged
# parameter file) still reaches the user's tool when it connects.
HARNESS_SYSTEM_ID = 254


class _ObservedLink(Link):
    """A :class:`Link` that shows every message it receives to an observer first, so the
    state stays current while a command or a mission transfer is waiting for its answer."""

    def __init__(self, url: str, observer, **kw):
        super().__init__(url, **kw)
        self._observer = observer

    def recv(self, timeout: float = 0.0) -> list:
        msgs = super().recv(timeout)
        for m in msgs:
            self._observer(m)
        return msgs


def _describe_predicate(predicate) -> str:
    try:
        src = inspect.getsource(predicate).strip()
    except (OSError, TypeError):
        return getattr(predicate, "__name__", repr(predicate))
    if "lambda" in src:
        src = src[src.index("lambda"):]
        depth = 0
        for k, ch in enumerate(src):             # cut at the lambda's own end
            depth += ch in "([{"
            depth -= ch in ")]}"
            if depth < 0 or (depth == 0 and ch == ","):
                src = src[:k]
                break
    return src.strip()


# --- the vehicle ------------------------------------------------------------------------------
class SitlVehicle:
    """One simulated vehicle in lockstep, and a MAVLink client of it.

    Parameters
    ----------
    run_dir
        Where ``quadsitl up`` writes its logs (``plant.log``, ``autopilot.log``,
        ``truth.npy``, ``control.npy``, ``gcs.tlog``) and this object its ``up.log``.
    seed
        The plant's random seed (sensor noise, turbulence): same seed, same flight.
    vehicle, design_vehicle
        Vehicle files for the plant and for the controller's design (default the paper's).
    estimator
        ``"ekf"`` (the simulated sensors, as ``quadsitl up``) or ``"truth"``.
    initial_state
        A mapping as in an ``--initial-state`` file, or the path of one; the vehicle
        then starts there, in the air if it says ``airborne: true``.
    wind_m_s
        Steady wind (north, east, down) in m/s, the air's velocity in NED, set before
        the vehicle is handed over.
    speed
        Pace lockstep to this factor of real time (default: as fast as it runs).
    up_args
        Further ``quadsitl up`` arguments, e.g. ``("--variant", "no_gyro")``.
    params
        Autopilot parameters in force from the first frame, e.g. ``{"QS_POS_INT": 0}``
        (the vehicle's own state directory starts with them; :meth:`set_param` acts only
        once the vehicle runs).
    instance
        Run as this instance (its ports 4560+i, 14540+i, ...), waiting for its lock if
        another vehicle holds it; default: a free one, from the top of the range (30-39)
        first.
    state_dir
        The autopilot's state directory (its saved parameters), default
        ``RUN_DIR/state``; two vehicles given the same one share their parameters, as two
        starts of ``quadsitl up`` on one machine do.
    lockstep
        False: the vehicle runs in real time, as ``quadsitl up`` without ``--lockstep``
        (the waits still count simulated seconds).
    signing_key
        The 32-byte secret of a vehicle started with ``--signing-key`` (in ``up_args``):
        this object's link then signs what it sends.
    """

    def __init__(self, run_dir: str | Path, *, seed: int = 0, vehicle: str | Path | None = None,
                 design_vehicle: str | Path | None = None, estimator: str = "ekf",
                 initial_state=None, wind_m_s: tuple | None = None,
                 speed: float | None = None, up_args: tuple = (), params: dict | None = None,
                 lock_dir=None, instance: int | None = None,
                 state_dir: str | Path | None = None, lockstep: bool = True,
                 signing_key: bytes | None = None):
        if estimator not in ("ekf", "truth"):
            raise ValueError(f"estimator {estimator!r}: 'ekf' or 'truth'")
        self.run_dir = Path(run_dir)
        self.seed, self.estimator = seed, estimator
        self._wind = wind_m_s
        self._settings = dict(vehicle=vehicle, design_vehicle=design_vehicle,
                              initial_state=initial_state, speed=speed, up_args=tuple(up_args))
        self._lock_dir = lock_dir
        self._instance = instance
        self._lockstep = lockstep
        self._signing_key = signing_key
        self.state_dir = Path(state_dir) if state_dir is not None else self.run_dir / "state"
        self._params = dict(params or {})
        self.state = VehicleState()
        self.proc: subprocess.Popen | None = None
        self.link: _ObservedLink | None = None
        self.target: Target | None = None
        self.lease: InstanceLease | None = None
        self._up_log = None

    # --- where to connect ---------------------------------------------------------------------
    @property
    def instance(self) -> int:
        return self.lease.instance

    @property
    def system_id(self) -> int:
        return 1 + self.instance

    @property
    def api_port(self) -> int:
        return 14540 + self.instance

    @property
    def api_url(self) -> str:
        """The API port as MAVSDK names it (``System.connect`` / ``Mavsdk``)."""
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def pymavlink_url(self) -> str:
        """The API port for ``mavutil.mavlink_connection`` (and ``quadsitl ... --connect``)."""
        return f"udpin:127.0.0.1:{self.api_port}"

    @property
    def gcs_url(self) -> str:
        """The ground-station link, for a further ground tool (e.g. ``mavproxy.py
        --master=...``): it answers every peer that sends it a valid frame."""
        return f"udpout:127.0.0.1:{18570 + self.instance}"

    @property
    def ports(self) -> dict[str, int]:
        """The instance's ports by name (:data:`PORT_BASES`), all held for this vehicle;
        ``quadsitl up`` leaves "plant control" closed."""
        return instance_ports(self.instance)

    # --- lifetime -------------------------------------------------------------------------------
    def start(self) -> "SitlVehicle":
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.lease = InstanceLease(self._lock_dir, instance=self._instance)
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def _argv(self, gcs_port: int) -> list[str]:
        s = self._settings
        argv = [sys.executable, "-m", "gcs_tools.cli", "up",
                *(["--lockstep"] if self._lockstep else []),
                "--instance", str(self.instance), "--seed", str(self.seed),
                "--estimator", self.estimator, "--run-dir", str(self.run_dir)]
        if s["vehicle"]:
            argv += ["--vehicle", str(s["vehicle"])]
        if s["design_vehicle"]:
            argv += ["--design-vehicle", str(s["design_vehicle"])]
        if s["speed"]:
            argv += ["--speed", str(s["speed"])]
        init = s["initial_state"]
        if init is not None:
            if not isinstance(init, (str, Path)):
                path = self.run_dir / "initial_state.yaml"
                path.write_text(yaml.safe_dump(dict(init)))
                init = path
            argv += ["--initial-state", str(init)]
        # parameters a test sets must not persist into the next test's vehicle
        argv += [f"--autopilot-arg=--state-dir={self.state_dir}",
                 f"--autopilot-arg=--gcs-port={gcs_port}"]
        return argv + list(s["up_args"])

    def _start(self) -> None:
        if self._params:
            write_starting_params(self.state_dir, self.instance, self._params)
        self.link = _ObservedLink("udpin:127.0.0.1:0", self._observe, heartbeat=False,
                                  system_id=HARNESS_SYSTEM_ID,
                                  tlog=self.run_dir / "harness.tlog")
        self.link.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        if self._signing_key is not None:
            self.link.sign_with(self._signing_key, link_id=1)
        gcs_port = self.link.sock.getsockname()[1]
        self.argv = self._argv(gcs_port)
        self._up_log = open(self.run_dir / "up.log", "w")
        self.proc = subprocess.Popen(self.argv, stdout=self._up_log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        _LIVE.add(self)
        ready = self.run_dir / "ready-autopilot"
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not ready.exists():
            self._check_alive()
            if time.monotonic() > deadline:
                raise SitlError(f"the vehicle was not ready within {READY_TIMEOUT_S:.0f} s "
                                f"(logs in {self.run_dir})")
            time.sleep(0.05)
        hb = None
        deadline = time.monotonic() + 60.0
        while hb is None:
            for m in self.link.recv(0.1):
                if (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.system_id
                        and m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1):
                    hb = m
            self._check_alive()
            if hb is None and time.monotonic() > deadline:
                raise SitlError("no HEARTBEAT from the autopilot on the harness link")
        self.target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        self.state.note(hb, self.target.system, self.target.component)
        # The first start after an install compiles the model's kernels in the plant's
        # first frame (tens of seconds, while the autopilot already answers): wait for
        # the clock to run, so the commands below do not time out meanwhile.
        deadline = time.monotonic() + READY_TIMEOUT_S
        while self.state.t_s < 0.1:
            self.pump(0.1)
            if time.monotonic() > deadline:
                raise SitlError(f"the simulation did not start within {READY_TIMEOUT_S:.0f} s")
        # Telemetry runs on the wall clock, and in lockstep 10-20 simulated seconds pass
        # per wall second: ask this link for the state at 50 Hz (10 Hz for the landed
        # state, which is also sent at once when it changes), so a wait sees the vehicle
        # every few tenths of a simulated second.
        for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
                           (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0),
                           (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0)):
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        if self._wind is not None:
            self.set_wind(*self._wind)

    def _observe(self, m) -> None:
        if self.target is not None:
            self.target.note(m)
            self.state.note(m, self.target.system, self.target.component)

    def _check_alive(self) -> None:
        if self.proc is not None and self.proc.poll() is not None:
            raise SitlError(f"quadsitl up exited with status {self.proc.returncode}:\n"
                            + self.log_tail())

    def close(self) -> None:
        """Stop the simulator (SIGTERM, then SIGKILL) and free its ports and instance."""
        _LIVE.discard(self)
        _stop(self.proc)
        if self.link is not None:
            self.link.close()
            self.link = None
        if self._up_log is not None:
            self._up_log.close()
            self._up_log = None
        if self.lease is not None:
            self.lease.release()

    def __enter__(self) -> "SitlVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- logs -------------------------------------------------------------------------------------
    def log_tail(self, lines: int = 15) -> str:
        """The last lines of each process log of this run."""
        return _log_tail(self.run_dir, ("up.log", "plant.log", "autopilot.log"), lines)

    def stop(self) -> None:
        """Stop the simulator and keep its run directory, so its logs are complete."""
        self.close()

    def truth(self):
        """The plant's truth log (a NumPy structured array; see ``truth.json``).

        The plant writes it in blocks, so it is complete after :meth:`stop`; while the
        vehicle runs it holds what has been written so far.
        """
        import numpy as np
        return np.load(self.run_dir / "truth.npy")

    def control(self):
        """The autopilot's control log (``control.npy``: its estimate, references and
        commands every frame), complete after :meth:`stop` like :meth:`truth`."""
        import numpy as np
        return np.load(self.run_dir / "control.npy")

    # --- time and waiting ---------------------------------------------------------------------
    @property
    def sim_time_s(self) -> float:
        return self.state.t_s

    def pump(self, timeout: float = 0.02) -> None:
        """Take in what the vehicle sent (within ``timeout`` wall seconds)."""
        self.link.recv(timeout)
        self._check_alive()

    def wait_until(self, predicate, *, sim_s: float, what: str | None = None,
                   wall_s: float | None = None) -> VehicleState:
        """Wait until ``predicate(state)`` holds, for at most ``sim_s`` simulated seconds.

        Raises :class:`WaitTimeout` naming what did not happen and the vehicle's state.
        ``wall_s`` (default: generous, from ``sim_s``) only catches a stalled simulator.
        """
        # first take in everything that arrived while the caller was busy (the socket
        # keeps it in order), so the predicate never judges a stale state
        self.pump(0.0)
        start = self.state.t_s
        limit = wall_s if wall_s is not None else 120.0 + 2.0 * sim_s
        wall_deadline = time.monotonic() + limit
        while True:
            if predicate(self.state):
                return self.state
            if self.state.t_s - start >= sim_s:
                raise WaitTimeout(f"{what or _describe_predicate(predicate)}: did not happen "
                                  f"within {sim_s:g} s of simulated time ({self.state.describe()})")
            if time.monotonic() > wall_deadline:
                raise WaitTimeout(f"{what or _describe_predicate(predicate)}: the vehicle's "
                                  f"clock stopped at {self.state.t_s:.2f} s (no progress in "
                                  f"{limit:.0f} s of wall time; logs in {self.run_dir})")
            self.pump(0.02)

    def run_for(self, sim_s: float) -> VehicleState:
        """Let ``sim_s`` simulated seconds pass."""
        end = self.state.t_s + sim_s
        return self.wait_until(lambda s: s.t_s >= end, sim_s=sim_s + 5.0,
                               what=f"run for {sim_s:g} s")

    # --- commands -------------------------------------------------------------------------------
    def command(self, command: int, *params, component: int | None = None):
        """COMMAND_LONG until its COMMAND_ACK; :class:`CommandRefused` unless ACCEPTED."""
        target = self.target if component is None else Target(self.target.system, component,
                                                              self.target.heartbeat)
        since = len(self.target.statustexts)
        cmd = run_command(self.link, target, command, params)
        self._check_alive()
        if not cmd.accepted:
            why = self.target.last_refusal(since)
            raise CommandRefused(cmd.describe() + (f" ({why})" if why else ""))
        return cmd

    def arm(self, *, retry_sim_s: float = 60.0) -> None:
        """Arm, retrying while the pre-arm checks refuse (the estimator converging),
        for up to ``retry_sim_s`` simulated seconds."""
        end = self.state.t_s + retry_sim_s
        while True:
            try:
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                break
            except CommandRefused:
                if self.state.t_s >= end:
                    raise
                self.run_for(1.0)
        self.wait_until(lambda s: s.armed, sim_s=5.0, what="armed in the heartbeat")

    def disarm(self, *, force: bool = False) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, alt_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (arm first, as on PX4).

        NAV_TAKEOFF's param7 is an altitude above mean sea level (PX4, MAVSDK): home's
        altitude from HOME_POSITION is added.
        """
        self._need_home()
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     self.state.home_alt_m + float(alt_m))

    def _need_home(self) -> None:
        if math.isnan(self.state.home_alt_m):
            self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            self.wait_until(lambda s: not math.isnan(s.home_alt_m), sim_s=5.0,
                            what="HOME_POSITION after MAV_CMD_REQUEST_MESSAGE")

    def set_mode(self, name: str) -> None:
        """A PX4 mode by QGroundControl's name: 'hold', 'position', 'mission', 'land', ..."""
        if name not in px4.MODES:
            raise ValueError(f"mode {name!r}: one of {', '.join(px4.MODES)}")
        command, params = set_mode_command(self.target, name)
        self.command(command, *params)

    def land(self) -> None:
        self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def return_to_launch(self) -> None:
        self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def inject_failure(self, unit: int, failure_type: int, instance: int = 0) -> None:
        """MAV_CMD_INJECT_FAILURE (FAILURE_UNIT_*, FAILURE_TYPE_*, instance; 0 = all)."""
        self.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, failure_type, instance)

    # --- missions -------------------------------------------------------------------------------
    def upload_mission(self, mission) -> None:
        """Upload a ``.plan`` or ``QGC WPL 110`` file (mission, fence and rally points),
        or a list of :class:`gcs_tools.mission_transfer.WireItem`."""
        from .mission_transfer import Status, Upload, run_transfer
        from .planfile import read_plan_file
        if isinstance(mission, (str, Path)):
            lists = {k: v for k, v in read_plan_file(mission).lists().items() if v or k == 0}
        else:
            lists = {mavlink.MAV_MISSION_TYPE_MISSION: list(mission)}
        for mission_type, items in lists.items():
            transfer = run_transfer(self.link, Upload(self.target.system, self.target.component,
                                                      mission_type, list(items)))
            if transfer.status is not Status.SUCCESS:
                raise CommandRefused(f"mission upload failed: {transfer.reason()}")

    # --- parameters, wind -------------------------------------------------------------------------
    def _param_exchange(self, msg, name: str, component: int, attempts: int, wait_s: float):
        for _ in range(attempts):
            self.link.send(msg, self.target.system)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline:
                for m in self.link.recv(0.05):
                    if (m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == self.target.system
                            and m.get_srcComponent() == component
                            and m.param_id.rstrip("\x00") == name):
                        return m
            self._check_alive()
        return None

    def get_param(self, name: str, *, component: int | None = None) -> float:
        comp = self.target.component if component is None else component
        msg = self.link.mav.param_request_read_encode(self.target.system, comp, name.encode(), -1)
        m = self._param_exchange(msg, name, comp, 10, 0.5)
        if m is None:
            raise CommandRefused(f"no PARAM_VALUE for {name} from component {comp}")
        return m.param_value

    def set_param(self, name: str, value: float, *, component: int | None = None) -> float:
        """PARAM_SET, and the value in force from the echo; :class:`CommandRefused` if the
        vehicle kept another value (read-only, out of range)."""
        comp = self.target.component if component is None else component
        msg = self.link.mav.param_set_encode(self.target.system, comp, name.encode(),
                                             float(value), mavlink.MAV_PARAM_TYPE_REAL32)
        m = self._param_exchange(msg, name, comp, 5, 1.0)
        if m is None:
            raise CommandRefused(f"no PARAM_VALUE echo for {name} from component {comp}")
        if not math.isclose(m.param_value, value, rel_tol=1e-6, abs_tol=1e-6):
            raise CommandRefused(f"{name} = {value!r} refused: the vehicle kept {m.param_value!r}")
        return m.param_value

    def set_sim(self, name: str, value: float) -> float:
        """A plant SIM_* parameter (wind, gusts, noise, battery, motors), routed by the autopilot."""
        return self.set_param(name, value, component=PLANT_COMPONENT)

    def set_wind(self, north_m_s: float, east_m_s: float, down_m_s: float = 0.0) -> None:
        """Steady wind: the air's velocity in NED (``(4, 0, 0)`` blows toward the north)."""
        speed = math.hypot(north_m_s, east_m_s)
        # SIM_WIND_DIR is where the wind comes from, as a weather report gives it
        from_deg = math.degrees(math.atan2(-east_m_s, -north_m_s)) % 360.0 if speed else 0.0
        self.set_sim("SIM_WIND_DIR", from_deg)
        self.set_sim("SIM_WIND_VD", down_m_s)
        self.set_sim("SIM_WIND_SPD", speed)

    # --- where it is ----------------------------------------------------------------------------
    def distance_from_home_m(self, *, vertical: bool = False) -> float:
        """Horizontal (or 3-D with ``vertical=True``) distance of the estimate from home."""
        self._need_home()
        if math.isnan(self.state.position_ned_m[0]):
            self.wait_until(lambda s: not math.isnan(s.position_ned_m[0]), sim_s=5.0,
                            what="a LOCAL_POSITION_NED")
        p, h = self.state.position_ned_m, self.state.home_ned_m
        d = [p[k] - h[k] for k in range(3 if vertical else 2)]
        return math.sqrt(sum(x * x for x in d))


# --- the plant alone --------------------------------------------------------------------------
# python -m sitl options SitlPlant sets from its own arguments
_PLANT_OWN_OPTIONS = ("--instance", "--port", "--control-port", "--run-dir", "--seed",
                      "--lockstep", "--speed", "--vehicle", "--initial-state")


class SitlPlant:
    """The plant process alone (``python -m sitl``), for an autopilot developer who brings
    their own autopilot, or a test that plays it.

    The plant of instance N is system 1+N, PX4's layout. On :attr:`port` (HIL, 4560+N) it
    sends its frames (HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, ...) to the first address
    whose HEARTBEAT or HIL_ACTUATOR_CONTROLS comes from system 1+N, component 1, and in
    lockstep waits for each frame's answer. On :attr:`control_port` (4600+N) it serves its
    SIM_* parameters and commands to any tool. The instance is leased when the object is
    made, so the ports are known before the plant starts (to configure the autopilot with);
    :meth:`close` stops the plant and releases the instance, started or not::

        with SitlPlant("runs/p1", seed=3, plant_args=("--duration", 2.0)) as plant:
            run_my_autopilot(system_id=plant.system_id, plant_port=plant.port)
            assert plant.wait(60) == 0
        log = plant.truth()

    Parameters
    ----------
    run_dir
        Where the plant writes its truth log (``truth.npy``, ``truth.json``) and this
        object the plant's output (``plant.log``).
    seed, vehicle, initial_state, speed, lockstep, instance, lock_dir
        As for :class:`SitlVehicle` (``lockstep=False``: real time, or ``speed`` times it).
    plant_args
        Further ``python -m sitl`` arguments, e.g. ``("--duration", 1.5)`` (the plant
        exits after that much simulated time) or ``("--actuator-timeout", 0.25)``.
    """

    def __init__(self, run_dir: str | Path, *, seed: int = 0, vehicle: str | Path | None = None,
                 initial_state=None, speed: float | None = None, lockstep: bool = True,
                 plant_args: tuple = (), instance: int | None = None, lock_dir=None):
        self.plant_args = tuple(str(a) for a in plant_args)
        for arg in self.plant_args:
            if arg.split("=", 1)[0] in _PLANT_OWN_OPTIONS:
                raise ValueError(f"plant_args: {arg} is set by SitlPlant's own arguments")
        self.run_dir = Path(run_dir)
        self.seed, self.lockstep, self.speed = seed, lockstep, speed
        self._vehicle, self._initial_state = vehicle, initial_state
        self.proc: subprocess.Popen | None = None
        self._log = None
        self.lease = InstanceLease(lock_dir, instance=instance)

    # --- where to connect ---------------------------------------------------------------------
    @property
    def instance(self) -> int:
        return self.lease.instance

    @property
    def system_id(self) -> int:
        """The plant's system id, 1+instance: its autopilot must speak as this system,
        component 1 (MAV_COMP_ID_AUTOPILOT1)."""
        return 1 + self.instance

    @property
    def port(self) -> int:
        """The HIL port, where the autopilot sends to."""
        return PORT_BASES["plant HIL"] + self.instance

    @property
    def control_port(self) -> int:
        """The port serving the SIM_* parameters and commands (component 25) to any tool."""
        return PORT_BASES["plant control"] + self.instance

    # --- lifetime -------------------------------------------------------------------------------
    def _argv(self) -> list[str]:
        argv = [sys.executable, "-m", "sitl", "--instance", str(self.instance),
                "--port", str(PORT_BASES["plant HIL"]), "--control-port", str(self.control_port),
                "--seed", str(self.seed), "--run-dir", str(self.run_dir)]
        if self.lockstep:
            argv.append("--lockstep")
        if self.speed:
            argv += ["--speed", str(self.speed)]
        if self._vehicle:
            argv += ["--vehicle", str(self._vehicle)]
        init = self._initial_state
        if init is not None:
            if not isinstance(init, (str, Path)):
                path = self.run_dir / "initial_state.yaml"
                path.write_text(yaml.safe_dump(dict(init)))
                init = path
            argv += ["--initial-state", str(init)]
        return argv + list(self.plant_args)

    def start(self) -> "SitlPlant":
        """Start the plant; returns once it listens on both ports (the first start after
        an install compiles the model's kernels first), or raises :class:`SitlError` with
        its log's last lines if it exits before."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        try:
            self.argv = self._argv()
            self._log = open(self.run_dir / "plant.log", "w")
            self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
            _LIVE.add(self)
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not _udp_bound((self.port, self.control_port)):
                if self.proc.poll() is not None:
                    raise SitlError(f"python -m sitl exited with status {self.proc.returncode}:"
                                    "\n" + self.log_tail())
                if time.monotonic() > deadline:
                    raise SitlError(f"the plant did not listen on UDP {self.port} within "
                                    f"{READY_TIMEOUT_S:.0f} s (log in {self.run_dir})")
                time.sleep(0.01)
        except BaseException:
            self.close()
            raise
        return self

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self, timeout: float = 60.0) -> int:
        """The exit status, once the plant has exited (e.g. its ``--duration`` passed);
        ``subprocess.TimeoutExpired`` after ``timeout`` wall seconds."""
        return self.proc.wait(timeout)

    def close(self) -> None:
        """Stop the plant (SIGTERM, then SIGKILL), free its ports and release its instance."""
        _LIVE.discard(self)
        _stop(self.proc)
        if self._log is not None:
            self._log.close()
            self._log = None
        self.lease.release()

    def __enter__(self) -> "SitlPlant":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- logs -------------------------------------------------------------------------------------
    def output(self) -> str:
        """The plant's output (``plant.log``) so far."""
        return (self.run_dir / "plant.log").read_text(errors="replace")

    def log_tail(self, lines: int = 15) -> str:
        """The last lines of the plant's output."""
        return _log_tail(self.run_dir, ("plant.log",), lines)

    @property
    def truth_path(self) -> Path:
        return self.run_dir / "truth.npy"

    def truth(self):
        """The truth log (a NumPy structured array; see ``truth.json``), complete once the
        plant has exited or been closed."""
        import numpy as np
        return np.load(self.truth_path)

    def truth_bytes(self) -> bytes:
        """The truth log file's bytes: lockstep runs of one seed and one exchange give the
        same bytes."""
        return self.truth_path.read_bytes()


_LIVE: set = set()


@atexit.register
def _close_all() -> None:
    for v in list(_LIVE):
        v.close()
