"""Cost of one 250 Hz sensor frame: SensorSuite.imu(), push_truth(), gps(), rotor_speed().

Prints µs per call (mean, 99th percentile, max: the max includes the
refill of a block of pre-drawn normals) with numpy-array truth, as the
plant passes it, and the share of the 4 ms frame budget.

    python benchmarks/sensors_frame.py [--frames N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sitl.model import load_vehicle
from sitl.sensors import SensorSuite


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50000)
    ap.add_argument("--dt", type=float, default=0.004)
    args = ap.parse_args()
    cfg = load_vehicle().sensors
    suite = SensorSuite(cfg, np.random.default_rng(0), 47.397, 8.546, 488.0, args.dt)
    f_b = np.array([0.1, -0.05, -9.81])
    w_b = np.array([0.01, 0.02, -0.03])
    q = np.array([0.99, 0.01, -0.02, 0.1])
    q /= np.linalg.norm(q)
    p = np.array([1.0, 2.0, -10.0])
    v = np.array([0.5, -0.2, 0.1])
    omega = np.full(4, 361.0)
    n = args.frames
    clock = time.perf_counter
    t_imu = np.empty(n)
    t_push = np.empty(n)
    t_gps = np.empty(n)
    t_rotor = np.empty(n)
    produced = []
    for i in range(n):
        t = i * args.dt
        t0 = clock()
        suite.imu(t, f_b, w_b, q, p)
        t1 = clock()
        suite.push_truth(t, p, v)
        t2 = clock()
        g = suite.gps(t)
        t3 = clock()
        suite.rotor_speed(omega)
        t4 = clock()
        t_imu[i], t_push[i], t_gps[i], t_rotor[i] = t1 - t0, t2 - t1, t3 - t2, t4 - t3
        if g is not None:
            produced.append(i)
    rows = [("imu()", t_imu), ("push_truth()", t_push), ("gps() every frame", t_gps),
            ("gps() with a fix", t_gps[produced]), ("rotor_speed()", t_rotor),
            ("frame total", t_imu + t_push + t_gps + t_rotor)]
    for name, x in rows:
        print(f"{name:>18}: {x.mean() * 1e6:7.2f} us mean, "
              f"{np.percentile(x, 99) * 1e6:7.2f} us p99, {x.max() * 1e6:7.1f} us max")
    total = (t_imu + t_push + t_gps + t_rotor).mean()
    print(f"{'':>18}  {100 * total / args.dt:.2f} % of the {args.dt * 1e3:g} ms frame "
          f"({len(produced)} GPS fixes in {n} frames)")


if __name__ == "__main__":
    main()
