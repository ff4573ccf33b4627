"""Sensor failures injected in the plant, as the autopilot reports them.

The plant tells the autopilot, 10 Hz on the HIL link, which failure each
sensor has (NAMED_VALUE_INT "SIM_FAIL": 4 bits per sensor, a MAVLink
FAILURE_TYPE each), as a failure injected into PX4's simulated sensors is
known to its own health checks.  :class:`SensorFailures` turns the word into
per-sensor states and the announcements of their changes; the telemetry clears
a failed sensor's SYS_STATUS health bit.  A sensor counts as recovered only
when the plant reports it well again.
"""

from __future__ import annotations

SENSORS = ("accel", "gyro", "mag", "baro", "gps")
LABEL = {"accel": "Accelerometer", "gyro": "Gyroscope", "mag": "Magnetometer",
         "baro": "Barometer", "gps": "GPS"}
# MAVLink FAILURE_TYPE → what the announcement says
KIND = {1: "off", 2: "stuck", 3: "garbage", 4: "wrong", 5: "slow", 6: "delayed",
        7: "intermittent"}


def decode(word: int) -> dict[str, int]:
    """SIM_FAIL word → {sensor: FAILURE_TYPE} (0 = well)."""
    word = int(word) & 0xFFFFFFFF
    return {name: (word >> (4 * i)) & 0xF for i, name in enumerate(SENSORS)}


class SensorFailures:
    """The sensors' failure states; ``update(word)`` returns (severity, text) to announce."""

    def __init__(self):
        self.state = {name: 0 for name in SENSORS}

    def failed(self, sensor: str) -> bool:
        return self.state[sensor] != 0

    def update(self, word: int) -> list[tuple[int, str]]:
        out = []
        for name, code in decode(word).items():
            old = self.state[name]
            if code == old:
                continue
            self.state[name] = code
            if code:
                out.append((2, f"Sensor failure: {LABEL[name]} {KIND.get(code, code)}"))
            else:
                out.append((6, f"{LABEL[name]} recovered"))
        return out
