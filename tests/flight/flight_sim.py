"""In-process closed loop for the flight-mode tests: the plant object and the autopilot object
in one process, frame by frame, no sockets (the verify.py idea with the whole upper level).

Per frame: plant.frame() (sensors, GPS, battery) → the autopilot's truth source is set
from the plant state (``--estimator truth``, the paper's assumption) → ``control_step`` →
``commander.update()`` → the script → plant.set_commands(u / V_bus) → plant.advance().
The same Autopilot, Commander and FlightLogic objects run as in the process; only the
HIL transport is replaced.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.app import Autopilot, AutopilotConfig
from autopilot.schedule import design_schedule
from sitl.model import load_vehicle
from sitl.model import dynamics as dyn
from sitl.plant import InitialState, Plant

_SCHEDULE = None


def schedule():
    global _SCHEDULE
    if _SCHEDULE is None:
        _SCHEDULE = design_schedule()
    return _SCHEDULE


@dataclass
class Record:
    t: list = field(default_factory=list)
    x: list = field(default_factory=list)          # plant state (18)
    mode: list = field(default_factory=list)       # commander mode value
    sp_mode: list = field(default_factory=list)    # LQR mode or ""
    phase: list = field(default_factory=list)
    p_ref: list = field(default_factory=list)
    v_ref: list = field(default_factory=list)
    wp: list = field(default_factory=list)
    armed: list = field(default_factory=list)
    u: list = field(default_factory=list)          # commanded voltages (4)

    def arrays(self):
        return {k: np.array(v) for k, v in self.__dict__.items()}


class Sim:
    """Plant + autopilot in one process; ``run(until_s, script)``."""

    def __init__(self, initial: InitialState | None = None, seed: int = 0, airborne_hold=False,
                 hold_heading_deg: float | None = 0.0):
        self.plant = Plant(load_vehicle(None), seed=seed, initial=initial)
        cfg = AutopilotConfig(estimator="truth", start_airborne=airborne_hold,
                              hold_heading_deg=hold_heading_deg)
        self.ap = Autopilot(cfg, schedule())
        self.ap.hil.close()
        self.cmd = self.ap.commander
        self.rec = Record()
        self.gps_off = False
        self.battery_fraction_override = None
        self.last_us = -1

    @property
    def t(self) -> float:
        return self.plant.time_s

    def frame(self):
        plant, ap = self.plant, self.ap
        f = plant.frame()
        x = plant.x
        src = ap.truth
        src.p = x[dyn.X_P:dyn.X_P + 3].copy()
        src.v = x[dyn.X_V:dyn.X_V + 3].copy()
        src.q = x[dyn.X_Q:dyn.X_Q + 4].copy()
        src.w = x[dyn.X_W:dyn.X_W + 3].copy()
        ap.omega = x[dyn.X_OMEGA:dyn.X_OMEGA + 4].copy()
        ap._truth_home = tuple(plant.home)
        # the accelerometer, as HIL_SENSOR brings it (the land detector's specific force)
        ap.flight.specific_force_b = (tuple(f.imu.accel_b.tolist())
                                      if f.imu.fields_updated & 0x7 else None)
        t = plant.time_s
        if f.gps is not None:
            ap.gps_fix_type = 0 if self.gps_off else int(f.gps.fix_type)
            ap.gps_t_s = t
        if f.battery_due:
            ap.battery_fraction = (self.battery_fraction_override
                                   if self.battery_fraction_override is not None
                                   else round(float(x[dyn.X_SOC]) * 100) / 100)
        ap.v_bus = plant.v_bus
        dt = (plant.time_us - self.last_us) * 1e-6 if self.last_us >= 0 else 0.004
        self.last_us = plant.time_us
        u = ap.control_step(t, dt)
        ap.commander.update()
        return u

    def run(self, until_s: float, script=None, stop=None):
        """Frames until simulated ``until_s``; ``script(sim)`` after each control step;
        ``stop(sim)`` true ends early."""
        plant, ap, rec = self.plant, self.ap, self.rec
        while plant.time_s < until_s - 1e-9:
            u = self.frame()
            if script is not None:
                script(self)
            sp = ap.flight.setpoint
            rec.t.append(plant.time_s)
            rec.x.append(plant.x.copy())
            rec.mode.append(ap.commander.mode.value)
            rec.sp_mode.append(sp.mode if sp is not None else "")
            rec.phase.append(ap.flight.phase.value)
            rec.p_ref.append(sp.p_ref_ned.copy() if sp is not None else np.full(3, np.nan))
            rec.v_ref.append(sp.v_ref_ned.copy() if sp is not None else np.full(3, np.nan))
            rec.wp.append((sp.speed_m_s, sp.climb_m_s) if sp is not None else (np.nan, np.nan))
            rec.armed.append(ap.flight.armed)
            rec.u.append(np.array(u, float))
            v_bus = max(plant.v_bus, 1.0)
            plant.set_commands([float(uj) / v_bus for uj in u], ap.flight.armed)
            plant.advance()
            if stop is not None and stop(self):
                break
        return rec

    def arrays(self):
        return self.rec.arrays()


def airborne(p=(0.0, 0.0, -10.0)) -> InitialState:
    return InitialState(p_ned=tuple(p), airborne=True)


def stick(sim: Sim, x=0.0, y=0.0, z=500.0, r=0.0):
    sim.cmd.manual_control(x, y, z, r)
