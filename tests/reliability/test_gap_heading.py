"""After a sensor gap the EKF's heading waits for its tilt: no flyaway (issue 18).

Found by a CI-like run of ``test_sensor_gap.py`` (about 1 run in 30 over UDP, where the
gap's start varies with the wall clock) and pinned here on the in-process loop, which is
deterministic: a 10 m EKF hover, seed 28, a 1 s ``SIM_DROP_FOR`` from 27.11 s.  In the
gap the motors hold the last command for 0.5 s and then stop; the vehicle rolled about
50° and yawed, and the estimate, propagated on the mean of the rates at the gap's ends,
came out of it 30° off in roll and 20° in yaw.  The magnetometer's heading is read
through the tilt (at the plant's 65° inclination a tilt error ε reads as about 2ε of
heading), so fusing it at once pulled the yaw further off; the gate then refused the
right heading for 5 s while the position controller, steering on a 30° yaw error, flew
the vehicle 14 m (33 m over UDP, then into the ground).  Now the heading waits with the
gravity direction for the GPS tilt window, and the vehicle comes back.

The bounds: the attitude 1σ a 1 s gap adds is 0.2 rad per axis, so until the tilt window
(about 1 s) corrects it the acceleration error is about g·0.2 = 2 m/s² and the
position error ½·2·1.5² ≈ 2 m (1σ); 5 m is 2.5σ of that, and a third of the flyaway.  At
the end the hold is back within 1.5 m of where it hovered: the GPS's slow error (0.5 m
1σ per axis, 60 s correlation, docs/model.md §9) moves by 0.26 m per axis in 9 s, so
1.5 m is beyond 4σ in the plane.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.params import ParamClient
from gcs_tools.vehicle import Target
from sitl.model.dynamics import X_P, X_V

PLANT_COMPONENT = 25
T_GAP_S = 27.11
GAP_S = 1.0


@pytest.fixture(scope="module")
def schedule():
    from autopilot.schedule import design_schedule
    return design_schedule()


def _gap_from_here(loop: InProcessLoop, gap_s: float, watch_s: float):
    """SIM_DROP_FOR ``gap_s`` now (a ground tool's PARAM_SET to the plant), then ``watch_s``
    of flight: (hover point, largest horizontal departure from it, the lowest depth)."""
    hover = loop.plant.x[X_P:X_P + 3].copy()
    link = loop.ground()
    hb = link.wait_vehicle(1, 10.0)
    assert hb is not None
    target = Target(hb.get_srcSystem(), PLANT_COMPONENT, hb)
    ParamClient(link, target, component=PLANT_COMPONENT).set(
        "SIM_DROP_FOR", gap_s, mavlink.MAV_PARAM_TYPE_REAL32)
    t0 = loop.time_s
    worst, lowest, t = 0.0, -math.inf, t0
    while t < t0 + watch_s:
        t += 0.02
        loop.run_to(t)
        x = loop.plant.x
        worst = max(worst, math.hypot(x[X_P] - hover[0], x[X_P + 1] - hover[1]))
        lowest = max(lowest, x[X_P + 2])
    return hover, worst, lowest


def test_a_gap_that_tumbles_the_vehicle_does_not_fly_it_away(schedule):
    with InProcessLoop.build(estimator="ekf", takeoff_alt_m=10.0, schedule=schedule,
                             seed=28) as loop:
        loop.run_to(T_GAP_S)
        assert loop.plant.x[X_P + 2] < -9.0                  # in the 10 m hover
        hover, worst, lowest = _gap_from_here(loop, GAP_S, 9.0)
        end = loop.plant.x
        back = math.hypot(end[X_P] - hover[0], end[X_P + 1] - hover[1])
        counts = loop.ap.source.est.health().innovation_rejections
    figures = (f"departed {worst:.2f} m at most, {back:.2f} m from the hover at the end, "
               f"lowest {-lowest:.2f} m up; gate counts {counts}")
    assert counts.get("mag_waits_tilt", 0) > 0, figures       # the heading did wait
    assert lowest < -5.0, figures                              # caught well above ground
    assert worst < 5.0, figures
    assert back < 1.5, figures
    assert math.hypot(end[X_V], end[X_V + 1]) < 0.3, figures   # and holding again


def test_a_three_second_gap_on_the_ekf_falls_is_caught_and_holds_again(schedule):
    """The issue's longest gap, on the EKF (the lockstep UDP cases fly it on the truth):
    3 s without frames in a 60 m hover, the motors held 0.5 s and then off, so the vehicle
    falls for 2.5 s, at up to the 6.5 m/s its windmilling rotors allow (about 12 m).  It
    must be caught in the air and hold again.

    Bounds: it fell more than 8 m (2.5 s at half that speed: the catch was really tested);
    caught above 10 m; at the end within 1.5 m of the hover point horizontally and still
    (|v| < 0.3 m/s), as in the 1 s case above.

    This was a known defect until the mixer kept the attitude part of a saturated command
    (``QS_MIX_PRIO``, autopilot.control.desaturate): the catch asked every motor for more
    than V_bus, all four were clipped to it, no differential was left, and the vehicle
    tumbled through ±180° twice and ended 38-70 m away, once 0.1 m above the ground.  Now
    (seed 28, settled at 60 m): caught at 45.4 m, back at the point 0.13 m off, 2.6 m the
    largest departure."""
    with InProcessLoop.build(estimator="ekf", takeoff_alt_m=60.0, schedule=schedule,
                             seed=28) as loop:
        t = 30.0
        loop.run_to(t)
        while (loop.plant.x[X_P + 2] > -59.0 or abs(loop.plant.x[X_V + 2]) > 0.1) and t < 120.0:
            t += 0.5
            loop.run_to(t)                              # up at 60 m and still
        assert loop.plant.x[X_P + 2] < -59.0
        hover, worst, lowest = _gap_from_here(loop, 3.0, 15.0)
        end = loop.plant.x.copy()
    back = math.hypot(end[X_P] - hover[0], end[X_P + 1] - hover[1])
    figures = (f"fell to {-lowest:.1f} m from {-hover[2]:.1f} m; departed {worst:.2f} m at "
               f"most, {back:.2f} m from the hover at the end")
    assert hover[2] - lowest < -8.0, figures               # it really fell
    assert lowest < -10.0, figures                         # caught well above the ground
    assert back < 1.5, figures
    assert math.hypot(end[X_V], end[X_V + 1]) < 0.3 and abs(end[X_V + 2]) < 0.3, figures
