"""The ground-station face's clock: wall time, injectable.

Everything the MAVLink face schedules on its own (heartbeat, telemetry rates,
protocol time-outs and retries, link-loss detection) runs on the **wall
clock**, not the plant's simulated clock: the peers at the other end of the
link (QGroundControl, MAVSDK, MAVProxy) time their own heartbeats, retries and
link-loss alarms on the wall clock, and the simulated clock may run 20 times
faster (lockstep) or slower than it.  A heartbeat on the simulated clock would
be 20 Hz at 20x, and a 1 Hz GCS heartbeat would look like a 20 s gap to a
datalink-loss check in simulated seconds.  Timestamps carried *inside*
messages (``time_boot_ms``, ``time_usec``) are the plant's simulated time, so
telemetry lines up with the truth log.

The flight-control path never reads this clock; it is used at the wire only.
Tests pass a :class:`ManualClock` and advance it by hand.  In the in-process loop
(``gcs_tools.inprocess``) every peer is a script in the same process on the same
clock, so the face is given the loop's clock instead: one frame period per frame,
simulated seconds, and the rates and time-outs count those.
"""

from __future__ import annotations

import time


class WallClock:
    """Seconds of a monotonic wall clock."""

    def __call__(self) -> float:
        return time.monotonic()


class ManualClock:
    """A clock that moves only when told to (unit tests of the services)."""

    def __init__(self, t0_s: float = 1000.0):
        self.t_s = float(t0_s)

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> float:
        self.t_s += dt_s
        return self.t_s
