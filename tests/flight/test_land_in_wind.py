"""Land in a steady 5 m/s wind: the motors stop on the ground, not in the air.

The land detector judges ground contact by the part of the weight the rotors do not
carry, with the thrust from ΣΩ² against a hover reference.  A rotor in a crosswind
makes more thrust per ΣΩ² (translational lift): in 5 m/s the vehicle hovers on 0.85 of
the still-air trim.  With that trim as the reference the detector saw a hovering
vehicle as resting on the ground, and Land cut the motors 4.7 m up (the paper's
design) or 3.6 m up (with the position integral); the vehicle fell at 4.7 m/s.  The
reference is now learned in flight (autopilot.hover_thrust).

In process (plant and autopilot objects, MAVLink bytes through memory), truth
estimator, through the autopilot's ground-station face as a ground station sends it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.params import ParamClient
from gcs_tools.vehicle import Target, run_command

WIND_M_S = 5.0
TAKEOFF_M = 5.0
# MIL-F-8785C's moderate low-altitude turbulence: W20 = 30 kn. In it the thrust per ΣΩ²
# swings with the gusts, and the detector's support test without a stopped v_z cut the
# motors 9.2 m up (the turbulence scenario); the detector now wants the stop with GPS
MODERATE_W20_M_S = 15.4


@pytest.mark.parametrize("pos_int, w20", [(0, 0.0), (1, 0.0), (1, MODERATE_W20_M_S)],
                         ids=["paper design", "position integral", "moderate turbulence"])
def test_land_in_a_5_m_s_wind_stops_the_motors_on_the_ground(tmp_path, pos_int, w20):
    with InProcessLoop.build(seed=3, estimator="truth", takeoff_alt_m=TAKEOFF_M,
                             run_dir=tmp_path) as loop:
        loop.plant.wind.set_steady(WIND_M_S, 270.0)          # from the west: blows east
        loop.plant.wind.set_turbulence(w20)                  # Dryden; 0: none
        link = loop.ground()
        hb = link.wait_vehicle(1, 30.0)
        target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        ok, got = ParamClient(link, target).set("QS_POS_INT", float(pos_int),
                                                mavlink.MAV_PARAM_TYPE_REAL32)
        assert ok and got == pos_int, got
        loop.run_to(20.0)                                   # up, and settled in the wind
        assert -loop.plant.x[2] > TAKEOFF_M - 0.5
        cmd = run_command(link, target, mavlink.MAV_CMD_NAV_LAND, ())
        assert cmd.accepted, cmd.describe()
        while loop.time_s < 60.0 and loop.ap.flight.armed:
            loop.run_to(loop.time_s + 1.0)
            link.recv()
        assert not loop.ap.flight.armed, "not landed and disarmed within 40 s"
    t = np.load(tmp_path / "truth.npy")
    if not w20:
        assert abs(np.median(t["wind_e_m_s"][t["t_s"] > 10]) - WIND_M_S) < 0.01
    else:   # the gusts were there: σ_u is 2.9 m/s at 5 m (docs/model.md §9), ≫ 1 m/s
        assert np.std(t["wind_e_m_s"][t["t_s"] > 10]) > 1.0
    u = sum(t[f"u{i}_cmd_V"] for i in range(1, 5))
    off = np.flatnonzero((u == 0.0) & (t["t_s"] > 20.0))
    k = off[0]
    height = float(t["p_d_m"][0] - t["p_d_m"][k])          # above the resting point
    support = -float(t["f_ground_d_N"][k])                  # the ground's upward force
    print(f"motors off at t = {t['t_s'][k]:.2f} s, {height:.3f} m up, ground force "
          f"{support:.2f} N, fastest descent {t['v_d_m_s'].max():.2f} m/s")
    # on the gear (the resting point ± the gear's compression), carrying weight
    assert abs(height) < 0.05 and support > 0.0
    # the descent never ran away: MPC_Z_VEL_MAX_DN is 1 m/s (5 % for the step response);
    # in turbulence the vertical gusts (σ_w 1.5 m/s) move it more, and the test is the
    # height at which the motors stopped
    if not w20:
        assert t["v_d_m_s"].max() < 1.05


def test_the_thrust_reference_learns_omega_squared_per_g_and_ignores_the_ground():
    from autopilot.hover_thrust import G_M_S2, HoverThrust
    trim = 4 * 362.0 ** 2
    ht = HoverThrust(trim, tau_s=2.0)
    # climbing at 0.2 g on 0.85 of the trim's ΣΩ² in a wind: thrust = weight at 0.85/1.2
    for _ in range(5000):                                   # 20 s at 250 Hz: 10 τ
        ht.update(0.004, 0.85 * trim, -1.2 * G_M_S2)
    # what is left of the 0.29 step is e^-10 of it, 2e-5 of the value: 1e-4 is 5 times that
    assert ht.omega_sq == pytest.approx(0.85 / 1.2 * trim, rel=1e-4)
    assert ht.ratio(0.85 * trim) == pytest.approx(1.2, rel=1e-4)
    learned = ht.omega_sq
    # on the ground, rotors idling, or a free fall: no sample moves it
    for omega_sq, fz in [(0.1 * trim, -G_M_S2), (trim, -0.1 * G_M_S2), (2.0 * trim, -G_M_S2)]:
        ht.update(0.004, omega_sq, fz)
    assert ht.omega_sq == learned
    # a long run of samples at the edge of plausible stays within [0.6, 1.3] of the trim
    for _ in range(10_000):
        ht.update(0.004, 0.5 * trim, -1.5 * G_M_S2)
    assert ht.omega_sq == pytest.approx(0.6 * trim)
    with pytest.raises(ValueError):
        HoverThrust(0.0)
