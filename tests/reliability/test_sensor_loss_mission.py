"""A sensor dies in a mission (issue 18): without the barometer or the magnetometer the
mission completes; without the GPS the vehicle lands and disarms.

On the in-process loop (the real plant, autopilot and face; deterministic), an EKF
vehicle flies a 15 m square at 5 m.  Seven seconds into the mission a ground station
sends MAV_CMD_INJECT_FAILURE (the sensor OFF: the plant clears its bits in HIL_SENSOR
and reads 0).  The test checks that the sensor really is gone from every frame after,
that the loss is announced, and that the mission still finishes and ends where it
should.

The bounds, from what is left to navigate on:
- without the barometer the height is the GPS's, whose slow error is 1 m 1σ
  (docs/model.md §9): within 2.5 m of the mission's 5 m is 2.5σ;
- the end is judged on the truth against the last waypoint: the horizontal estimate
  carries the GPS's wander, 0.5 m 1σ per axis, so 1.5 m in the plane is about 3σ.
Measured: a height error of 0.23 m (baro lost) and 0.27 m (mag lost), the end 0.45 m
from the last waypoint, the last waypoint reached at 51.2 s in both.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.mission_transfer import Status, Upload, WireItem, run_transfer
from gcs_tools.vehicle import Target, run_command, set_mode_command
from sitl.model.dynamics import X_P
from sitl.plant import DEFAULT_HOME

M = mavlink
ALT_M = 5.0
SQUARE = ((15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (0.0, 0.0))
T_MISSION_S, T_FAIL_S, T_END_S = 15.0, 22.0, 150.0
BITS = {"baro": 0x800, "mag": 0x1C0}                   # HIL_SENSOR fields_updated
UNITS = {"baro": (M.FAILURE_UNIT_SENSOR_BARO, "Barometer"),
         "mag": (M.FAILURE_UNIT_SENSOR_MAG, "Magnetometer")}


class _SensorBits:
    """A HIL listener (autopilot.vehicle_api.HilListener): each HIL_SENSOR's time and
    fields_updated, as the autopilot receives them."""

    def __init__(self):
        self.frames: list[tuple[float, int]] = []

    def accepts(self, addr) -> bool:
        return True

    def on_hil(self, msgs) -> None:
        for m in msgs:
            if m.get_type() == "HIL_SENSOR":
                self.frames.append((m.time_usec * 1e-6, m.fields_updated))


@pytest.fixture(scope="module")
def schedule():
    from autopilot.schedule import design_schedule
    return design_schedule()


def _mission_then_failure(loop: InProcessLoop, unit: int):
    """Fly the square from T_MISSION_S, fail ``unit`` (OFF) at T_FAIL_S through MAVLink;
    the ground link, the failure's time and where the vehicle was then (truth)."""
    items = [WireItem.at_offset(DEFAULT_HOME, n, e, ALT_M, param2=0.5) for n, e in SQUARE]
    loop.run_to(T_MISSION_S)
    link = loop.ground()
    hb = link.wait_vehicle(1, 10.0)
    target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
    up = run_transfer(link, Upload(target.system, target.component,
                                   M.MAV_MISSION_TYPE_MISSION, items))
    assert up.status is Status.SUCCESS, up.reason()
    command, params = set_mode_command(target, "mission")
    assert run_command(link, target, command, params).accepted
    loop.run_to(T_FAIL_S)
    where = loop.plant.x[X_P:X_P + 3].copy()
    r = run_command(link, target, M.MAV_CMD_INJECT_FAILURE,
                    (unit, M.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0))
    assert r.accepted, r.describe()
    return link, loop.time_s, where


@pytest.mark.parametrize("sensor", ["baro", "mag"])
def test_a_sensor_lost_in_a_mission_is_announced_and_the_mission_completes(schedule, sensor):
    unit, label = UNITS[sensor]
    bits = _SensorBits()
    with InProcessLoop.build(estimator="ekf", takeoff_alt_m=ALT_M, schedule=schedule,
                             seed=4) as loop:
        loop.ap.add_hil_listener(bits)
        link, t_fail, _ = _mission_then_failure(loop, unit)
        texts, reached, worst_dz, t = [], None, 0.0, t_fail
        while reached is None and t < T_END_S:
            t += 0.1
            loop.run_to(t)
            worst_dz = max(worst_dz, abs(-loop.plant.x[X_P + 2] - ALT_M))
            for m in link.recv(0.0):
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m.get_type() == "MISSION_ITEM_REACHED" and m.seq == len(SQUARE) - 1:
                    reached = t
        end = loop.plant.x[X_P:X_P + 3].copy()
    # the sensor is really gone from every frame after the injection (before, it came at
    # its own rate: in some of the frames)
    before = [f for ts, f in bits.frames if ts < t_fail - 0.1]
    after = [f for ts, f in bits.frames if ts > t_fail + 0.01]
    assert before and any(f & BITS[sensor] == BITS[sensor] for f in before[-50:])
    assert after and not any(f & BITS[sensor] for f in after), "the sensor still reports"
    assert f"Sensor failure: {label} off" in texts, texts
    figures = (f"{sensor} lost at {t_fail:.1f} s; last waypoint at {reached} s; worst height "
               f"error {worst_dz:.2f} m; end {math.hypot(end[0], end[1]):.2f} m from it")
    assert reached is not None, figures
    assert worst_dz < 2.5, figures
    assert math.hypot(end[0], end[1]) < 1.5, figures


def test_the_gps_lost_in_a_mission_lands_in_place_and_disarms(schedule):
    """GPS OFF in the same mission: with no position to fly it on, the position failsafe
    lands where the vehicle is (after COM_POS_FS_DELAY) and it disarms on the ground; the
    mission does not go on (no later waypoint is reached).

    Where it lands is not "in place" to the metre: it was on the first leg at the cruise
    speed (2 m/s) and flies on for the delay (1 s, 2 m), brakes at MPC_ACC_HOR (1.5 m/s²,
    1.3 m), and descends 5 m on an estimate coasting on the IMU alone.  Measured: 6.9 m
    from where the GPS was lost.  10 m is the bound: flown on, the mission would have
    turned east at (15, 0), which puts every later point more than 10 m away."""
    with InProcessLoop.build(estimator="ekf", takeoff_alt_m=ALT_M, schedule=schedule,
                             seed=4) as loop:
        link, t_fail, lost_at = _mission_then_failure(loop, M.FAILURE_UNIT_SENSOR_GPS)
        texts, disarmed, reached, t = [], None, [], t_fail
        while disarmed is None and t < t_fail + 60.0:
            t += 0.1
            loop.run_to(t)
            for m in link.recv(0.0):
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m.get_type() == "MISSION_ITEM_REACHED":
                    reached.append(m.seq)
                elif (m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED):
                    disarmed = t
        end = loop.plant.x[X_P:X_P + 3].copy()
    figures = (f"GPS lost at {t_fail:.1f} s; disarmed at {disarmed} s; landed "
               f"{math.hypot(end[0] - lost_at[0], end[1] - lost_at[1]):.2f} m from where "
               f"it was lost; texts {texts}")
    assert any("GPS lost" in s and "landing" in s for s in texts), figures
    assert disarmed is not None, figures
    assert end[2] > -0.3, figures                          # on the ground (CoM on the gear)
    assert not [seq for seq in reached if seq > 0], (reached, figures)   # no further waypoint
    assert math.hypot(end[0] - lost_at[0], end[1] - lost_at[1]) < 10.0, figures
