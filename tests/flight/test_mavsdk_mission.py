"""The mission flown from MAVSDK: Mission plugin upload/start, Action arm / return to launch,
Offboard set_velocity_ned — plant and autopilot as processes in lockstep, MAVSDK the only
client (``mavsdk`` package, its native binding)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from autopilot.geo import global_from_ned
from flight_procs import MavlinkFlight

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionResult  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan, MissionResult  # noqa: E402
from mavsdk.plugins.offboard import Offboard, OffboardResult, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

HOME = (50.2885, 18.6773, 0.0)


def until(fn, timeout: float, period: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(period)
    return None


def item(n, e, alt, speed=2.0):
    lat, lon, _ = global_from_ned([n, e, 0.0], HOME)
    return MissionItem(lat, lon, alt, speed, True, math.nan, math.nan,
                       MissionItem.CameraAction.NONE, math.nan, math.nan, 1.0, math.nan,
                       math.nan, MissionItem.VehicleAction.NONE)


def test_mavsdk_mission_return_and_offboard_velocity(tmp_path):
    with MavlinkFlight(tmp_path, 41, connect=False) as m:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{14540 + m.instance}") == \
                ConnectionResult.SUCCESS
            system = sdk.first_autopilot(30.0)
            assert system is not None
            tel, act, mis, off = Telemetry(system), Action(system), Mission(system), \
                Offboard(system)
            assert until(lambda: tel.health_all_ok() and tel.health().is_armable, 30.0)
            plan = MissionPlan([item(8, 0, 4), item(8, 8, 4), item(0, 8, 5)])
            assert mis.upload_mission(plan) == MissionResult.SUCCESS
            assert act.arm() == ActionResult.SUCCESS
            assert mis.start_mission() == MissionResult.SUCCESS
            assert until(mis.is_mission_finished, 120.0), mis.mission_progress()
            # offboard: velocity north for a while, then stop streaming → the autopilot holds
            for _ in range(10):
                off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            assert off.start() == OffboardResult.SUCCESS
            n0 = tel.position_velocity_ned().position.north_m
            deadline = time.monotonic() + 4.0
            while time.monotonic() < deadline:
                off.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
                time.sleep(0.05)
            assert tel.position_velocity_ned().position.north_m > n0 + 1.0
            assert off.stop() == OffboardResult.SUCCESS
            assert act.return_to_launch() == ActionResult.SUCCESS
            assert until(lambda: FlightMode(tel.flight_mode()) is FlightMode.RETURN_TO_LAUNCH,
                         10.0)
            assert until(lambda: not tel.armed(), 150.0), tel.position()
            assert not tel.in_air()
        finally:
            sdk.destroy()
    log = m.truth()
    assert math.hypot(log["p_n_m"][-1], log["p_e_m"][-1]) < 1.0
    assert np.min(log["p_d_m"]) < -3.5
