"""The closed loop in one process: plant and autopilot objects, MAVLink bytes through memory.

``quadsitl up --lockstep`` runs the plant (:class:`sitl.server.PlantServer`) and
the autopilot (:class:`autopilot.app.Autopilot` with its ground-station face
:class:`autopilot.gcs.GcsFace`) as two processes over loopback UDP.  Here the
same three objects run in one process, and only the transport below their
links changes: a :class:`~gcs_tools.memwire.MemoryWire` at the addresses the
processes bind, passed to each by its constructor.  Every frame is the same
bytes, packed by the same encoders and parsed by the same decoders::

    PlantServer ──frame datagram──▶ wire ──▶ Autopilot (HilTap, control step)
         ▲                                        │ HIL_ACTUATOR_CONTROLS
         └──────────────── wire ◀─────────────────┘
    GroundLink ◀── wire ──▶ GcsFace "api" link (mission, parameters, MANUAL_CONTROL)

:class:`InProcessLoop` is single-threaded and deterministic.  Per frame, in
the order the lockstep processes keep (``PlantServer._run_lockstep``,
``Autopilot.run``):

1. the plant encodes the frame at its time and sends it to the associated
   autopilot (the sensors draw their noise here, once per frame);
2. the autopilot takes what is pending on its HIL link (the frame: control
   step, answer), then on its ground-station links, then runs the face's idle
   turn (telemetry, protocol time-outs);
3. the plant takes the answer (and whatever else is pending), logs the truth row
   when due and runs the physics one frame.

Time is the plant's simulated clock.  The face's clock (:class:`LoopClock`,
the process's wall clock) advances by one frame period per frame and, while
the simulation is held between :meth:`InProcessLoop.run_to` calls, by what a
ground-side script waits (:meth:`GroundLink.recv`), so a script's time-outs
and retries still come to an end.  Nothing reads the wall clock to decide
anything, nothing sleeps.

A ground-side script acts while the simulation is held, exactly as a scenario
holds ``quadsitl up --lockstep`` with the plant's ``SIM_PAUSE_AT``
(:mod:`gcs_tools.scenarios.session`): what it sends acts from the next frame.
Given the same seed, vehicle files and inputs at the same simulated times, the
truth log is bit-identical to the two-process lockstep run's
(``tests/inprocess/test_inprocess_vs_lockstep.py``).

This module composes ``sitl`` and ``autopilot`` objects, which only a ground
tool may do (each of the two packages imports nothing of the other at run
time); ``tests/test_package_boundaries.py`` allows it here.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

from autopilot.app import Autopilot, AutopilotConfig
from autopilot.gcs import GcsConfig, GcsFace
from sitl.plant import DEFAULT_HOME, InitialState, Plant
from sitl.server import ServerConfig, PlantServer

from .link import GCS_COMPONENT_ID, GCS_SYSTEM_ID, is_vehicle_heartbeat
from .memwire import MemoryPort, MemoryWire

log = logging.getLogger(__name__)

HOST = "127.0.0.1"
AUTOPILOT_HIL_PORT = 0              # the label of the autopilot's HIL end (UDP: a free port)
MAX_PUMP_TURNS = 1000               # a held exchange that never settles is a bug: stop


class LoopError(RuntimeError):
    """The in-process loop cannot go on (an unanswered frame, an exchange that never ends)."""


class LoopClock:
    """The face's clock in the loop: seconds that move only when the loop moves them."""

    def __init__(self, t0_s: float = 0.0):
        self.t_s = float(t0_s)

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


@dataclass(frozen=True)
class Addresses:
    """Where each end sits on the wire: the addresses the processes use over UDP."""
    plant: tuple
    autopilot_hil: tuple
    gcs_local: tuple                # the face's "gcs" link (UDP 18570+i)
    gcs_remote: tuple               # where it sends (QGroundControl's 14550)
    api_local: tuple                # the face's "api" link (UDP 14580+i)
    api_remote: tuple               # where it sends: the ground link (14540+i)

    @classmethod
    def for_instance(cls, i: int) -> "Addresses":
        return cls((HOST, 4560 + i), (HOST, AUTOPILOT_HIL_PORT), (HOST, 18570 + i),
                   (HOST, 14550), (HOST, 14580 + i), (HOST, 14540 + i))


