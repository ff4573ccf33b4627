"""Failsafe thresholds without single-precision artefacts, the emergency level (fake clock)."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.failsafe import Action, FailsafeInputs, FailsafeMonitor, decimal_of_float32
from autopilot.flight_params import ParamView
from sitl.server import soc_float32_up


class Float32Registry:
    """A parameter service that stores REAL32 values, as PARAM_VALUE carries them."""

    def __init__(self, **values):
        self.values = {k: float(np.float32(v)) for k, v in values.items()}

    def get(self, name):
        if name not in self.values:
            raise KeyError(name)
        return self.values[name]

    def on_change(self, callback):
        """Values never change here (ParameterSource's other half)."""


def test_a_float32_threshold_reads_back_as_its_decimal():
    assert float(np.float32(0.15)) == pytest.approx(0.15000000596, abs=1e-11)
    assert decimal_of_float32(float(np.float32(0.15))) == 0.15
    assert decimal_of_float32(float(np.float32(0.07))) == 0.07
    assert decimal_of_float32(0.1 + 1e-12) == 0.1 + 1e-12     # not a float32: unchanged


def test_a_charge_of_exactly_the_threshold_is_not_below_it():
    mon = FailsafeMonitor(ParamView(Float32Registry(BAT_LOW_THR=0.15, COM_LOW_BAT_ACT=3)))
    at = FailsafeInputs(t_s=0.0, armed=True, in_air=True, battery_fraction=0.15)
    assert mon.update(at) == []                   # 0.15 < 0.15000000596 used to fire here
    below = FailsafeInputs(t_s=0.1, armed=True, in_air=True, battery_fraction=0.15 - 1e-9)
    (f,) = mon.update(below)
    assert f.name == "battery_low" and f.action is Action.RETURN


def test_the_three_levels_fire_once_each_most_severe_first():
    mon = FailsafeMonitor(ParamView(overrides={"COM_LOW_BAT_ACT": 3}))
    fired = []
    for k, frac in enumerate(np.linspace(0.2, 0.0, 2001)):
        fired += [(frac, f) for f in mon.update(FailsafeInputs(
            t_s=k * 0.01, armed=True, in_air=True, battery_fraction=float(frac)))]
    assert [(f.name, f.action) for _, f in fired] == [
        ("battery_low", Action.RETURN), ("battery_critical", Action.LAND),
        ("battery_emergency", Action.LAND)]
    assert [round(fr, 4) for fr, _ in fired] == [0.1499, 0.0699, 0.0499]
    # a drop straight to the emergency level: one announcement, the most severe
    mon = FailsafeMonitor(ParamView(overrides={"COM_LOW_BAT_ACT": 0}))
    (f,) = mon.update(FailsafeInputs(t_s=0.0, armed=True, in_air=True, battery_fraction=0.01))
    assert f.name == "battery_emergency" and f.action is Action.WARN


def test_the_plant_rounds_the_reported_charge_up_to_float32():
    rng = np.random.default_rng(0)
    for soc in rng.uniform(0.0, 1.0, 2000):
        up = soc_float32_up(float(soc))
        assert up >= soc and float(np.float32(up)) == up
        assert up - soc <= np.spacing(np.float32(soc))          # at most one float32 step


def test_gps_loss_stays_until_the_fix_returns_not_until_touchdown():
    mon = FailsafeMonitor(ParamView())
    fired, cleared = [], []
    for k in range(1000):                     # 4 s: fix lost at 1 s, landed at 2.5 s, back at 3 s
        t = k * 0.004
        out = mon.update(FailsafeInputs(t_s=t, armed=True, in_air=t < 2.5, gps_seen=True,
                                        gps_ok=not (1.0 <= t < 3.0), gps_last_s=t))
        fired += [(t, f) for f in out]
        cleared += [(t, n) for n in mon.cleared]
    (t, f), = fired
    assert f.action is Action.LAND_BLIND and t == pytest.approx(2.0, abs=0.005)
    (t, n), = cleared
    assert n == "gps" and t == pytest.approx(3.0, abs=0.005)


def test_battery_charge_state_on_the_failsafe_levels():
    from pymavlink.dialects.v20 import all as M

    from autopilot.gcs.telemetry import battery_charge_state
    reg = Float32Registry(BAT_LOW_THR=0.15, BAT_CRIT_THR=0.07, BAT_EMERGEN_THR=0.05)
    states = [battery_charge_state(f, reg.get) for f in (0.2, 0.15, 0.1499, 0.07, 0.0699,
                                                          0.05, 0.0499)]
    assert states == [M.MAV_BATTERY_CHARGE_STATE_OK, M.MAV_BATTERY_CHARGE_STATE_OK,
                      M.MAV_BATTERY_CHARGE_STATE_LOW, M.MAV_BATTERY_CHARGE_STATE_LOW,
                      M.MAV_BATTERY_CHARGE_STATE_CRITICAL, M.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                      M.MAV_BATTERY_CHARGE_STATE_EMERGENCY]
