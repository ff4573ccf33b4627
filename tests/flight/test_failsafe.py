"""Failsafe state machines on a fake clock (no sleeps, no processes)."""

from __future__ import annotations

import pytest

from autopilot.failsafe import Action, FailsafeInputs, FailsafeMonitor
from autopilot.flight_params import DEFAULTS, FLIGHT_PARAMS, ParamView


class Clock:
    def __init__(self):
        self.t = 0.0

    def run(self, mon, until, dt=0.004, **kw):
        """Step the monitor to ``until``; the fired (t, Fired) pairs."""
        out = []
        while self.t < until - 1e-9:
            self.t += dt
            inputs = FailsafeInputs(t_s=self.t, **{k: (v(self.t) if callable(v) else v)
                                                   for k, v in kw.items()})
            out += [(self.t, f) for f in mon.update(inputs)]
        return out


def monitor(**over):
    return FailsafeMonitor(ParamView(overrides=over))


def test_gcs_loss_only_in_the_air_and_only_after_a_gcs_was_seen():
    c = Clock()
    mon = monitor()
    base = dict(armed=True, in_air=True, gcs_last_s=0.0)
    assert c.run(mon, 30.0, gcs_seen=False, **base) == []           # never seen: nothing
    c = Clock()
    mon = monitor()
    assert c.run(mon, 30.0, gcs_seen=True, armed=True, in_air=False, gcs_last_s=0.0) == []
    c = Clock()
    mon = monitor()
    fired = c.run(mon, 30.0, gcs_seen=True, **base)
    assert len(fired) == 1                                           # once, latched
    t, f = fired[0]
    assert f.name == "gcs" and f.action is Action.RETURN
    assert DEFAULTS["COM_DL_LOSS_T"] < t <= DEFAULTS["COM_DL_LOSS_T"] + 0.01
    assert "ground station" in f.text


def test_gcs_link_reported_lost_fires_at_once_and_rearms_after_regain():
    c = Clock()
    mon = monitor(NAV_DLL_ACT=3)
    lost = lambda t: t < 1.0 or t > 2.0                              # noqa: E731
    fired = c.run(mon, 3.0, gcs_seen=True, gcs_lost=lost, gcs_last_s=lambda t: t,
                  armed=True, in_air=True)
    assert [t for t, _ in fired] == pytest.approx([0.004, 2.002], abs=0.003)
    assert all(f.action is Action.LAND for _, f in fired)
    assert monitor(NAV_DLL_ACT=0).update(FailsafeInputs(
        t_s=99, armed=True, in_air=True, gcs_seen=True, gcs_lost=True)) == []


def test_manual_control_loss_in_operator_modes():
    c = Clock()
    mon = monitor()
    last = lambda t: min(t, 2.0)                                     # noqa: E731
    fired = c.run(mon, 5.0, operator_mode=True, manual_last_s=last, armed=True, in_air=True)
    assert len(fired) == 1
    t, f = fired[0]
    assert f.name == "manual" and f.action is Action.RETURN
    assert t == pytest.approx(2.0 + DEFAULTS["COM_RC_LOSS_T"], abs=0.005)
    c = Clock()
    assert c.run(monitor(), 5.0, operator_mode=False, manual_last_s=last, armed=True,
                 in_air=True) == []                                  # mission: no RC needed


def test_offboard_loss_holds():
    c = Clock()
    fired = c.run(monitor(), 3.0, offboard_mode=True, offboard_last_s=lambda t: min(t, 1.0),
                  armed=True, in_air=True)
    (t, f), = fired
    assert f.action is Action.HOLD
    assert t == pytest.approx(1.0 + DEFAULTS["COM_OF_LOSS_T"], abs=0.005)


