"""Every sensor failure injected through the autopilot is answered once, announced by
STATUSTEXT, clears its SYS_STATUS health bit, and is announced again when it clears.

The test is a ground station on the face's API link (14540+i over UDP) in the
in-process loop (:class:`gcs_tools.inprocess.InProcessLoop`: plant, autopilot and
face as objects in this process, truth estimator, on the ground: no flight is
needed).  It sends and receives the same MAVLink bytes as over UDP, through memory,
and waits on simulated time: the face's clock is the loop's, which advances one
frame period per frame.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import all as M

from autopilot.gcs.commands import PlantCommand
from autopilot.gcs.telemetry import DEFAULT_RATES_HZ, VehicleView
from autopilot.sensor_failures import SensorFailures, decode
from gcs_tools.inprocess import InProcessLoop
from gcs_tools.statustext import StatusTextJoiner
from sitl.plant import Rates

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

# How long to wait after an injection, in simulated seconds (the face's clock in the
# loop is the simulated one: its telemetry and its health window count on it).
# The plant carries out the command at once and tells the autopilot in its next
# SIM_FAIL word (sent with BATTERY_STATUS, every 1/battery_hz = 0.1 s); the
# announcement goes out on that turn.  The health bits a SYS_STATUS carries are
# recomputed at most every HEALTH_WINDOW_S (0.5 s), so every report sent 0.1 + 0.5 s
# after the injection has the new state, and the 1 Hz SYS_STATUS stream sends one
# within a period after that: 1.6 s.  One more period is margin for what that leaves
# out (the stream's send budget spreading a second's boundary over a few frames) and
# outlasts the plant command's 1.5 s time-out, so a second ACK (FAILED) would be seen.
SIM_FAIL_PERIOD_S = 1.0 / Rates().battery_hz
SYS_STATUS_PERIOD_S = 1.0 / DEFAULT_RATES_HZ["api"]["SYS_STATUS"]
WAIT_S = SIM_FAIL_PERIOD_S + VehicleView.HEALTH_WINDOW_S + 2 * SYS_STATUS_PERIOD_S
assert WAIT_S > PlantCommand.timeout_s
READ_EVERY_S = 0.1          # the ground link's queue is read every 0.1 s of simulated time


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


class _Heard:
    """Everything the ground link receives: every COMMAND_ACK (an IN_PROGRESS before the
    final ACK, or a second ACK, would show), whole STATUSTEXTs, every SYS_STATUS."""

    def __init__(self, link):
        self.acks, self.texts, self.status = [], [], []
        self._joiner = StatusTextJoiner()
        link.add_listener(self)

    def __call__(self, m):
        kind = m.get_type()
        if kind == "COMMAND_ACK":
            self.acks.append(m)
        elif kind == "STATUSTEXT":
            self.texts.extend(text for _, text in self._joiner.feed(m))
        elif kind == "SYS_STATUS":
            self.status.append(m)


def _run(loop, link, seconds: float) -> None:
    """Advance the simulation by ``seconds``, reading the ground link every READ_EVERY_S."""
    t0 = loop.time_s
    for k in range(1, round(seconds / READ_EVERY_S) + 1):
        assert loop.run_to(t0 + k * READ_EVERY_S) == "time reached"
        link.recv()                      # timeout 0: the face's clock stays simulated time


def test_each_injected_failure_is_answered_once_announced_and_unhealthy(tmp_path):
    with InProcessLoop.build(estimator="truth", run_dir=tmp_path) as loop:
        # the premise of WAIT_S: the face's rates and health window count loop seconds
        assert loop.face.telemetry.clock is loop.clock and loop.face.view.clock is loop.clock
        link = loop.ground()
        heard = _Heard(link)
        for _ in range(600):                         # up to 60 s: GPS fix, estimate ready
            if any(s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
                   for s in heard.status):
                break
            _run(loop, link, READ_EVERY_S)
        else:
            raise AssertionError(f"no healthy GPS in SYS_STATUS by t={loop.time_s:.1f} s")
        sysid = loop.ap.system_id
        for unit, kind, label, word, bit in CASES:
            for typ, expect_text, healthy in ((kind, f"Sensor failure: {label} {word}", False),
                                              (M.FAILURE_TYPE_OK, f"{label} recovered", True)):
                heard.acks.clear()
                n_texts, n_status = len(heard.texts), len(heard.status)
                link.mav.command_long_send(sysid, 1, M.MAV_CMD_INJECT_FAILURE, 0, unit, typ,
                                           0, 0, 0, 0, 0)
                _run(loop, link, WAIT_S)
                got = [a.result for a in heard.acks if a.command == M.MAV_CMD_INJECT_FAILURE]
                assert got == [M.MAV_RESULT_ACCEPTED], (label, typ, got)
                texts = heard.texts[n_texts:]
                assert expect_text in texts, (label, texts)
                status = heard.status[n_status:]
                assert status, "no SYS_STATUS"
                assert bool(status[-1].onboard_control_sensors_health & bit) is healthy, label
        # simulated seconds were what the face counted (no recv() time-out moved its clock)
        assert abs(loop.clock() - loop.time_s) < 1e-6, (loop.clock(), loop.time_s)