class InProcessLoop:
    """Plant, autopilot and face on one :class:`MemoryWire`, stepped frame by frame.

    Build it from the objects (:meth:`__init__`) or from what ``quadsitl up``
    takes (:meth:`build`).  ``run_to(t_s)`` advances to a simulated time,
    ``ground()`` opens a ground station's link to the face, ``close()`` ends the
    run and closes the truth log.
    """

    def __init__(self, plant: Plant, server_cfg: ServerConfig, autopilot_cfg: AutopilotConfig,
                 schedule, gcs_cfg: GcsConfig | None = None):
        if not server_cfg.lockstep:
            raise ValueError("the in-process loop is lockstep: ServerConfig(lockstep=True)")
        i = autopilot_cfg.instance
        if server_cfg.system_id != 1 + i:
            raise ValueError(f"plant system id {server_cfg.system_id} is not the autopilot's "
                             f"(1 + instance {i})")
        self.addresses = a = Addresses.for_instance(i)
        if (autopilot_cfg.plant_host, autopilot_cfg.plant_port + i) != a.plant:
            raise ValueError("the autopilot's plant address must be the default "
                             f"{a.plant[0]}:{a.plant[1]} in process")
        self.wire = MemoryWire()
        self.clock = LoopClock()
        self.server = PlantServer(plant, server_cfg, transport=self.wire.port(a.plant))
        self.plant = plant
        self.ap = Autopilot(autopilot_cfg, schedule, hil=self.wire.port(a.autopilot_hil))
        gcs_cfg = gcs_cfg or GcsConfig(instance=i, persist_params=False)
        if gcs_cfg.instance != i:
            raise ValueError(f"GcsConfig instance {gcs_cfg.instance} is not {i}")
        self.face = GcsFace(self.ap, gcs_cfg, clock=self.clock,
                            transports={"gcs": self.wire.port(a.gcs_local),
                                        "api": self.wire.port(a.api_local)})
        self._gcs_handlers = self.face.extra_sockets()
        self._frame_s = plant.frame_us * 1e-6
        self._started = False
        self._frame_out = False          # the current frame is already on the wire
        self._grounds: list[GroundLink] = []
        self.closed = False

    @classmethod
    def build(cls, *, seed: int = 0, estimator: str = "ekf", instance: int = 0,
              vehicle=None, design_vehicle=None, variant: str | None = None,
              initial_state: InitialState | None = None, takeoff_alt_m: float | None = None,
              hold_heading_deg: float | None = None, run_dir: Path | None = None,
              duration_s: float = math.inf, schedule=None,
              home: tuple = DEFAULT_HOME, state_dir: Path | None = None) -> "InProcessLoop":
        """The loop ``quadsitl up --lockstep`` would run for these options: the plant's
        seed is ``seed + instance`` (as the launcher passes it), the controller is designed
        on ``design_vehicle or vehicle``, an initial state starts the autopilot airborne.
        ``takeoff_alt_m`` is the autopilot's ``--takeoff``; ``schedule`` a designed one;
        ``home`` the plant's (lat_deg, lon_deg, alt_m), its NED origin on the ground;
        ``state_dir`` the autopilot's ``--state-dir``: its parameters are read from there
        at the start and kept there (without one, nothing is read or kept)."""
        from autopilot.schedule import design_schedule
        from sitl.model import load_vehicle
        from sitl.plant import Rates
        run_dir = Path(run_dir) if run_dir is not None else None
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
        plant = Plant(load_vehicle(vehicle), seed=seed + instance, rates=Rates(),
                      home=tuple(home), initial=initial_state, variant=variant)
        server_cfg = ServerConfig(port=4560 + instance, system_id=1 + instance, lockstep=True,
                                  duration_s=duration_s, run_dir=run_dir)
        ap_cfg = AutopilotConfig(instance=instance, estimator=estimator,
                                 start_airborne=initial_state is not None,
                                 auto_takeoff_alt_m=takeoff_alt_m,
                                 hold_heading_deg=hold_heading_deg, run_dir=run_dir)
        if schedule is None:
            schedule = design_schedule(design_vehicle or vehicle)
        gcs_cfg = GcsConfig(instance=instance, run_dir=run_dir,
                            state_dir=None if state_dir is None else str(state_dir),
                            persist_params=state_dir is not None)
        return cls(plant, server_cfg, ap_cfg, schedule, gcs_cfg)

    # --- time ---------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.plant.time_s

    def run_to(self, t_s: float) -> str:
        """Run frames until the simulated time reaches ``t_s`` (a whole frame at or past it),
        the plant's ``duration_s``, or a SIM_PAUSE_AT hold; returns which."""
        target_us = round(t_s * 1e6) if math.isfinite(t_s) else math.inf
        duration = self.server.cfg.duration_s
        end_us = round(duration * 1e6) if math.isfinite(duration) else math.inf
        self._start()
        plant, server = self.plant, self.server
        while True:
            if plant.time_us >= end_us:
                return "duration reached"
            if plant.time_us >= target_us:
                return "time reached"
            if server.held():
                return "held by SIM_PAUSE_AT"
            self.step()

    def run(self) -> str:
        """Run to the plant's ``duration_s`` (or a SIM_PAUSE_AT hold)."""
        return self.run_to(math.inf)

    def step(self) -> None:
        """One frame: sensors out, the autopilot's turn, the answer in, physics."""
        self._start()
        server = self.server
        self.clock.advance(self._frame_s)
        sent = self._frame_out or server.send_frame()   # False: withheld by SIM_DROP_FOR
        self._frame_out = False
        if not sent:
            self._autopilot_turn()
            server.advance_dropped()
            return
        self._autopilot_turn()
        server.serve_pending()
        if not server.answered():
            raise LoopError(f"the autopilot did not answer the frame at t="
                            f"{self.plant.time_s:.3f} s (not associated with the plant?)")
        server.advance()

    def _start(self) -> None:
        """The processes' start: the plant has its first frame ready, the autopilot says
        hello (its HEARTBEAT associates it), the plant sends it that frame."""
        if self._started:
            return
        if self.closed:
            raise LoopError("the loop is closed")
        self._started = True
        server = self.server
        if server.held():
            # the UDP plant holds before it encodes frame 0: the hello waits for the frame
            self.ap.say_hello()
            server.serve_pending()
            return
        # frame 0 is encoded before the autopilot is known (not sent: no peer yet), or
        # withheld by SIM_DROP_FOR; the heartbeat associates it, and the frame goes out
        self._frame_out = server.send_frame()
        self.ap.say_hello()
        server.serve_pending()

    def _autopilot_turn(self) -> None:
        """One turn of ``Autopilot.run``'s loop: HIL link, ground links, the face's idle."""
        ap = self.ap
        for msgs, addr in ap.hil.datagrams_pending():
            ap.hil_datagram(msgs, addr)  # the listeners (the face's HilTap) and the handler
        for link, handler in self._gcs_handlers:
            for msgs, addr in link.datagrams_pending():
                handler(msgs, addr)
        self.face.on_idle()

    # --- ground side ----------------------------------------------------------------------------
    def ground(self, system_id: int = GCS_SYSTEM_ID,
               component_id: int = GCS_COMPONENT_ID) -> "GroundLink":
        """A ground station on the face's API link (where MAVSDK and pymavlink scripts sit,
        UDP 14540+i), as pymavlink speaks it."""
        if self._grounds:
            raise LoopError("one ground link per loop (it takes the API link's remote address)")
        g = GroundLink(self, self.wire.port(self.addresses.api_remote),
                       self.addresses.api_local, system_id, component_id)
        self._grounds.append(g)
        return g

    def pump(self) -> None:
        """While held: let the autopilot and the plant answer what is pending, until the
        wire is quiet (parameter lists, mission transfers, commands routed to the plant)."""
        self._start()
        a = self.addresses
        ports = [self.wire.ports[x] for x in (a.plant, a.autopilot_hil, a.gcs_local,
                                               a.api_local)]
        for _ in range(MAX_PUMP_TURNS):
            self._autopilot_turn()
            self.server.serve_pending()
            if not any(p.pending() for p in ports):
                return
        raise LoopError(f"the exchange did not settle in {MAX_PUMP_TURNS} turns")

    def close(self) -> None:
        """End the run: the truth and control logs closed, every link closed."""
        if self.closed:
            return
        self.closed = True
        self.face.close()
        self.ap.hil.close()
        if self.ap.log is not None:
            self.ap.log.close()
        self.server.close()
        for g in self._grounds:
            g.port.close()
        log.info("in-process loop stopped at t=%.3f s: %d frames, %d datagrams to no one",
                 self.plant.time_s, self.plant.status.frames, self.wire.undelivered)

    def __enter__(self) -> "InProcessLoop":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _PortFile:
    """The file a pymavlink MAVLink object writes to: each write is one datagram."""

    def __init__(self, port: MemoryPort, remote: tuple):
        self.port = port
        self.remote = remote

    def write(self, data) -> int:
        self.port.sendto(bytes(data), self.remote)
        return len(data)


