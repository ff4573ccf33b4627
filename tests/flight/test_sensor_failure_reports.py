"""Every sensor failure injected through the autopilot is answered once, announced by
STATUSTEXT, clears its SYS_STATUS health bit, and is announced again when it clears.

Plant and autopilot as processes (lockstep, truth estimator, on the ground: no flight
is needed); the test is the ground station on the autopilot's API port.
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import all as M

from autopilot.sensor_failures import SensorFailures, decode
from flight_procs import MavlinkFlight, gcs_available

CASES = [  # (failure unit, failure type, label, kind, SYS_STATUS bit)
    (M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_STUCK, "Barometer", "stuck",
     M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
    (M.FAILURE_UNIT_SENSOR_MAG, M.FAILURE_TYPE_OFF, "Magnetometer", "off",
     M.MAV_SYS_STATUS_SENSOR_3D_MAG),
    (M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_GARBAGE, "Gyroscope", "garbage",
     M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
    (M.FAILURE_UNIT_SENSOR_ACCEL, M.FAILURE_TYPE_WRONG, "Accelerometer", "wrong",
     M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
    (M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_WRONG, "GPS", "wrong",
     M.MAV_SYS_STATUS_SENSOR_GPS),
]


def test_failure_word_decodes_and_announces_changes_once():
    f = SensorFailures()
    assert f.update(0) == []
    word = (2 << 12) | (4 << 16)                     # baro stuck, gps wrong
    assert decode(word)["baro"] == 2 and decode(word)["gps"] == 4
    assert f.update(word) == [(2, "Sensor failure: Barometer stuck"),
                              (2, "Sensor failure: GPS wrong")]
    assert f.update(word) == []                      # unchanged: nothing more
    assert f.failed("baro") and not f.failed("mag")
    assert f.update(4 << 16) == [(6, "Barometer recovered")]


def _capture(m):
    """Every COMMAND_ACK the link receives (the flight's pump keeps only the last of a
    kind per batch, which could hide an IN_PROGRESS before the final ACK)."""
    acks = []
    recv = m.link.recv_match

    def recv_match(*args, **kw):
        msg = recv(*args, **kw)
        if msg is not None and msg.get_type() == "COMMAND_ACK":
            acks.append(msg)
        return msg

    m.link.recv_match = recv_match
    return acks


def _run(m, until_wall):
    status = []
    while time.monotonic() < until_wall:
        m.pump(0.02)
        msg = m.last.pop("SYS_STATUS", None)
        if msg is not None:
            status.append(msg)
    return status


@pytest.mark.skipif(not gcs_available(), reason="needs autopilot.gcs")
def test_each_injected_failure_is_answered_once_announced_and_unhealthy(tmp_path):
    with MavlinkFlight(tmp_path, 37) as m:
        m.wait("SYS_STATUS", 60, lambda s: s.onboard_control_sensors_health
               & M.MAV_SYS_STATUS_SENSOR_GPS)
        sysid = 1 + m.instance
        acks = _capture(m)
        for unit, kind, label, word, bit in CASES:
            for typ, expect_text, healthy in ((kind, f"Sensor failure: {label} {word}", False),
                                              (M.FAILURE_TYPE_OK, f"{label} recovered", True)):
                acks.clear()
                n_texts = len(m.texts)
                m.link.mav.command_long_send(sysid, 1, M.MAV_CMD_INJECT_FAILURE, 0, unit, typ,
                                             0, 0, 0, 0, 0)
                # SYS_STATUS is 1 Hz (wall); its health window 0.5 s: 3 s covers two reports
                status = _run(m, time.monotonic() + 3.0)
                got = [a.result for a in acks if a.command == M.MAV_CMD_INJECT_FAILURE]
                assert got == [M.MAV_RESULT_ACCEPTED], (label, typ, got)
                assert expect_text in m.texts[n_texts:], (label, m.texts[n_texts:])
                assert status, "no SYS_STATUS"
                assert bool(status[-1].onboard_control_sensors_health & bit) is healthy, label
