"""A scenario's vehicle, flown through MAVLink only: as two processes, or in one.

:class:`Session` starts ``quadsitl up --lockstep`` as real processes (the
plugin's :class:`~gcs_tools.testing.SitlVehicle`) and talks to the vehicle
like any user script: pymavlink frames on a ground-station link, the plant's
SIM_* parameters through the autopilot's routing
(component 25), modes by PX4's custom_mode.  Time is the vehicle's:
``time_boot_ms`` of its telemetry, which is the plant's simulated clock.

:class:`InProcessSession` flies the same script on the in-process loop
(:class:`gcs_tools.inprocess.InProcessLoop`): the same plant, autopilot and
face objects, the same MAVLink bytes, through memory.  The simulation moves only
when the script waits (:meth:`~InProcessSession.pump`,
:meth:`~InProcessSession.wait_until`), by the simulated time it waits, and a
script's own cadence (a stick stream every 20 ms) is kept on the session's
:meth:`clock`, so a run is a function of its seed and script alone, and
repeats bit for bit.  Over two processes the script runs beside a simulation
paced by the machine, so its inputs land on whatever frame the wall clock
gives.

Both share what a script does on the link (:class:`VehicleSession`): commands,
modes, parameters, the plant's exact holds (``SIM_PAUSE_AT``), sticks,
missions and the logs.
"""

from __future__ import annotations

import abc
import math
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from ..testing import SitlError, SitlVehicle, write_starting_params
from ..vehicle import Target, run_command, set_mode_command

PLANT_COMPONENT = 25


class ScenarioError(RuntimeError):
    """The scenario could not be flown (the vehicle refused, a process died, a timeout)."""


