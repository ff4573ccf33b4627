"""A user's MAVSDK mission app (the native ``mavsdk`` 4.x binding), tested against quadsitl.

``survey`` is the code under test: it connects to the API URL it is given, waits
until the vehicle is armable, uploads a mission, flies it and returns to launch.
The test checks the outcome on the plant's truth log.
"""

import math
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionResult  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan, MissionResult  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

WAYPOINTS_NED_M = [(8.0, 0.0, 4.0), (8.0, 8.0, 4.0)]     # north, east, height above home
METRES_PER_DEG_LAT = 111_319.49


def _until(condition, timeout_s: float, period_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(period_s)
    return False


def survey(url: str) -> None:
    """Fly WAYPOINTS_NED_M from where the vehicle stands, then return to launch."""
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(url) == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(30.0)
        assert system is not None, "no autopilot"
        telemetry, action, mission = Telemetry(system), Action(system), Mission(system)
        assert _until(lambda: telemetry.health().is_armable, 120.0), "never armable"
        home = telemetry.home()
        items = []
        for n, e, alt in WAYPOINTS_NED_M:
            lat = home.latitude_deg + n / METRES_PER_DEG_LAT
            lon = home.longitude_deg + e / (METRES_PER_DEG_LAT
                                            * math.cos(math.radians(home.latitude_deg)))
            items.append(MissionItem(lat, lon, alt, 2.0, True, math.nan, math.nan,
                                     MissionItem.CameraAction.NONE, math.nan, math.nan, 1.0,
                                     math.nan, math.nan, MissionItem.VehicleAction.NONE))
        assert mission.upload_mission(MissionPlan(items)) == MissionResult.SUCCESS
        assert action.arm() == ActionResult.SUCCESS
        assert mission.start_mission() == MissionResult.SUCCESS
        assert _until(mission.is_mission_finished, 300.0), mission.mission_progress()
        assert action.return_to_launch() == ActionResult.SUCCESS
    finally:
        sdk.destroy()


def test_survey_passes_every_waypoint_and_comes_home(quadsitl_vehicle):
    v = quadsitl_vehicle(seed=2)
    survey(v.api_url)
    v.wait_until(lambda s: s.landed and not s.armed, sim_s=120, what="landed back home")
    v.stop()                                    # the truth log is complete once stopped
    truth = v.truth()
    n, e, h = truth["p_n_m"], truth["p_e_m"], -truth["p_d_m"]
    for wn, we, walt in WAYPOINTS_NED_M:
        closest = min(math.hypot(a - wn, b - we) for a, b in zip(n, e))
        # NAV_ACC_RAD (2 m by default) is where a waypoint counts as reached; the
        # vehicle must have come at least that close in truth, not only in its estimate
        assert closest < 2.0, (wn, we, closest)
    # home is where it started: within 1.5 m, the EKF's horizontal error with the
    # default GPS (0.3 m noise, 0.5 m wander: 0.58 m at 1σ) taken 2.5 times
    assert math.hypot(n[-1] - n[0], e[-1] - e[0]) < 1.5
    # resting on its gear as at the start: the contact springs settle to the same
    # deflection, within 1 cm (the gear deflects about 1 mm under the weight)
    assert abs(h[-1] - h[0]) < 0.01
