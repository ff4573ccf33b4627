"""MAVSDK (the native ``mavsdk`` binding, libcmavsdk in the wheel) against ``quadsitl up
--lockstep``: discovery, health and armability, arm, takeoff to 5 m, telemetry, land.

Runs with ``--estimator truth``: arming needs a ready estimate, and the truth
source is ready as soon as the plant's first frame arrives.
"""

from __future__ import annotations

import time

import pytest

from .sim import Sim

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionResult  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

INSTANCE = 5


def until(fn, timeout: float, period: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(period)
    return None


@pytest.mark.slow
def test_mavsdk_discovers_arms_takes_off_reads_telemetry_and_lands(tmp_path):
    with Sim(tmp_path, INSTANCE) as sim:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{sim.api_port}") == \
                ConnectionResult.SUCCESS
            system = sdk.first_autopilot(15.0)
            assert system is not None, sim.logs()
            tel, act, param = Telemetry(system), Action(system), Param(system)
            health = until(lambda: tel.health_all_ok() and tel.health().is_armable, 20.0)
            assert health, tel.health()
            h = tel.health()
            assert all((h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                        h.is_magnetometer_calibration_ok, h.is_local_position_ok,
                        h.is_global_position_ok, h.is_home_position_ok, h.is_armable))
            assert FlightMode(tel.flight_mode()) is FlightMode.HOLD
            # MAVSDK reads and writes the PX4 names (byte-wise encoding for PX4)
            assert act.set_takeoff_altitude(5.0) == ActionResult.SUCCESS
            assert act.get_takeoff_altitude() == pytest.approx(5.0)
            assert param.get_param_int("NAV_DLL_ACT") in range(6)
            pos0 = tel.position()
            assert abs(pos0.latitude_deg) > 1 and abs(pos0.relative_altitude_m) < 0.5
            bat = tel.battery()
            assert bat.voltage_v == pytest.approx(12.6, abs=0.5) and bat.remaining_percent > 50

            assert act.arm() == ActionResult.SUCCESS
            assert until(tel.armed, 5.0)
            assert act.takeoff() == ActionResult.SUCCESS
            modes = set()
            up = until(lambda: modes.add(FlightMode(tel.flight_mode())) or
                       tel.position().relative_altitude_m > 4.7, 60.0, 0.1)
            assert up, (tel.position(), modes)
            # MAVSDK takes the mode from the 1 Hz heartbeat: a climb faster than real time
            # may show TAKEOFF, or only HOLD before and after it
            assert modes <= {FlightMode.HOLD, FlightMode.TAKEOFF}, modes
            assert until(lambda: FlightMode(tel.flight_mode()) is FlightMode.HOLD, 20.0)
            assert tel.in_air()
            att = tel.attitude_euler()
            assert abs(att.roll_deg) < 10 and abs(att.pitch_deg) < 10
            assert tel.position().relative_altitude_m == pytest.approx(5.0, abs=0.4)

            assert act.land() == ActionResult.SUCCESS
            assert until(lambda: FlightMode(tel.flight_mode()) is FlightMode.LAND, 10.0)
            assert until(lambda: not tel.armed(), 90.0), tel.position()
            assert tel.position().relative_altitude_m < 0.5 and not tel.in_air()
        finally:
            sdk.destroy()
