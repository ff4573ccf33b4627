"""A scenario's SITL: ``quadsitl up --lockstep`` as a real process, flown through MAVLink only.

The scenario talks to the vehicle like any user script: pymavlink frames on
the autopilot's API port (14540+i), the plant's SIM_* parameters through the
autopilot's routing (component 25), modes by PX4's custom_mode.  Time is the
vehicle's: ``time_boot_ms`` of its telemetry, which is the plant's simulated
clock.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from pymavlink.dialects.v20 import all as mavlink

from ..link import Link
from ..vehicle import Target, run_command, set_mode_command
from ..testing import InstanceLease, write_starting_params

PLANT_COMPONENT = 25
READY_TIMEOUT_S = 300.0


class ScenarioError(RuntimeError):
    """The scenario could not be flown (the vehicle refused, a process died, a timeout)."""


class Session:
    """Plant + autopilot for one run, and a MAVLink link to the autopilot."""

    def __init__(self, run_dir: Path, *, estimator: str = "truth", variant: str | None = None,
                 initial_state: dict | None = None, speed: float | None = None,
                 seed: int = 0, hold_heading_deg: float | None = 0.0,
                 autopilot_args: tuple = (), params: dict | None = None):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # an instance of its own, locked while the session runs (parallel sessions and
        # test workers never share ports)
        self._lease = InstanceLease()
        self.instance = self._lease.instance
        argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep", "--estimator",
                estimator, "--run-dir", str(self.run_dir), "--instance", str(self.instance),
                "--seed", str(seed)]
        if speed:
            argv += ["--speed", str(speed)]
        if variant:
            argv += ["--variant", variant]
        if initial_state is not None:
            path = self.run_dir / "initial_state.yaml"
            path.write_text(yaml.safe_dump(initial_state))
            argv += ["--initial-state", str(path)]
            if hold_heading_deg is not None:
                argv += ["--autopilot-arg=--hold-heading", f"--autopilot-arg={hold_heading_deg}"]
        # parameters this run sets must not persist into the next one (they persist per
        # instance): a state directory of the run's own, holding the run's own
        # starting values, so they act from the first frame
        state = self.run_dir / "state"
        if params:
            write_starting_params(state, self.instance, params)
        for a in (f"--state-dir={state}", *autopilot_args):
            argv.append(f"--autopilot-arg={a}")
        # the speed factor also paces lockstep (the plant's --speed); pass it through `up`
        self.argv = argv
        self.proc = None
        self.link = None
        self.target = None
        self.t_s = 0.0                      # latest vehicle time seen
        self.latest: dict = {}

    # --- lifetime ---------------------------------------------------------------------------
    def __enter__(self) -> "Session":
        repo = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ, PYTHONPATH=repo + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.out = open(self.run_dir / "up.log", "w")
        self.proc = subprocess.Popen(self.argv, stdout=self.out, stderr=subprocess.STDOUT,
                                     env=env)
        ready = self.run_dir / "ready-autopilot"
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not ready.exists():
            if self.proc.poll() is not None:
                raise ScenarioError(f"quadsitl up exited: {self._tail()}")
            if time.monotonic() > deadline:
                raise ScenarioError("the simulator was not ready in time")
            time.sleep(0.05)
        self.link = Link(f"udpin:127.0.0.1:{14540 + self.instance}")
        hb = self.link.wait_vehicle(1 + self.instance, 60.0)
        if hb is None:
            raise ScenarioError("no heartbeat from the autopilot on its API port")
        self.target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        return self

    def __exit__(self, *exc) -> None:
        if self.link is not None:
            self.link.close()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.out.close()
        self._lease.release()

    def _tail(self) -> str:
        try:
            return (self.run_dir / "up.log").read_text()[-1500:]
        except OSError:
            return ""

    # --- messages -----------------------------------------------------------------------------
    def pump(self, timeout: float = 0.02) -> list:
        msgs = self.link.recv(timeout)
        for m in msgs:
            if m.get_srcSystem() != self.target.system:
                continue
            self.target.note(m)
            self.latest[m.get_type()] = m
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None and m.get_srcComponent() == self.target.component:
                self.t_s = max(self.t_s, tb * 1e-3)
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
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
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
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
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
