"""An airborne start on the EKF: flown on the plant's truth until the EKF is ready, then on
the EKF in the plant's frame (autopilot/app.py, the module docstring).

Before, the vehicle fell 10 m to the ground while the EKF converged (it aligns at rest),
and the EKF's height origin was left 10 m up, so a Land later aimed 10 m above the ground.

In process (plant and autopilot objects, MAVLink bytes through memory), seed 7, a start
at 10 m.  Bounds, from the sensors the EKF is left with once it flies: the GPS's slow
error is 0.5 m (1σ) per axis horizontally and 1 m vertically (docs/model.md §9), and
the hold follows the estimate, so the vehicle stays within 3σ of its start: 2.1 m in the
plane (3 × 0.5 √2) and 3 m in height; on the truth until the hand-over, it is within
5 cm there.  Then a Land must stop the motors on the ground, not above it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.vehicle import Target, run_command
from sitl.plant import InitialState
from sitl.model.dynamics import X_P

START = (0.0, 0.0, -10.0)


@pytest.mark.slow
def test_an_airborne_start_on_the_ekf_holds_then_lands_on_the_ground(tmp_path):
    with InProcessLoop.build(seed=7, estimator="ekf", initial_state=InitialState(
            p_ned=START, airborne=True), hold_heading_deg=0.0, run_dir=tmp_path) as loop:
        ap = loop.ap
        worst_bridge = 0.0
        while ap.bridging and loop.time_s < 30.0:
            loop.run_to(loop.time_s + 0.1)
            worst_bridge = max(worst_bridge, float(np.linalg.norm(loop.plant.x[X_P:X_P + 3]
                                                                  - START)))
        t_handover = loop.time_s
        assert not ap.bridging, "the EKF never became ready in the hover"
        assert ap.source.ready()
        worst_h = worst_v = 0.0
        while loop.time_s < t_handover + 20.0:
            loop.run_to(loop.time_s + 0.1)
            d = loop.plant.x[X_P:X_P + 3] - START
            worst_h, worst_v = max(worst_h, math.hypot(d[0], d[1])), max(worst_v, abs(d[2]))
        link = loop.ground()
        hb = link.wait_vehicle(1, 10.0)
        cmd = run_command(link, Target(hb.get_srcSystem(), hb.get_srcComponent(), hb),
                          mavlink.MAV_CMD_NAV_LAND, ())
        assert cmd.accepted, cmd.describe()
        while ap.flight.armed and loop.time_s < t_handover + 60.0:
            loop.run_to(loop.time_s + 0.5)
            link.recv()
        assert not ap.flight.armed, "not landed and disarmed"
    figures = (f"hand-over at {t_handover:.1f} s; before it {worst_bridge:.3f} m from the "
               f"start; after it {worst_h:.2f} m across, {worst_v:.2f} m in height")
    print(figures)
    assert t_handover < 20.0, figures
    assert worst_bridge < 0.05, figures
    assert worst_h < 2.1 and worst_v < 3.0, figures
    t = np.load(tmp_path / "truth.npy")
    u = sum(t[f"u{i}_cmd_V"] for i in range(1, 5))
    k = np.flatnonzero((u == 0.0) & (t["t_s"] > t_handover))[0]
    assert t["f_ground_d_N"][k] < 0.0, f"motors off {-t['p_d_m'][k]:.2f} m up; {figures}"
