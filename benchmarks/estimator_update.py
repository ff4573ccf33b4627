"""Cost of the flight controller's state estimator per sensor frame.

Feeds ``autopilot.estimator.Estimator`` a synthetic hover, then a slow yaw, at the
autopilot's real rates (IMU 250 Hz, magnetometer and barometer on every fifth
frame, GPS 10 Hz) and prints microseconds per call: ``update_imu`` (mean,
median, 99th percentile, max; the mean includes the GPS fusion that runs inside
it at the delayed horizon), ``update_gps``, ``state`` and ``health``.  The
budget is a 4 ms control cycle shared with the controller; the target for
``update_imu`` is under 150 µs.

    python benchmarks/estimator_update.py [--seconds S] [--seed N]
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time

import numpy as np

from autopilot.estimator import EARTH_RADIUS_M, Estimator

DT = 0.004
G = 9.81


def frames(seconds: float, seed: int):
    """(t, accel_b, gyro_b, mag_b | None, baro | None, gps | None): 10 s at rest, then a hover
    yawing at 0.2 rad/s (the rest lets the horizontal gyro bias be told from the accel bias)."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    b_ned = (0.25, 0.0, 0.433)
    bg = rng.uniform(-0.003, 0.003, 3)
    acc_noise = rng.normal(0.0, 2e-3 / math.sqrt(DT), (n, 3))
    gyr_noise = rng.normal(0.0, 1e-4 / math.sqrt(DT), (n, 3))
    mag_noise = rng.normal(0.0, 0.005, (n, 3))
    out = []
    for k in range(n):
        t = k * DT
        rate = 0.2 if t >= 10.0 else 0.0
        yaw = rate * (t - 10.0)
        c, s = math.cos(yaw), math.sin(yaw)
        acc = (float(acc_noise[k, 0]), float(acc_noise[k, 1]), -G + float(acc_noise[k, 2]))
        gyr = (bg[0] + gyr_noise[k, 0], bg[1] + gyr_noise[k, 1], rate + bg[2] + gyr_noise[k, 2])
        mag = None
        if k % 5 == 0:     # R_ned_bᵀ B_ned for a pure yaw
            mag = (c * b_ned[0] + s * b_ned[1] + mag_noise[k, 0],
                   -s * b_ned[0] + c * b_ned[1] + mag_noise[k, 1], b_ned[2] + mag_noise[k, 2])
        baro = 488.0 + float(rng.normal(0.0, 0.12)) if k % 5 == 2 else None
        gps = None
        if k % 25 == 0:
            dn, de = rng.normal(0.0, 0.3, 2)
            gps = (t, 47.4 + dn / (EARTH_RADIUS_M * math.pi / 180.0),
                   8.5 + de / (EARTH_RADIUS_M * math.pi / 180.0 * math.cos(math.radians(47.4))),
                   488.0 + float(rng.normal(0.0, 0.5)), tuple(rng.normal(0.0, 0.05, 3)))
        out.append((t, acc, gyr, mag, baro, gps))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to feed")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    data = frames(args.seconds, args.seed)
    gc.collect()
    gc.freeze()      # the pre-built frames are scaffolding: keep them out of the GC's sweeps
    est = Estimator()
    clock = time.perf_counter_ns
    cpu = time.process_time_ns
    cpu_imu = 0
    t_imu: list[int] = []
    t_gps: list[int] = []
    t_state: list[int] = []
    t_health: list[int] = []
    warm = int(2.0 / DT)                      # skip the alignment and the first fixes
    for k, (t, acc, gyr, mag, baro, gps) in enumerate(data):
        p0 = cpu()
        c0 = clock()
        est.update_imu(t, acc, gyr, mag_b=mag, baro_alt_m=baro)
        c1 = clock()
        p1 = cpu()
        if gps is not None:
            est.update_gps(gps[0], gps[1], gps[2], gps[3], gps[4], 3, 10)
        c2 = clock()
        est.state()
        c3 = clock()
        if k % 25 == 0:
            est.health()
        c4 = clock()
        if k >= warm:
            t_imu.append(c1 - c0)
            cpu_imu += p1 - p0
            if gps is not None:
                t_gps.append(c2 - c1)
            t_state.append(c3 - c2)
            if k % 25 == 0:
                t_health.append(c4 - c3)
    if not est.health().converged:
        raise SystemExit("estimator did not converge on the benchmark data: "
                         + "; ".join(est.health().reasons))
    us = [v / 1000.0 for v in t_imu]
    us_sorted = sorted(us)
    print(f"update_imu : {statistics.fmean(us):6.1f} us mean, {statistics.median(us):6.1f} median, "
          f"{us_sorted[int(0.99 * len(us))]:6.1f} p99, {us_sorted[-1]:6.1f} max "
          f"({len(us)} frames, GPS/baro/mag fusion included)")
    # CPU time of this process only: on a busy machine the wall-clock mean and tail
    # include the time the OS gave to other processes, this does not
    print(f"update_imu : {cpu_imu / len(us) / 1000.0:6.1f} us CPU-time mean")
    print(f"update_gps : {statistics.fmean(t_gps) / 1000.0:6.1f} us mean (queues the fix)")
    print(f"state()    : {statistics.fmean(t_state) / 1000.0:6.1f} us mean")
    print(f"health()   : {statistics.fmean(t_health) / 1000.0:6.1f} us mean")
    print(f"budget     : {statistics.fmean(us) / 4000.0 * 100.0:5.1f} % of the 4 ms control cycle")


if __name__ == "__main__":
    main()
