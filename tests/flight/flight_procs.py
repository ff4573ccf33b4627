"""Closed loop over real UDP in lockstep.

Two ways to fly it:

- :class:`UdpFlight`: the plant as a process (:class:`gcs_tools.testing.SitlPlant`,
  ``python -m sitl --lockstep`` on a leased instance) and the autopilot object in the test
  process on its real HIL socket; the test scripts the Commander per frame (frame hook)
  exactly as the MAVLink face would call it, for the scripted timing of the paper's tests.
- :class:`MavlinkFlight`: the vehicle as users start it, through the pytest plugin's
  :class:`gcs_tools.testing.SitlVehicle` (``quadsitl up --lockstep``), driven only
  through MAVLink on its API port 14540+i (pymavlink), truth read from the plant's log.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.testing import SitlPlant, SitlVehicle


class UdpFlight:
    """The plant process and the Autopilot object of this process over real UDP, lockstep.

    ``run(until_s, script)`` serves frames until simulated ``until_s``: after every
    control step ``script(ap)`` runs (commands through ``ap.commander``) and the truth
    the plant sent with the frame (ODOMETRY) is recorded.
    """

    def __init__(self, run_dir: Path, *, initial_state: dict | None = None,
                 start_airborne: bool = False, hold_heading_deg: float | None = 0.0,
                 plant_args: tuple = (), estimator: str = "truth"):
        from autopilot.app import Autopilot, AutopilotConfig
        from autopilot.schedule import design_schedule
        # the plant's instance is leased now: the autopilot is instance N (system 1+N),
        # sending to the plant's HIL port 4560+N
        self.plant = SitlPlant(run_dir, initial_state=initial_state, plant_args=plant_args)
        cfg = AutopilotConfig(instance=self.plant.instance, estimator=estimator,
                              start_airborne=start_airborne, hold_heading_deg=hold_heading_deg)
        try:
            self.ap = Autopilot(cfg, design_schedule())
        except BaseException:
            self.plant.close()                 # the lease, not held until the worker exits
            raise
        self.cmd = self.ap.commander
        self.t: list = []
        self.x: list = []          # p(3), v(3) truth (the plant's ODOMETRY)
        self.est: list = []        # p(3), v(3) the estimate the autopilot flew on
        self.ref: list = []        # p_ref (NED) of the setpoint
        self.modes: list = []
        self.sp_modes: list = []
        self.armed: list = []

    @property
    def now(self) -> float:
        return self.t[-1] if self.t else 0.0

    def run(self, until_s: float, script=None, stop=None, wall_timeout_s: float = 120.0):
        ap = self.ap
        deadline = time.monotonic() + wall_timeout_s

        def hook(a):
            st = a.state
            if st is None:
                return
            if script is not None:
                script(a)
            tr = a.truth
            self.t.append(st.t_s)
            self.x.append(np.concatenate([tr.p, tr.v]))
            self.est.append(np.concatenate([st.p_ned, st.v_ned]))
            sp = a.flight.setpoint
            self.ref.append(sp.p_ref_ned.copy() if sp is not None else np.full(3, np.nan))
            self.modes.append(a.commander.mode.value)
            self.sp_modes.append(sp.mode if sp is not None else "")
            self.armed.append(a.flight.armed)
            if st.t_s >= until_s or (stop is not None and stop(a)):
                a.stop()

        def idle():
            if time.monotonic() > deadline:
                ap.stop()
                raise TimeoutError(f"closed loop did not reach t = {until_s} s in "
                                   f"{wall_timeout_s} s (at t = {self.now:.2f} s)")

        ap.frame_hooks.append(hook)
        with self.plant:
            ap.run(on_idle=idle)
        return self.arrays()

    def arrays(self) -> dict:
        return {"t": np.array(self.t), "x": np.array(self.x), "est": np.array(self.est),
                "ref": np.array(self.ref),
                "mode": np.array(self.modes),
                "sp_mode": np.array(self.sp_modes), "armed": np.array(self.armed)}


# PX4 custom modes (main mode << 16 | sub mode << 24), the identity the MAVLink face uses
PX4_MODES = {"altitude": (2, 0), "position": (3, 0), "mission": (4, 4), "hold": (4, 3),
             "return": (4, 5), "land": (4, 6), "takeoff": (4, 2), "offboard": (6, 0)}


class MavlinkFlight:
    """The plugin's vehicle (:class:`gcs_tools.testing.SitlVehicle`: ``quadsitl up --lockstep
    --estimator truth``), and the test a pymavlink ground station on its API port 14540+i.

    ``instance`` is kept for the tests' names only: the vehicle leases a free instance.
    ``autopilot_args`` go to the autopilot, ``speed`` paces the lockstep, ``connect=False``
    leaves the API port to another client (MAVSDK).
    """

    def __init__(self, run_dir: Path, instance: int, *, initial_state: dict | None = None,
                 autopilot_args: tuple = (), speed: float | None = None,
                 connect: bool = True):
        from pymavlink import mavutil
        self.run_dir = Path(run_dir)
        self.vehicle = SitlVehicle(
            self.run_dir, estimator="truth", initial_state=initial_state, speed=speed,
            up_args=tuple(f"--autopilot-arg={a}" for a in autopilot_args))
        self.mavutil = mavutil
        self.connect = connect              # False: another client (MAVSDK) takes the port
        self.link = None
        self.t_boot_ms = 0
        self.last = {}
        self.send_heartbeats = True
        self._hb_wall = -math.inf
        self.heartbeat_sim_s = []     # sim_s as this GCS knew it when each heartbeat left
        self.heartbeat_wall = []      # time.monotonic() when each heartbeat left
        self.text_wall = []           # time.monotonic() when each of ``texts`` arrived
        self.texts: list[str] = []
        self.reached: list[int] = []

    @property
    def instance(self) -> int:
        return self.vehicle.instance

    def truth(self) -> np.ndarray:
        """The plant's truth log."""
        return self.vehicle.truth()

    def __enter__(self):
        self.vehicle.start()
        if self.connect:
            try:
                self.link = self.mavutil.mavlink_connection(
                    self.vehicle.pymavlink_url, source_system=255, source_component=190)
                self.wait("HEARTBEAT", 120.0)
            except BaseException:
                self.__exit__(None, None, None)
                raise
        return self

    def __exit__(self, *exc):
        if self.link:
            self.link.close()
        self.vehicle.close()

    # --- link -------------------------------------------------------------------------------
    def _heartbeat_due(self):
        now = time.monotonic()
        if self.send_heartbeats and now - self._hb_wall > 0.2:     # a GCS at 5 Hz
            self._hb_wall = now
            self.heartbeat_sim_s.append(self.sim_s)
            self.heartbeat_wall.append(now)
            self.heartbeat()

    def pump(self, timeout: float = 0.01):
        self._heartbeat_due()
        m = self.link.recv_match(blocking=True, timeout=timeout)
        while m is not None:
            # Fixed: on a busy machine this loop could spend seconds on a backlog of
            # telemetry with no heartbeat going out, so the vehicle saw a GCS that went
            # silent long before the test stopped its heartbeats.
            self._heartbeat_due()
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcComponent() != 1:
                kind = f"HEARTBEAT_{m.get_srcComponent()}"      # the plant's, routed
            self.last[kind] = m
            if hasattr(m, "time_boot_ms"):
                self.t_boot_ms = max(self.t_boot_ms, m.time_boot_ms)
            # the vehicle's time when it arrived: the last HEARTBEAT (1 Hz on the wall
            # clock) may be many simulated seconds old in a fast lockstep run
            m.rx_sim_s = self.sim_s
            if kind == "MISSION_ITEM_REACHED":
                self.reached.append(m.seq)
            if kind == "STATUSTEXT":
                self.texts.append(m.text)
                self.text_wall.append(time.monotonic())
            m = self.link.recv_match(blocking=False)

    @property
    def sim_s(self) -> float:
        return self.t_boot_ms * 1e-3

    def heartbeat(self):
        mav = self.link.mav
        mav.heartbeat_send(6, 8, 0, 0, 0)         # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def wait(self, kind: str, timeout: float, cond=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05)
            m = self.last.get(kind)
            if m is not None and (cond is None or cond(m)):
                return m
        raise TimeoutError(f"no {kind} within {timeout} s")

    def wait_sim(self, t_s: float, timeout: float = 120.0, each=None):
        end = time.monotonic() + timeout
        while self.sim_s < t_s:
            if time.monotonic() > end:
                raise TimeoutError(f"sim time {self.sim_s:.1f} s did not reach {t_s} s")
            if each:
                each()
            self.pump(0.005)

    def run_for(self, seconds: float, timeout: float = 120.0, each=None):
        """Wait until ``seconds`` more of simulated time have passed (the vehicle runs from
        its start, before the test's link is up: a test's timeline counts from now)."""
        self.wait_sim(self.sim_s + seconds, timeout, each)

    def command(self, cmd: int, *params, timeout: float = 10.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.last.pop("COMMAND_ACK", None)
        self.link.mav.command_long_send(1 + self.instance, 1, cmd, 0, *p)
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd and
                        m.result != mavlink.MAV_RESULT_IN_PROGRESS)
        self.last.pop("COMMAND_ACK", None)
        return ack.result

    def set_mode(self, name: str) -> int:
        main, sub = PX4_MODES[name]
        return self.command(176, 1.0, float(main), float(sub))   # MAV_CMD_DO_SET_MODE

    def upload_mission(self, items, mission_type: int = 0, timeout: float = 20.0) -> int:
        mav = self.link.mav
        sysid = 1 + self.instance
        mav.mission_count_send(sysid, 1, len(items), mission_type)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.link.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST",
                                           "MISSION_ACK"], blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                return m.type
            it = items[m.seq]
            mav.mission_item_int_send(sysid, 1, it.seq, it.frame, it.command,
                                      1 if it.seq == 0 else 0, it.autocontinue, it.param1,
                                      it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                      mission_type)
        raise TimeoutError("mission upload did not finish")

    def manual(self, x=0, y=0, z=500, r=0):
        self.link.mav.manual_control_send(1 + self.instance, int(x), int(y), int(z), int(r), 0)

    # --- logs after the run -------------------------------------------------------------------
    def control(self) -> np.ndarray:
        """The autopilot's control log (control.npy: LQR mode code, armed, per frame)."""
        return np.load(self.run_dir / "control.npy")

    def plant_event_time(self, text: str) -> float | None:
        """Simulated time the plant logged an event containing ``text``."""
        import re
        for line in (self.run_dir / "plant.log").read_text().splitlines():
            m = re.search(r"t=([0-9.]+) s: (.*)", line)
            if m and text in m.group(2):
                return float(m.group(1))
        return None