class VehicleSession(abc.ABC):
    """What a scenario does on the vehicle's link, whichever way the vehicle runs.

    A subclass provides ``link`` (:class:`gcs_tools.link.Link` or the in-process
    loop's :class:`~gcs_tools.inprocess.GroundLink`: ``send``, ``recv``, ``mav``,
    ``clock``), ``target``, ``run_dir``, and :meth:`pump` and :meth:`wait_until`
    on its own time."""

    link = None
    target: Target | None = None

    def __init__(self, run_dir: Path, *, estimator: str = "truth", variant: str | None = None,
                 initial_state: dict | None = None, speed: float | None = None,
                 seed: int = 0, hold_heading_deg: float | None = 0.0,
                 autopilot_args: tuple = (), params: dict | None = None,
                 design_variant: str | None = None):
        """The run's options, the same for both ways of running it: the plant's model
        ``variant`` and the controller's ``design_variant``, an ``initial_state`` mapping
        (as an ``--initial-state`` file) held at ``hold_heading_deg``, the starting
        autopilot ``params``; ``speed`` and ``autopilot_args`` are the processes'."""
        self.run_dir = Path(run_dir)
        self.estimator, self.variant, self.design_variant = estimator, variant, design_variant
        self.initial_state, self.hold_heading_deg = initial_state, hold_heading_deg
        self.speed, self.seed = speed, seed
        self.autopilot_args, self.params = tuple(autopilot_args), params
        self.t_s = 0.0                      # the vehicle's time, as far as the script knows
        self.latest: dict = {}              # the newest message of each type

    def clock(self) -> float:
        """The script's clock: what its own time-outs and cadences count in."""
        return self.link.clock()

    def _note(self, msgs) -> None:
        for m in msgs:
            if m.get_srcSystem() != self.target.system:
                continue
            self.target.note(m)
            self.latest[m.get_type()] = m
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None and m.get_srcComponent() == self.target.component:
                self.t_s = max(self.t_s, tb * 1e-3)

    @abc.abstractmethod
    def pump(self, timeout: float = 0.02) -> list:
        """Let ``timeout`` s pass on the session's time; what the vehicle sent meanwhile."""

    @abc.abstractmethod
    def wait_until(self, t_s: float, every=None, wall_timeout: float = 600.0) -> None:
        """Until the vehicle's clock reaches ``t_s``, calling ``every()`` between waits."""

    # --- commands and parameters ----------------------------------------------------------
    def command(self, command: int, *params) -> None:
        cmd = run_command(self.link, self.target, command, params)
        if not cmd.accepted:
            raise ScenarioError(f"command {command} refused: {cmd.describe()} "
                                f"{self.target.last_refusal()}")

    def set_mode(self, name: str) -> None:
        command, params = set_mode_command(self.target, name)
        self.command(command, *params)

    def set_param(self, name: str, value: float, component: int | None = None) -> float:
        """PARAM_SET and wait for the echo; returns the value in force."""
        comp = self.target.component if component is None else component
        mav = self.link.mav
        msg = mav.param_set_encode(self.target.system, comp, name.encode(), float(value),
                                   mavlink.MAV_PARAM_TYPE_REAL32)
        for _ in range(5):
            self.link.send(msg, self.target.system)
            deadline = self.clock() + 1.0
            while self.clock() < deadline:
                for m in self.link.recv(0.1):
                    if (m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == comp
                            and m.param_id.rstrip("\x00") == name):
                        if not math.isclose(m.param_value, value, rel_tol=1e-6, abs_tol=1e-6):
                            raise ScenarioError(f"{name} = {value} refused (kept "
                                                f"{m.param_value})")
                        return m.param_value
        raise ScenarioError(f"no PARAM_VALUE echo for {name}")

    def set_sim(self, name: str, value: float) -> float:
        """A plant SIM_* parameter, through the autopilot's MAVLink routing."""
        return self.set_param(name, value, PLANT_COMPONENT)

    def read_param(self, name: str, component: int | None = None) -> float:
        comp = self.target.component if component is None else component
        msg = self.link.mav.param_request_read_encode(self.target.system, comp, name.encode(), -1)
        for _ in range(10):
            self.link.send(msg, self.target.system)
            deadline = self.clock() + 0.5
            while self.clock() < deadline:
                for m in self.link.recv(0.05):
                    if (m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == comp
                            and m.param_id.rstrip("\x00") == name):
                        return m.param_value
        raise ScenarioError(f"no PARAM_VALUE for {name}")

    # --- exact timing in lockstep (the plant's SIM_PAUSE_AT) ------------------------------
    def sim_time(self) -> float:
        return self.read_param("SIM_TIME", PLANT_COMPONENT)

    def hold(self) -> float:
        """Hold the simulation where it is now; returns that simulated time.

        While held, inputs sent to the vehicle (parameters, modes, sticks) are taken in
        and act from the next frame, whatever the wall clock does: scripted runs are
        reproducible.
        """
        self.set_sim("SIM_PAUSE_AT", 0.0)
        return self.sim_time()

    def run_to(self, t_s: float, keep_alive=None) -> None:
        """Let the held simulation run to exactly ``t_s`` and hold it there."""
        self.set_sim("SIM_PAUSE_AT", t_s)
        deadline = time.monotonic() + 600.0
        while self.sim_time() < t_s - 1e-9:
            if keep_alive is not None:
                keep_alive()
            self.pump(0.01)
            if time.monotonic() > deadline:
                raise ScenarioError(f"the simulation did not reach {t_s} s")

    def release(self) -> None:
        self.set_sim("SIM_PAUSE_AT", -1.0)

    def manual(self, x: float = 0.0, y: float = 0.0, z: float = 500.0, r: float = 0.0) -> None:
        self.link.send(self.link.mav.manual_control_encode(
            self.target.system, int(round(x)), int(round(y)), int(round(z)), int(round(r)), 0),
            self.target.system)

    def upload_mission(self, items) -> None:
        """Upload MISSION_ITEM_INT items (:class:`gcs_tools.mission_transfer.WireItem`)."""
        from ..mission_transfer import Status, Upload, run_transfer
        transfer = run_transfer(self.link, Upload(self.target.system, self.target.component,
                                                  mavlink.MAV_MISSION_TYPE_MISSION, list(items)))
        if transfer.status is not Status.SUCCESS:
            raise ScenarioError(f"mission upload failed: {transfer.reason()}")

    # --- logs ---------------------------------------------------------------------------------
    def truth(self) -> np.ndarray:
        return np.load(self.run_dir / "truth.npy")

    def control(self) -> np.ndarray:
        return np.load(self.run_dir / "control.npy")


class Session(VehicleSession):
    """Plant + autopilot as ``quadsitl up --lockstep`` (two processes): the plugin's
    :class:`gcs_tools.testing.SitlVehicle`, and the script on its MAVLink link."""

    def __init__(self, run_dir: Path, **options):
        super().__init__(run_dir, **options)
        up_args = ["--variant", self.variant] if self.variant else []
        autopilot_args = self.autopilot_args
        if self.initial_state is not None and self.hold_heading_deg is not None:
            autopilot_args = ("--hold-heading", str(self.hold_heading_deg), *autopilot_args)
        if self.design_variant:
            autopilot_args = (f"--design-variant={self.design_variant}", *autopilot_args)
        up_args += [f"--autopilot-arg={a}" for a in autopilot_args]
        # its own instance and state directory (with the run's starting parameters), so
        # parallel sessions never share ports and nothing set here persists into the next
        self.vehicle = SitlVehicle(self.run_dir, seed=self.seed, estimator=self.estimator,
                                   initial_state=self.initial_state, speed=self.speed,
                                   up_args=tuple(up_args), params=self.params)

    @property
    def instance(self) -> int:
        return self.vehicle.instance

    @property
    def proc(self):
        return self.vehicle.proc

    # --- lifetime ---------------------------------------------------------------------------
    def __enter__(self) -> "Session":
        try:
            self.vehicle.start()
        except SitlError as exc:
            raise ScenarioError(f"quadsitl up did not come up: {exc}") from None
        self.link = self.vehicle.link
        self.target = self.vehicle.target
        return self

    def __exit__(self, *exc) -> None:
        self.vehicle.close()

    def _tail(self) -> str:
        return self.vehicle.log_tail()

    # --- messages -----------------------------------------------------------------------------
    def pump(self, timeout: float = 0.02) -> list:
        """What arrives within ``timeout`` s of wall time (the simulation runs meanwhile)."""
        msgs = self.link.recv(timeout)
        self._note(msgs)
        if self.proc.poll() is not None:
            raise ScenarioError(f"the simulator stopped: {self._tail()}")
        return msgs

    def wait_until(self, t_s: float, every=None, wall_timeout: float = 600.0) -> None:
        """Pump messages until the vehicle's clock reaches ``t_s``; call ``every()`` between."""
        deadline = time.monotonic() + wall_timeout
        while self.t_s < t_s:
            self.pump(0.02)
            if every is not None:
                every()
            if time.monotonic() > deadline:
                raise ScenarioError(f"vehicle clock stuck at {self.t_s:.2f} s")


