"""What the MAVLink face adds to the autopilot's 250 Hz loop, in µs per frame.

One real :class:`autopilot.app.Autopilot` (truth estimator) with its
:class:`autopilot.gcs.GcsFace` attached on ephemeral ports is fed synthetic
plant frames (RAW_RPM × 4, ESC_TELEMETRY_1_TO_4, ODOMETRY, HIL_GPS at 10 Hz,
HIL_STATE_QUATERNION at 50 Hz, BATTERY_STATUS at 10 Hz, HEARTBEAT at 1 Hz,
HIL_SENSOR), paced to real time, as ``Autopilot.run`` would handle them:
decode, handler, ``on_idle``.  Printed per frame:

- the HIL tap (address check, the few cached values) on top of ``Autopilot.handle``;
- ``on_idle`` (scheduling, telemetry of both links at their default rates,
  STATUSTEXT, protocol time-outs), mean and 99th percentile;
- the same loop without the face, for scale.

    python benchmarks/gcs_overhead.py [--seconds S] [--speed F]

``--speed F`` feeds frames F times faster than real time (lockstep runs are
typically 4-6x): telemetry is paced on the wall clock, so its share per frame
shrinks by F.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from autopilot.app import Autopilot, AutopilotConfig
from autopilot.gcs import GcsConfig, GcsFace
from autopilot.schedule import design_schedule

M = mavlink


def plant_frames(n: int):
    """Datagrams as the plant sends them, from system 1 component 25."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
    nan21 = [math.nan] + [0.0] * 20
    out = []
    for k in range(n):
        t_us = 4000 * (k + 1)
        msgs = [mav.raw_rpm_encode(j, 3448.0) for j in range(4)]
        msgs.append(mav.esc_telemetry_1_to_4_encode([0] * 4, [446] * 4, [180] * 4, [0] * 4,
                                                     [3448] * 4, [k & 0xFFFF] * 4))
        msgs.append(mav.odometry_encode(t_us, 1, 12, 0.0, 0.0, -0.1, [1.0, 0, 0, 0], 0, 0, 0,
                                        0, 0, 0, nan21, nan21, 0, 1, 100))
        if k % 25 == 0:
            msgs.append(mav.hil_gps_encode(t_us, 3, 502885000, 186773000, 100, 80, 120, 0, 0,
                                           0, 0, 65535, 12))
        if k % 5 == 0:
            msgs.append(mav.hil_state_quaternion_encode(t_us, [1.0, 0, 0, 0], 0, 0, 0,
                                                        502885000, 186773000, 100, 0, 0, 0,
                                                        0, 0, 0, 0, -1000))
        if k % 25 == 0:
            msgs.append(mav.battery_status_encode(0, 0, 1, 32767, [12600] + [65535] * 9, 1000,
                                                  10, -1, 99))
        if k % 250 == 0:
            msgs.append(mav.heartbeat_encode(0, 8, 0, 0, 4))
        msgs.append(mav.hil_sensor_encode(t_us, 0, 0, -9.81, 0, 0, 0, 0.2, 0, 0.4, 1013.0, 0,
                                          0.1, 20.0, 0x1FFF))
        out.append(b"".join(m.pack(mav) for m in msgs))
    return out


def run(seconds: float, speed: float, with_face: bool):
    ap = Autopilot(AutopilotConfig(estimator="truth"), design_schedule())
    face = None
    if with_face:
        face = GcsFace(ap, GcsConfig(instance=0, gcs_local_port=0, api_local_port=0,
                                     gcs_remote_port=9, api_remote_port=9,
                                     persist_params=False))
    handler = ap.hil_datagram               # Autopilot.run's: the listeners around handle
    frames = plant_frames(int(seconds * 250))
    t_handle, t_idle, t_inner = [], [], []
    if face is not None:                    # time the autopilot's own handler inside the tap
        bare = ap.handle

        def timed(msgs, addr):
            a = time.perf_counter()
            bare(msgs, addr)
            t_inner.append(time.perf_counter() - a)
        ap.handle = timed                   # hil_datagram calls self.handle
    period = 0.004 / speed
    t0 = time.perf_counter()
    for k, data in enumerate(frames):
        target = t0 + k * period
        while time.perf_counter() < target:
            pass
        msgs = ap.hil.parse(data)
        a = time.perf_counter()
        handler(msgs, ap.plant_addr)
        b = time.perf_counter()
        if face is not None:
            face.on_idle()
        c = time.perf_counter()
        t_handle.append(b - a)
        t_idle.append(c - b)
    sent = face.telemetry.sent if face else 0
    if face is not None:
        face.close()
    ap.hil.close()
    return np.array(t_handle) * 1e6, np.array(t_idle) * 1e6, np.array(t_inner) * 1e6, sent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--speed", type=float, default=1.0)
    args = p.parse_args()
    h0, _, _, _ = run(args.seconds, args.speed, with_face=False)
    h1, idle, inner, sent = run(args.seconds, args.speed, with_face=True)
    skip = 250                                          # the first second: start-up
    tap_each = (h1 - inner)[skip:]
    h0, h1, idle = h0[skip:], h1[skip:], idle[skip:]
    tap = float(np.mean(tap_each))
    print(f"{len(h1)} frames at {args.speed:g}x real time, {sent} telemetry messages sent")
    print(f"Autopilot.handle without the face: mean {np.mean(h0):7.1f} µs/frame")
    print(f"Autopilot.handle with the HIL tap: mean {np.mean(h1):7.1f} µs/frame; the tap "
          f"itself {tap:5.1f} µs (p99 {np.percentile(tap_each, 99):5.1f})")
    print(f"GcsFace.on_idle:                   mean {np.mean(idle):7.1f} µs/frame, "
          f"median {statistics.median(idle):5.1f}, p99 {np.percentile(idle, 99):7.1f}, "
          f"max {np.max(idle):7.1f}")
    total = tap + float(np.mean(idle))
    print(f"face overhead per frame ≈ {total:.1f} µs = {total / 4000 * 100:.2f} % of the 4 ms "
          f"control period")


if __name__ == "__main__":
    main()
