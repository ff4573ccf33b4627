"""The plant: model, wind, sensors and the simulated clock, without any I/O.

The plant owns simulated time.  One *frame* (250 Hz by default) is what the
autopilot sees: the sensor outputs at the frame's time.  Between frames the
physics runs at its own rate (1 kHz) with the motor commands of the last
frame's answer held (zero-order hold)::

    t_k ── sensors(x_k) ──▶ autopilot ──▶ u_k ── physics × N ──▶ t_{k+1}

:class:`Plant` is deterministic for a seed: the same seed and the same
sequence of commands give bit-identical states, whatever the wall clock does.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from .model import Model, Vehicle, default_env, make_state
from .model import dynamics as dyn
from .model.atmosphere import isa
from .model.powertrain import bus_voltage
from .sensors import SensorSuite
from .wind import WindModel

log = logging.getLogger(__name__)

# Gliwice, where the paper was written, with the home at sea level so that the
# air density is the paper's 1.225 kg/m^3.
DEFAULT_HOME = (50.2885, 18.6773, 0.0)


@dataclass(frozen=True)
class Rates:
    physics_hz: float = 1000.0
    frame_hz: float = 250.0
    truth_hz: float = 50.0          # HIL_STATE_QUATERNION
    battery_hz: float = 10.0        # BATTERY_STATUS
    log_hz: float = 50.0            # truth log rows

    def check(self) -> None:
        for name in ("physics_hz", "frame_hz", "truth_hz", "battery_hz", "log_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"rate {name} must be positive, got {value!r}")
        for name in ("physics_hz", "truth_hz", "battery_hz", "log_hz"):
            ratio = getattr(self, name) / self.frame_hz if name == "physics_hz" else \
                self.frame_hz / getattr(self, name)
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ValueError(f"{name} = {getattr(self, name):g} Hz must be an integer "
                                 f"multiple/divisor of the frame rate {self.frame_hz:g} Hz")
        if abs(1e6 / self.physics_hz - round(1e6 / self.physics_hz)) > 1e-9:
            raise ValueError("the physics step must be a whole number of microseconds")


@dataclass
class InitialState:
    """Where the run starts (``--initial-state FILE``); default: resting on the ground at home."""
    p_ned: tuple = (0.0, 0.0, 0.0)
    v_ned: tuple = (0.0, 0.0, 0.0)
    q_ned_b: tuple = (1.0, 0.0, 0.0, 0.0)
    w_b: tuple = (0.0, 0.0, 0.0)
    airborne: bool = False          # True: rotors at the hover trim, no ground under the start
    soc: float | None = None


@dataclass
class Frame:
    """What the plant reports at one frame time."""
    time_us: int
    imu: object
    gps: object | None
    rotor_speed_rad_s: np.ndarray
    truth_due: bool
    battery_due: bool


@dataclass
class PlantStatus:
    """Counters and derived values for telemetry and logs."""
    frames: int = 0
    nonfinite_resets: int = 0
    # frames whose physics was not run: their inputs were those of the frame before, which
    # ended exactly where it began (a vehicle at rest, see Plant.advance)
    rest_frames: int = 0
    events: list = field(default_factory=list)


class Plant:
    """Model + wind + sensors on the plant's clock."""

    def __init__(self, vehicle: Vehicle, seed: int = 0, rates: Rates = Rates(),
                 home=DEFAULT_HOME, initial: InitialState | None = None,
                 variant: str | None = None):
        rates.check()
        self.vehicle = vehicle
        self.rates = rates
        self.model = Model(vehicle, variant=variant)
        self.rng = np.random.default_rng(seed)
        self.home = home
        self.dt_us = int(round(1e6 / rates.physics_hz))
        self.steps_per_frame = int(round(rates.physics_hz / rates.frame_hz))
        self.frame_us = self.dt_us * self.steps_per_frame
        self.truth_every = int(round(rates.frame_hz / rates.truth_hz))
        self.battery_every = int(round(rates.frame_hz / rates.battery_hz))
        self.log_every = int(round(rates.frame_hz / rates.log_hz))
        # Independent streams per random process, all from the one seed.
        wind_rng, sensor_rng = (np.random.default_rng(s) for s in
                                np.random.SeedSequence(seed).spawn(2))
        self.wind = WindModel(wind_rng, self.frame_us * 1e-6)
        self.sensors = SensorSuite(vehicle.sensors, sensor_rng, home[0], home[1], home[2],
                                   self.frame_us * 1e-6)
        self.env = default_env(battery_on=True, ground_z=0.0)
        self.hover = self.model.trim_hover()
        self.time_us = 0
        self.frame_index = 0
        self.u_V = np.zeros(4)
        self.status = PlantStatus()
        self._rest: tuple | None = None       # the inputs of the last frame, if a fixed point
        self._rest_c = None
        self.reset(initial or InitialState())

    # --- state -------------------------------------------------------------------------
    def reset(self, initial: InitialState) -> None:
        """Place the vehicle (run start, or a SIM command at run time)."""
        soc = self.vehicle.battery.initial_soc if initial.soc is None else initial.soc
        omega = self.hover.omega_rad_s if initial.airborne else np.zeros(4)
        p = np.array(initial.p_ned, dtype=float)
        if not initial.airborne and p[2] == 0.0:
            p[2] = -self._rest_height()
        self.x = make_state(p, initial.v_ned, initial.q_ned_b, initial.w_b, omega, soc)
        self.model.warm[:] = self.hover.thrust_N
        self.model.aux[:] = 0.0
        self.model.aux[dyn.AUX_PBAT] = 0.0
        self.initial = initial
        self._last_good = self.x.copy()
        if initial.airborne:
            # rotors at the hover trim are driven at the trim voltage, so the pack already
            # carries the hover load: the bus starts at the sagged voltage (12.46 V), not at
            # the open-circuit one (12.6 V, which would make the first BATTERY_STATUS 1.1 %
            # high and the first physics step run without the sag)
            self.u_V[:] = self.hover.voltage_V
            self._record_aux()
            self.env[dyn.ENV_VBUS] = bus_voltage(self.model.c, float(self.x[dyn.X_SOC]),
                                                 float(self.model.aux[dyn.AUX_PBAT]))
        self._record_aux()

    def _rest_height(self) -> float:
        """Height of the CoM above the ground when resting on the gear (level)."""
        gear = self.model.c.gear
        static = self.vehicle.body.mass_kg * self.vehicle.environment.gravity_m_s2 / (
            gear.shape[0] * self.model.c.k_ground)
        return float(np.max(gear[:, 2])) - static

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    @property
    def v_bus(self) -> float:
        return float(self.env[dyn.ENV_VBUS])

    def _record_aux(self) -> None:
        """Refresh aux (loads, specific force) for the current state and input."""
        dyn.derivative(self.x, self.u_V, self.model.c, self.env, self.model.warm,
                       self.model.aux, True)

    # --- one frame -----------------------------------------------------------------------
    def frame(self) -> Frame:
        """Sensor outputs at the current time (call once per frame, before :meth:`advance`)."""
        x = self.x
        aux = self.model.aux
        p_ned = x[dyn.X_P:dyn.X_P + 3]
        v_ned = x[dyn.X_V:dyn.X_V + 3]
        q = x[dyn.X_Q:dyn.X_Q + 4]
        t = self.time_s
        imu = self.sensors.imu(t, aux[dyn.AUX_SPECIFIC_FORCE:dyn.AUX_SPECIFIC_FORCE + 3],
                               x[dyn.X_W:dyn.X_W + 3], q, p_ned)
        self.sensors.push_truth(t, p_ned, v_ned)
        gps = self.sensors.gps(t)
        rpm = self.sensors.rotor_speed(x[dyn.X_OMEGA:dyn.X_OMEGA + 4])
        k = self.frame_index
        self.last_imu = imu
        if gps is not None:
            self.last_gps = gps
        return Frame(self.time_us, imu, gps, rpm, k % self.truth_every == 0,
                     k % self.battery_every == 0)

    def set_commands(self, controls, armed: bool) -> None:
        """Motor commands as fractions of the bus voltage (HIL_ACTUATOR_CONTROLS)."""
        if not armed:
            self.u_V[:] = 0.0
            return
        v_bus = self.v_bus
        for j in range(4):
            c = controls[j]
            self.u_V[j] = (0.0 if c < 0.0 else 1.0 if c > 1.0 else c) * v_bus

    def advance(self) -> None:
        """Run the physics for one frame with the commands held; update the wind first."""
        x = self.x
        height_agl = self.env[dyn.ENV_GROUND_Z] - x[dyn.X_P + 2]
        w = self.wind.update(self.time_s, height_agl, x[dyn.X_V:dyn.X_V + 3])
        env = self.env
        env[dyn.ENV_WIND] = w[0]
        env[dyn.ENV_WIND + 1] = w[1]
        env[dyn.ENV_WIND + 2] = w[2]
        env[dyn.ENV_RHO] = isa(self.home[2] - x[dyn.X_P + 2])[2]
        dt = self.dt_us * 1e-6
        c = self.model.c
        warm = self.model.warm
        aux = self.model.aux
        u = self.u_V
        # A vehicle at rest (on the ground, motors off) is a fixed point of the physics: a
        # frame maps its state, bus voltage, inflow warm start and outputs onto themselves,
        # bit for bit. The physics is a pure function of these inputs, so a frame whose
        # inputs are exactly the last frame's ends where that one did, where it began. It
        # is not run again: at rest each frame is 160 derivatives of the stiff contact.
        inputs = (x.tobytes(), u.tobytes(), env.tobytes(), warm.tobytes(), aux.tobytes())
        if inputs == self._rest and c is self._rest_c:
            self.status.rest_frames += 1
            self._advance_clock()
            return
        x = dyn.advance(x, u, c, env, warm, aux, dt, self.steps_per_frame)   # aux refreshed
        at_rest = (x.tobytes() == inputs[0]
                   and (env.tobytes(), warm.tobytes(), aux.tobytes()) == inputs[2:])
        self._rest, self._rest_c = (inputs, c) if at_rest else (None, None)
        if not math.isfinite(x.sum()):
            # Never integrate or emit NaN: fall back to the last good state at rest.
            self.status.nonfinite_resets += 1
            log.error("non-finite plant state at t=%.3f s; restoring the last good state",
                      self.time_s)
            x = self._last_good.copy()
            x[dyn.X_V:dyn.X_V + 3] = 0.0
            x[dyn.X_W:dyn.X_W + 3] = 0.0
            warm[:] = self.hover.thrust_N
            self.x = x
            self._record_aux()
        else:
            self._last_good = x
        self.x = x
        self._advance_clock()

    def _advance_clock(self) -> None:
        self.time_us += self.frame_us
        self.frame_index += 1
        self.status.frames += 1

    # --- run-time controls -----------------------------------------------------------------
    def set_motor_health(self, j: int, scale: float) -> None:
        self.env[dyn.ENV_MOTOR_SCALE + j] = min(max(scale, 0.0), 1.0)

    def motor_health(self, j: int) -> float:
        return float(self.env[dyn.ENV_MOTOR_SCALE + j])

    def set_soc(self, soc: float) -> None:
        self.x[dyn.X_SOC] = min(max(soc, 0.0), 1.0)

    def log_event(self, text: str) -> None:
        """A run-time change, stamped with the simulated time it takes effect."""
        self.status.events.append((self.time_s, text))
        log.info("t=%.3f s: %s", self.time_s, text)
