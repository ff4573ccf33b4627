"""Failsafes compose (issue 18, defect 3 and the composition table).

In-process closed loop (the plant object and the autopilot object, frame by frame, on
simulated time: ``tests/flight/flight_sim.py``), ``--estimator truth``.  Each row is a
sequence of events; after every event the test asserts the mode the vehicle is in and
how it moves (climbing, descending, holding height, landed and disarmed).
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.flight_params import DEFAULTS
from autopilot.vehicle_api import FlightMode
from flight.flight_sim import Sim, airborne, stick

DL_LOSS_T = 1.0                      # COM_DL_LOSS_T for these runs, s (default 10 s)
FRAME_S = 0.004                      # the plant's frame period


def texts(sim):
    return sim.texts()


def window(a, t0, t1):
    k = (a["t"] >= t0) & (a["t"] < t1)
    return {key: v[k] for key, v in a.items()}


def test_manual_control_loss_after_an_earlier_return_is_carried_out():
    """Defect 3: heartbeat loss in hover -> Return; heartbeats resume; Position accepted;
    MANUAL_CONTROL stops -> "manual control lost: return" must also *be* a return."""
    sim = Sim(airborne((0.0, 0.0, -6.0)))
    sim.cmd.set_param_override("COM_DL_LOSS_T", DL_LOSS_T)
    rc_loss_t = DEFAULTS["COM_RC_LOSS_T"]
    st = {}
    T_DL_OFF, T_DL_ON, T_POS, T_RC_OFF = 1.0, 3.0, 3.5, 5.0

    def script(s):
        if s.t < T_DL_OFF or s.t >= T_DL_ON:
            s.cmd.gcs_link(seen=True)
        if T_DL_ON <= s.t < T_RC_OFF:
            stick(s)                                 # centred sticks: hold where it is
        if s.t >= T_POS and "pos" not in st:
            st["pos"] = s.cmd.set_mode(FlightMode.POSITION)
            st["z_pos"] = float(s.plant.x[2])

    t_end = T_RC_OFF + rc_loss_t + 3.0
    sim.run(t_end, script)
    a = sim.arrays()
    # 1. link lost: Return within COM_DL_LOSS_T (+ one frame), descending (home is below)
    ret = window(a, T_DL_OFF + DL_LOSS_T + 0.05, T_DL_ON)
    assert set(ret["mode"]) == {"return"}, set(ret["mode"])
    assert ret["x"][-1, 2] > ret["x"][0, 2] + 0.2            # NED z grows: going down
    # 2. link back and Position accepted: Position, holding its height (0.3 m: the
    # operator step's z integral settles a step of the reference within that, §4.2)
    assert st["pos"].ok, st["pos"]
    # (the script runs before each frame: the last stick reaches the frame before T_RC_OFF,
    # so the loss can be declared from the frame at T_RC_OFF - FRAME_S + COM_RC_LOSS_T)
    pos = window(a, T_POS + 0.05, T_RC_OFF + rc_loss_t - 1.5 * FRAME_S)
    assert set(pos["mode"]) == {"position"}
    assert np.max(np.abs(pos["x"][:, 2] - st["z_pos"])) < 0.3
    # 3. sticks stop: the announced return is carried out within COM_RC_LOSS_T + 0.1 s,
    # and the vehicle goes down again
    assert any("manual control lost" in s for s in texts(sim))
    after = window(a, T_RC_OFF + rc_loss_t + 0.1, t_end)
    assert set(after["mode"]) == {"return"}, set(after["mode"])
    assert after["x"][-1, 2] > after["x"][0, 2] + 0.2
    assert not np.any(after["phase"] == "disarmed") or after["x"][-1, 2] > -0.2


# --- the composition table -----------------------------------------------------------------
# Each row: where it starts, parameter overrides, events (simulated time, what happens) and,
# after each event, (from, to, modes allowed, motion) checked on the recorded run.
# Motions: "down" the vehicle descends by more than 0.2 m over the window; "level" its height
# changes by less than 0.4 m (0.3 m the z integral's settling, §4.2, plus the brake of a
# moving reference); "stopped" horizontal speed below 0.3 m/s at the window's end; "landed"
# disarmed on the ground by the window's end; "any" no check.


def _dl_off(s):      # heartbeats only before 1 s and from 3 s on
    if s.t < 1.0 or s.t >= 3.0:
        s.cmd.gcs_link(seen=True)


def _once(key, fn):
    def run(s, st):
        if key not in st:
            st[key] = fn(s)
    return run


ROWS = {
    "datalink loss, regain, Position, RC loss": dict(
        start=(0.0, 0.0, -6.0), params={"COM_DL_LOSS_T": DL_LOSS_T}, until=9.0,
        every=lambda s, st: (_dl_off(s), stick(s) if 3.0 <= s.t < 5.0 else None),
        events=[(3.5, _once("pos", lambda s: s.cmd.set_mode(FlightMode.POSITION)))],
        checks=[(2.05, 3.0, {"return"}, "down"),
                (3.55, 5.4, {"position"}, "level"),
                (5.0 + DEFAULTS["COM_RC_LOSS_T"] + 0.1, 9.0, {"return"}, "down")]),
    "battery low during Return, then critical": dict(
        start=(8.0, 0.0, -5.0), params={}, until=9.0,
        every=lambda s, st: s.sim_param("SIM_BAT_SOC",
                                        0.5 if s.t < 2.0 else 0.14 if s.t < 5.0 else 0.06),
        events=[(0.5, _once("rtl", lambda s: s.cmd.return_to_launch()))],
        checks=[(0.6, 5.0, {"return"}, "any"),             # low battery: Return already
                (5.2, 9.0, {"land"}, "down")]),             # critical: land where it is
    "GPS loss during Land": dict(
        start=(2.0, 1.0, -4.0), params={}, until=20.0,
        every=lambda s, st: s.sim_param("SIM_GPS_NOFIX", s.t >= 1.5),
        events=[(0.5, _once("land", lambda s: s.cmd.land()))],
        checks=[(0.6, 1.5, {"land"}, "down"),
                (1.5 + DEFAULTS["COM_POS_FS_DELAY"] + 0.1, 20.0, {"land", "hold"}, "landed")]),
    "geofence breach during Mission": dict(
        start=(0.0, 0.0, -5.0), params={"GF_MAX_HOR_DIST": 5.0}, until=12.0,
        mission=[(20.0, 0.0, 5.0)],
        every=lambda s, st: None,
        events=[(0.3, _once("go", lambda s: s.cmd.start_mission()))],
        checks=[(0.4, 1.0, {"mission"}, "level"),
                (9.0, 12.0, {"hold"}, "stopped")]),
}


def _motion_ok(w, motion) -> bool:
    x = w["x"]
    if motion == "any":
        return True
    if motion == "down":
        return x[-1, 2] > x[0, 2] + 0.2
    if motion == "level":
        return np.ptp(x[:, 2]) < 0.4
    if motion == "stopped":
        return np.hypot(x[-1, 3], x[-1, 4]) < 0.3
    if motion == "landed":
        return not w["armed"][-1] and x[-1, 2] > -0.2
    raise ValueError(motion)


def _fly(row):
    from autopilot.geo import global_from_ned
    from autopilot.vehicle_api import MissionItem, MissionType
    sim = Sim(airborne(row["start"]))
    for name, value in row["params"].items():
        sim.cmd.set_param_override(name, value)
    if "mission" in row:
        items = []
        for k, (n, e, alt) in enumerate(row["mission"]):
            lat, lon, _ = global_from_ned([n, e, 0.0], sim.plant.home)
            items.append(MissionItem(k, 6, 16, 0.0, 0.0, 0.0, float("nan"),
                                     int(round(lat * 1e7)), int(round(lon * 1e7)), alt))
        sim.cmd.missions.replace(MissionType.MISSION, items)
    st = {}

    def script(s):
        row["every"](s, st)
        for t_ev, fn in row["events"]:
            if s.t >= t_ev:
                fn(s, st)

    sim.run(row["until"], script, stop=lambda s: not s.ap.flight.armed)
    return sim, st


@pytest.mark.parametrize("name", sorted(ROWS))
def test_failsafe_composition(name):
    row = ROWS[name]
    sim, st = _fly(row)
    a = sim.arrays()
    for key, out in st.items():
        assert out is None or getattr(out, "ok", True), (key, out)
    failures = []
    for t0, t1, modes, motion in row["checks"]:
        w = window(a, t0, min(t1, a["t"][-1] + 1e-9))
        if len(w["t"]) == 0:
            failures.append((t0, t1, "no frames (run ended early)"))
            continue
        got = set(w["mode"])
        if not got <= modes:
            failures.append((t0, t1, f"modes {sorted(got)}, expected {sorted(modes)}"))
        if not _motion_ok(w, motion):
            failures.append((t0, t1, f"motion not {motion}: z {w['x'][0, 2]:.2f} -> "
                                     f"{w['x'][-1, 2]:.2f}, armed {w['armed'][-1]}"))
    assert failures == [], (failures, texts(sim))