class GroundLink:
    """A ground station's MAVLink 2 link to the face, in memory.

    ``mav`` is a pymavlink ``MAVLink`` object whose file is the wire, so
    ``link.mav.send(msg)`` and the ``*_send`` helpers work as with a UDP
    connection; ``send``, ``recv`` and ``clock`` are those of
    :class:`gcs_tools.link.Link`, so the ground tools' protocol drivers
    (:func:`gcs_tools.mission_transfer.run_transfer`,
    :func:`gcs_tools.vehicle.run_command`) run on it unchanged.  It sends no
    heartbeat of its own (a script that wants the datalink watched sends them).
    """

    def __init__(self, loop: InProcessLoop, port: MemoryPort, remote: tuple,
                 system_id: int, component_id: int):
        self.loop = loop
        self.port = port
        self.clock = loop.clock
        self.mav = mavlink.MAVLink(_PortFile(port, remote), srcSystem=system_id,
                                   srcComponent=component_id)
        self.mav.robust_parsing = True
        self.bad_frames = 0
        self._listeners: list = []

    def add_listener(self, listener) -> None:
        """``listener(msg)`` is called with every message this link receives, whoever
        reads it (as :meth:`gcs_tools.link.Link.add_listener`)."""
        self._listeners.append(listener)

    def send(self, msg, target_system: int | None = None) -> None:
        """Pack and send ``msg`` to the face (``target_system`` as in Link.send)."""
        self.mav.send(msg)

    def recv(self, timeout: float = 0.0) -> list:
        """What the face (and, routed, the plant) sends back; when nothing came, the face's
        clock moves on by ``timeout`` (the simulation stays held) and it is asked again."""
        out = self._take()
        if not out and timeout > 0.0:
            self.loop.clock.advance(timeout)
            out = self._take()
        return out

    def _take(self) -> list:
        self.loop.pump()
        out = []
        mav = self.mav
        while True:
            got = self.port.recv()
            if got is None:
                return out
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = mav.parse_buffer(got[0]) or []
            except Exception:                      # noqa: BLE001 - as Link: never stop on input
                self.bad_frames += 1
                msgs = []
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                else:
                    for listener in self._listeners:
                        listener(m)
                    out.append(m)

    def wait_vehicle(self, system_id: int | None = None, timeout: float = 30.0):
        """The first autopilot HEARTBEAT (of ``system_id`` if given) within ``timeout`` s of
        the face's clock; None if none came."""
        deadline = self.clock() + timeout
        while self.clock() < deadline:
            for m in self.recv(0.1):
                if (m.get_type() == "HEARTBEAT" and is_vehicle_heartbeat(m)
                        and m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
                        and (system_id is None or m.get_srcSystem() == system_id)):
                    return m
        return None

    def close(self) -> None:
        self.port.close()