class InProcessSession(VehicleSession):
    """The same vehicle and script on the in-process loop: one process, simulated time.

    The options are :class:`VehicleSession`'s, on instance 0 (the loop binds no port), so the
    plant's seed is ``seed`` itself (``quadsitl up`` passes ``seed + instance``).
    ``speed`` and ``autopilot_args`` are the processes' and refused here."""

    instance = 0
    STEP_S = 0.02                           # how far wait_until runs between ``every()``

    def __init__(self, run_dir: Path, **options):
        super().__init__(run_dir, **options)
        if self.speed:
            raise ValueError("an in-process session has no wall-clock pacing (speed)")
        if self.autopilot_args:
            raise ValueError(f"autopilot arguments {self.autopilot_args!r} are the process's")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.state_dir = self.run_dir / "state"
        if self.params:
            write_starting_params(self.state_dir, self.instance, self.params)
        self.loop = None

    def __enter__(self) -> "InProcessSession":
        from autopilot.schedule import design_schedule
        from sitl.initial_state import initial_state_from_mapping
        from ..inprocess import InProcessLoop
        airborne = {} if self.initial_state is None else dict(
            initial_state=initial_state_from_mapping(self.initial_state),
            hold_heading_deg=self.hold_heading_deg)
        self.loop = InProcessLoop.build(
            seed=self.seed, estimator=self.estimator, variant=self.variant,
            run_dir=self.run_dir, state_dir=self.state_dir,
            schedule=design_schedule(variant=self.design_variant), **airborne)
        self.link = self.loop.ground()
        hb = self.link.wait_vehicle(1 + self.instance, 60.0)
        if hb is None:
            raise ScenarioError("no heartbeat from the autopilot on the in-process ground link")
        self.target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        return self

    def __exit__(self, *exc) -> None:
        if self.loop is not None:
            self.loop.close()

    def _advance(self, t_s: float) -> list:
        """Run to the simulated ``t_s``; what the vehicle sent meanwhile."""
        self.loop.run_to(t_s)
        self.t_s = max(self.t_s, self.loop.time_s)
        msgs = self.link.recv(0.0)
        self._note(msgs)
        return msgs

    def pump(self, timeout: float = 0.02) -> list:
        """Run ``timeout`` s of simulated time (none while the plant is held, when the
        script's clock moves on instead), then what the vehicle sent meanwhile."""
        if not self.loop.server.held():
            return self._advance(self.loop.time_s + timeout)
        msgs = self.link.recv(timeout)
        self._note(msgs)
        return msgs

    def run_to(self, t_s: float, keep_alive=None) -> None:
        """Let the held simulation run to exactly ``t_s`` and hold it there (the plant's
        SIM_PAUSE_AT, as over two processes); ``keep_alive()`` each :attr:`STEP_S`."""
        self.set_sim("SIM_PAUSE_AT", t_s)
        while not (self.loop.server.held() and self.loop.time_s >= t_s - 1e-9):
            if self.loop.time_s > t_s + 1.0:
                raise ScenarioError(f"the simulation ran past {t_s} s without holding")
            if keep_alive is not None:
                keep_alive()
            self.pump(self.STEP_S)

    def wait_until(self, t_s: float, every=None, wall_timeout: float = 600.0) -> None:
        """Run to the simulated ``t_s``, calling ``every()`` each :attr:`STEP_S` of it."""
        while self.t_s < t_s - 1e-9:            # the plant's clock counts whole µs
            if self.loop.server.held():
                raise ScenarioError(f"the simulation is held at {self.loop.time_s:.3f} s "
                                    f"(SIM_PAUSE_AT), short of {t_s:.3f} s")
            self._advance(min(t_s, self.loop.time_s + self.STEP_S))
            if every is not None:
                every()
