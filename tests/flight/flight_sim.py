"""The flight-logic tests' closed loop: :class:`gcs_tools.inprocess.InProcessLoop`, frame by
frame, with a record of what the controller did at each frame.

The loop is the one ``quadsitl scenario --in-process`` and the campaigns fly: the plant
server and the autopilot (with its MAVLink face) in one process, every frame the same
MAVLink bytes as over UDP (by default ``--estimator truth``: the ESCs' whole rpm and
ODOMETRY's float32 state; ``estimator="ekf"`` flies the EKF on the noisy HIL_SENSOR,
HIL_GPS and RAW_RPM; the commands as HIL_ACTUATOR_CONTROLS' float32).  A test's script acts
on the same objects a ground station reaches: the Commander (as the face calls it on a
command) and the plant's SIM_* parameters (failure injection: ``sim.sim_param``).

Per frame the record holds the plant's state at the frame's time and what the
autopilot made of that frame: its mode, setpoint, phase, arming and the voltages it
commanded (which act from that time to the next frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.schedule import design_schedule
from gcs_tools.inprocess import InProcessLoop
from gcs_tools.statustext import StatusTextJoiner
from sitl.plant import InitialState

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
    """The in-process loop, on the truth estimator by default; ``run(until_s, script, stop)``.

    ``initial`` starts the plant airborne there (and the autopilot holding it, as
    ``quadsitl up --initial-state`` does); ``seed`` is the plant's sensor seed;
    ``estimator`` is the autopilot's ``--estimator``: "truth" (the plant's ODOMETRY) or
    "ekf" (the EKF on the sensors; ``sim.ap.state`` is then its estimate, not the truth).
    """

    def __init__(self, initial: InitialState | None = None, seed: int = 0,
                 hold_heading_deg: float | None = 0.0, estimator: str = "truth"):
        self.loop = InProcessLoop.build(seed=seed, estimator=estimator, initial_state=initial,
                                        hold_heading_deg=hold_heading_deg,
                                        schedule=schedule())
        self.plant = self.loop.plant
        self.ap = self.loop.ap
        self.cmd = self.ap.commander
        self.rec = Record()
        self._said: dict[str, float] = {}
        # a ground station on the API link, as a script's: it hears the STATUSTEXTs
        self.ground = self.loop.ground()
        self._texts: list[str] = []
        self._joiner = StatusTextJoiner()
        self.ground.add_listener(self._on_ground_message)

    def _on_ground_message(self, m) -> None:
        if m.get_type() == "STATUSTEXT":
            self._texts.extend(text for _, text in self._joiner.feed(m))

    def texts(self) -> list[str]:
        """The vehicle's STATUSTEXTs so far, as the ground station received them."""
        self.ground.recv()
        return list(self._texts)

    @property
    def t(self) -> float:
        return self.plant.time_s

    def sim_param(self, name: str, value: float) -> None:
        """Set one of the plant's SIM_* parameters now, as PARAM_SET to the plant does. A
        script may say it every frame: a value this method already set is not set again
        (SIM_BAT_SOC sets the charge when written, and the battery drains from there)."""
        value = float(value)
        if self._said.get(name) == value:
            return
        ok, why = self.loop.server.params.set(name, value)
        if not ok:
            raise ValueError(why)
        self._said[name] = value

    def run(self, until_s: float, script=None, stop=None):
        """Frames until simulated ``until_s``; ``script(sim)`` between two frames (at ``sim.t``,
        the next frame's time: what it does acts from that frame); ``stop(sim)`` true ends
        early. Row k of the record is the frame at ``t[k]``: the state the plant sensed and
        what the autopilot made of it."""
        plant, ap, rec, loop = self.plant, self.ap, self.rec, self.loop
        while plant.time_s < until_s - 1e-9:
            rec.t.append(plant.time_s)
            rec.x.append(plant.x.copy())
            loop.step()
            sp = ap.flight.setpoint
            rec.mode.append(ap.commander.mode.value)
            rec.sp_mode.append(sp.mode if sp is not None else "")
            rec.phase.append(ap.flight.phase.value)
            rec.p_ref.append(sp.p_ref_ned.copy() if sp is not None else np.full(3, np.nan))
            rec.v_ref.append(sp.v_ref_ned.copy() if sp is not None else np.full(3, np.nan))
            rec.wp.append((sp.speed_m_s, sp.climb_m_s) if sp is not None else (np.nan, np.nan))
            rec.armed.append(ap.flight.armed)
            rec.u.append(np.array(ap.u, float))
            if script is not None:
                script(self)
            if stop is not None and stop(self):
                break
        return rec

    def arrays(self):
        return self.rec.arrays()


def airborne(p=(0.0, 0.0, -10.0)) -> InitialState:
    return InitialState(p_ned=tuple(p), airborne=True)


def stick(sim: Sim, x=0.0, y=0.0, z=500.0, r=0.0):
    sim.cmd.manual_control(x, y, z, r)
