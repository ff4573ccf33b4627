"""The upper level's contract with the LQR (control.py edits) and the setpoint post-processing,
without a plant: bumpless hover ↔ automatic, integrators following h, thrust feed-forward,
working points on the grid and slewed, ω_{r/i} from the heading rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control import LqrController, Setpoint, yaw_frame
from autopilot.flight import FlightConstants, FlightLogic, tilted_frame
from autopilot.trajectory import RefPoint
from flight_sim import schedule


def sim_state(p, v=(0, 0, 0), yaw=0.0):
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    omega = schedule().omega[0, 1]                       # hover trim rotor speeds
    return np.concatenate([p, v, q, [0, 0, 0], omega, [1.0]])


def test_hover_to_automatic_is_bumpless_and_integrators_are_the_position_error():
    ctl = LqrController(schedule())
    x = sim_state([0.3, -0.2, -10.1], v=[0.1, 0.0, 0.0], yaw=0.2)
    p_ref = np.array([0.0, 0.0, -10.0])
    R = yaw_frame(0.2)
    u_hover = ctl.command(Setpoint("hover", R, p_ref_ned=p_ref), x, 12.6, 0.004)
    u_auto = ctl.command(Setpoint("automatic", R, p_ref_ned=p_ref), x, 12.6, 0.004)
    assert u_auto == pytest.approx(u_hover, abs=1e-9)
    R_hi = yaw_frame(0.2).T
    assert ctl.integrators == pytest.approx(R_hi @ (x[:3] - p_ref) + 0.004 * (R_hi @ x[3:6]),
                                            abs=1e-12)


def test_automatic_integrators_follow_the_heading():
    ctl = LqrController(schedule())
    x = sim_state([1.0, 0.0, -10.0])
    ctl.command(Setpoint("automatic", yaw_frame(0.0), p_ref_ned=np.array([0, 0, -10.0])), x,
                12.6, 0.0)
    before = ctl.integrators.copy()                      # (1, 0, 0) in h = i
    ctl.command(Setpoint("automatic", yaw_frame(math.pi / 2), p_ref_ned=np.array([0, 0, -10.0])),
                x, 12.6, 0.0)
    # the same NED error (1 m north) in the new h (x east, y south... of h: −y)
    assert before == pytest.approx([1.0, 0.0, 0.0])
    assert ctl.integrators == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)


def test_thrust_feed_forward_is_a_pure_collective():
    ctl = LqrController(schedule())
    x = sim_state([0.0, 0.0, -10.0])
    base = ctl.command(Setpoint("hover", np.eye(3), p_ref_ned=np.array([0, 0, -10.0])), x, 12.6, 0.0)
    more = ctl.command(Setpoint("hover", np.eye(3), p_ref_ned=np.array([0, 0, -10.0]),
                                thrust_ff_m_s2=1.0), x, 12.6, 0.0)
    d = more - base
    assert np.all(d > 0.1) and np.ptp(d) < 1e-6               # same on every motor


def test_working_point_is_clamped_to_the_grid_and_slewed():
    fl = FlightLogic(FlightConstants(wp_slew_m_s2=2.0))
    rp = lambda v, vz: RefPoint(np.zeros(3), np.array([v, 0.0, -vz]), np.zeros(3), 0.0, 0.0,  # noqa
                                v, False)
    sp = fl.auto_setpoint(rp(5.0, 3.0))
    fl._finish(sp, 0.004)
    assert (sp.speed_m_s, sp.climb_m_s) == (3.0, 1.0)           # the grid's corner
    sp = fl.auto_setpoint(rp(0.0, -2.0))
    fl._finish(sp, 0.004)
    assert sp.speed_m_s == pytest.approx(3.0 - 0.008)           # slewed at 2 m/s²
    assert sp.climb_m_s == pytest.approx(1.0 - 0.008)


def test_reference_rate_fed_forward_and_steps_are_not_rates():
    fl = FlightLogic()
    sp = Setpoint("hover", tilted_frame(0.0))
    fl._finish(sp, 0.004)
    sp = Setpoint("hover", tilted_frame(0.004 * 0.5))           # 0.5 rad/s yaw
    fl._finish(sp, 0.004)
    assert sp.w_ri_r == pytest.approx([0.0, 0.0, 0.5], abs=1e-6)
    sp = Setpoint("hover", tilted_frame(1.0))                   # a jump: a step, not a rate
    fl._finish(sp, 0.004)
    assert np.all(sp.w_ri_r == 0.0)


def test_acceleration_tilts_r_and_asks_for_thrust():
    fl = FlightLogic()                                          # heading east, accelerating
    sp = fl.auto_setpoint(RefPoint(np.zeros(3), np.zeros(3), np.array([0.7, 1.0, -0.5]),
                                   math.pi / 2, 0.0, 0.0, False))
    thrust_dir = -sp.R_ir[:, 2]                                 # −z of r in NED
    need = np.array([0.7, 1.0, -0.5]) - np.array([0.0, 0.0, 9.81])   # specific force a − g
    assert thrust_dir == pytest.approx(need / np.linalg.norm(need), abs=1e-9)
    assert sp.thrust_ff_m_s2 == pytest.approx(np.linalg.norm(need) - 9.81)
    assert math.atan2(sp.R_ir[1, 0], sp.R_ir[0, 0]) == pytest.approx(math.pi / 2)