def test_battery_low_returns_then_critical_lands():
    c = Clock()
    frac = lambda t: 0.5 - 0.1 * t                                   # noqa: E731
    fired = c.run(monitor(), 5.0, battery_fraction=frac, armed=True, in_air=True)
    names = [(f.name, f.action) for _, f in fired]
    assert names == [("battery_low", Action.RETURN), ("battery_critical", Action.LAND),
                     ("battery_emergency", Action.LAND)]
    t_low, t_crit = fired[0][0], fired[1][0]
    assert frac(t_low) < 0.15 <= frac(t_low - 0.004)
    assert frac(t_crit) < 0.07 <= frac(t_crit - 0.004)
    c = Clock()                                                      # warn only
    fired = c.run(monitor(COM_LOW_BAT_ACT=0), 5.0, battery_fraction=frac, armed=True,
                  in_air=True)
    assert [f.action for _, f in fired] == [Action.WARN, Action.WARN, Action.WARN]


def test_geofence_action_and_latch():
    c = Clock()
    out = lambda t: "outside the inclusion fence" if 1.0 <= t < 2.0 or t >= 3.0 else None  # noqa
    fired = c.run(monitor(GF_ACTION=3), 4.0, fence_breach=out, armed=True, in_air=True)
    assert [round(t, 2) for t, _ in fired] == [1.0, 3.0]
    assert fired[0][1].action is Action.RETURN and "geofence" in fired[0][1].text
    assert Clock().run(monitor(GF_ACTION=0), 4.0, fence_breach=out, armed=True, in_air=True) == []


def test_gps_loss_lands_in_place_after_its_delay():
    c = Clock()
    ok = lambda t: t < 2.0                                           # noqa: E731
    fired = c.run(monitor(), 6.0, gps_seen=True, gps_ok=ok, gps_last_s=lambda t: t,
                  armed=True, in_air=True)
    (t, f), = fired
    assert f.action is Action.LAND_BLIND
    assert t == pytest.approx(2.0 + DEFAULTS["COM_POS_FS_DELAY"], abs=0.005)
    # a silent receiver is a loss too
    c = Clock()
    fired = c.run(monitor(), 6.0, gps_seen=True, gps_ok=True, gps_last_s=lambda t: min(t, 1.0),
                  armed=True, in_air=True)
    (t, f), = fired
    assert t == pytest.approx(1.0 + 1.0 + DEFAULTS["COM_POS_FS_DELAY"], abs=0.01)


def test_flight_params_table_and_view():
    names = [p.name for p in FLIGHT_PARAMS]
    assert len(names) == len(set(names))
    for p in FLIGHT_PARAMS:
        assert p.lo <= p.default <= p.hi, p.name
    view = ParamView()
    assert view("MPC_XY_CRUISE") == DEFAULTS["MPC_XY_CRUISE"]
    with pytest.raises(KeyError):
        view("MPC_XY_CRUSE")                                         # misspelled: an error

    class Registry(dict):
        """A ParameterSource holding what ParamRegistry would refuse; set() announces a
        change as ParamRegistry.set does, an item assignment does not."""

        def __init__(self, **values):
            super().__init__(**values)
            self.listeners = []

        def get(self, name):
            return self[name]

        def on_change(self, callback):
            self.listeners.append(callback)

        def set(self, name, value):
            self[name] = value
            for callback in self.listeners:
                callback(name, value)

    reg = Registry(MPC_XY_CRUISE=1.2, MPC_Z_VEL_MAX_DN=5.0, NAV_ACC_RAD=float("nan"))
    view = ParamView(reg)
    assert view("MPC_XY_CRUISE") == 1.2
    assert view("MPC_Z_VEL_MAX_DN") == 1.0          # clamped: far from the vortex ring state
    assert view("NAV_ACC_RAD") == DEFAULTS["NAV_ACC_RAD"]
    assert view("RTL_RETURN_ALT") == DEFAULTS["RTL_RETURN_ALT"]     # unknown to the registry
    # values are kept between frames, and a change the registry announces is read at once
    reg["MPC_XY_CRUISE"] = 2.5
    assert view("MPC_XY_CRUISE") == 1.2
    reg.set("MPC_XY_CRUISE", 2.5)
    assert view("MPC_XY_CRUISE") == 2.5
    view.override("MPC_XY_CRUISE", 0.7)                              # an override wins at once
    assert view("MPC_XY_CRUISE") == 0.7
    with pytest.raises(KeyError):
        view.override("MPC_XY_CRUSE", 1.0)
