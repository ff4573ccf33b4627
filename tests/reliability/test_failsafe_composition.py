"""Failsafes compose (issue 18, defect 3 and the composition table).

In-process closed loop (the plant object and the autopilot object, frame by frame, on
simulated time: ``tests/flight/flight_sim.py``), ``--estimator truth``.  Each row is a
sequence of events; after every event the test asserts the mode the vehicle is in and
how it moves (climbing, descending, holding height, landed and disarmed).
"""

from __future__ import annotations

import numpy as np

from autopilot.flight_params import DEFAULTS
from autopilot.vehicle_api import FlightMode
from flight.flight_sim import Sim, airborne, stick

DL_LOSS_T = 1.0                      # COM_DL_LOSS_T for these runs, s (default 10 s)


def texts(sim):
    return [t for _, t in sim.cmd.announcements]


def window(a, t0, t1):
    k = (a["t"] >= t0) & (a["t"] < t1)
    return {key: v[k] for key, v in a.items()}


def test_manual_control_loss_after_an_earlier_return_is_carried_out():
    """Defect 3: heartbeat loss in hover -> Return; heartbeats resume; Position accepted;
    MANUAL_CONTROL stops -> "manual control lost: return" must also *be* a return."""
    sim = Sim(airborne((0.0, 0.0, -6.0)), airborne_hold=True)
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
    pos = window(a, T_POS + 0.05, T_RC_OFF + rc_loss_t)
    assert set(pos["mode"]) == {"position"}
    assert np.max(np.abs(pos["x"][:, 2] - st["z_pos"])) < 0.3
    # 3. sticks stop: the announced return is carried out within COM_RC_LOSS_T + 0.1 s,
    # and the vehicle goes down again
    assert any("manual control lost" in s for s in texts(sim))
    after = window(a, T_RC_OFF + rc_loss_t + 0.1, t_end)
    assert set(after["mode"]) == {"return"}, set(after["mode"])
    assert after["x"][-1, 2] > after["x"][0, 2] + 0.2
    assert not np.any(after["phase"] == "disarmed") or after["x"][-1, 2] > -0.2
