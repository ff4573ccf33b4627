"""GPS faults of the plant: a position jump, a slow drift, a stuck value, loss of fix
(SensorSuite controls, the SIM_* parameters and MAV_CMD_INJECT_FAILURE)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from sitl.model.vehicle import Sensors
from sitl.sensors import EARTH_RADIUS_M, SensorSuite, ned_from_geodetic

DT = 0.004
ZERO = (0.0, 0.0, 0.0)
HOME = (47.0, 8.0, 100.0)


def quiet_suite(seed=0):
    s = SensorSuite(Sensors(), np.random.default_rng(seed), *HOME, DT)
    s.set_noise_scale("gps", 0.0)              # truth up to the 1e-7 deg / mm encoding
    return s


def fixes(s, t0, t1, p=ZERO):
    out = []
    for i in range(int(round((t1 - t0) / DT))):
        t = t0 + i * DT
        s.push_truth(t, p, ZERO)
        g = s.gps(t)
        if g is not None:
            out.append(g)
    return out


def north_east(g):
    return ned_from_geodetic(g.lat_deg, g.lon_deg, g.alt_m, *HOME)


def test_jump_shifts_position_not_velocity():
    s = quiet_suite()
    before = fixes(s, 0.0, 1.0)[-1]
    s.set_gps_offset(0.001, -0.0005, 3.0)
    after = fixes(s, 1.0, 2.0)
    g = after[0]
    assert g.lat_deg - before.lat_deg == pytest.approx(0.001, abs=1e-12)
    assert g.lon_deg - before.lon_deg == pytest.approx(-0.0005, abs=1e-12)
    assert g.alt_m - before.alt_m == pytest.approx(3.0, abs=1e-9)
    # 0.001 deg of latitude is 111.2 m on the 6371 km sphere
    assert north_east(g)[0] == pytest.approx(math.radians(0.001) * EARTH_RADIUS_M, rel=1e-9)
    assert (g.vn_cm_s, g.ve_cm_s, g.vd_cm_s) == (0, 0, 0)
    s.set_gps_offset(0.0, 0.0, 0.0)
    assert fixes(s, 2.0, 2.5)[0].lat_degE7 == before.lat_degE7
    with pytest.raises(ValueError, match="GPS offset"):
        s.set_gps_offset(2.0, 0.0, 0.0)


def test_drift_grows_at_its_rate_and_goes_on_from_where_it_was():
    s = quiet_suite()
    fixes(s, 0.0, 1.0)
    s.set_gps_drift(0.5, -0.25, 1.0)
    g = fixes(s, 1.0, 11.0)
    t = np.array([x.time_s for x in g])
    ne = np.array([north_east(x)[:2] for x in g])
    # linear at the set rate; the 1e-7 deg encoding is ±6 mm
    assert np.max(np.abs(ne[:, 0] - 0.5 * (t - 1.0))) < 0.012
    assert np.max(np.abs(ne[:, 1] + 0.25 * (t - 1.0))) < 0.012
    s.set_gps_drift(0.0, 1.0, 11.0)               # a new rate from the 5 m N, 2.5 m W reached
    g = fixes(s, 11.0, 13.0)[-1]
    n, e = north_east(g)[:2]
    assert n == pytest.approx(5.0, abs=0.012)
    assert e == pytest.approx(-2.5 + 1.0 * (g.time_s - 11.0), abs=0.012)
    s.set_gps_drift(0.0, 0.0, 13.0)                # removed
    assert north_east(fixes(s, 13.0, 13.5)[-1])[:2] == pytest.approx([0.0, 0.0], abs=0.012)


def test_stuck_and_no_fix_through_the_sim_parameters():
    from sitl.plant import Plant
    from sitl.simparams import SimParams
    from sitl.model import load_vehicle
    plant = Plant(load_vehicle(None), seed=0)
    prm = SimParams(plant, dict)
    for name in ("SIM_GPS_JUMP_N", "SIM_GPS_DRIFT_N", "SIM_GPS_STUCK", "SIM_GPS_NOFIX"):
        assert prm.get(name) == 0.0
    assert prm.set("SIM_GPS_STUCK", 1.0) == (True, "")
    assert plant.sensors.failure("gps") == "stuck"
    assert prm.set("SIM_GPS_NOFIX", 1.0)[0] and plant.sensors.failure("gps") == "off"
    assert prm.set("SIM_GPS_NOFIX", 0.0)[0] and plant.sensors.failure("gps") == "stuck"
    assert prm.set("SIM_GPS_STUCK", 0.0)[0] and plant.sensors.failure("gps") is None
    ok, why = prm.set("SIM_GPS_JUMP_N", 2.0)
    assert not ok and "SIM_GPS_JUMP_N" in why
    assert prm.set("SIM_GPS_JUMP_N", 0.001)[0]
    assert plant.sensors.gps_offset == (0.001, 0.0, 0.0)


def test_inject_failure_wrong_is_a_jump_not_zeros():
    from sitl.plant import Plant
    from sitl.server import GPS_WRONG_JUMP_DEG, PlantServer, ServerConfig
    from sitl.model import load_vehicle
    srv = PlantServer(Plant(load_vehicle(None), seed=0), ServerConfig(port=0))
    try:
        gps = mavlink.FAILURE_UNIT_SENSOR_GPS
        assert srv._inject_failure(gps, mavlink.FAILURE_TYPE_WRONG, 0) == \
            mavlink.MAV_RESULT_ACCEPTED
        s = srv.plant.sensors
        assert s.failure("gps") is None and s.gps_offset == (GPS_WRONG_JUMP_DEG, 0.0, 0.0)
        assert srv.params.get("SIM_GPS_JUMP_N") == GPS_WRONG_JUMP_DEG
        srv._inject_failure(gps, mavlink.FAILURE_TYPE_OK, 0)
        assert s.gps_offset == (0.0, 0.0, 0.0)
        srv.params.set("SIM_GPS_JUMP_E", 0.0002)          # a jump set beforehand is used
        srv._inject_failure(gps, mavlink.FAILURE_TYPE_WRONG, 0)
        assert s.gps_offset == (0.0, 0.0002, 0.0)
        srv._inject_failure(gps, mavlink.FAILURE_TYPE_STUCK, 0)
        assert s.failure("gps") == "stuck"
    finally:
        srv.link.close()
