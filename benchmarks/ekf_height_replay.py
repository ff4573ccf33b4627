"""EKF height and horizontal error along a scripted flight through the plant's sensor models.

Open loop and in-process (no processes, no UDP): ``tests/autopilot/ekf_replay.py``
flies the 6-min ``CLIMB_FLIGHT`` (1 min on the ground, takeoff to 5 m, 8 m, a box at
2 m/s, 3 m, 5 m for 2 min, landing) through ``sitl.sensors.SensorSuite`` with the
vehicle file's figures into ``autopilot.estimator.Estimator``.  Prints per seed the
vertical error in the air (RMS, max), the horizontal error of the global position (the
home's GPS error included), the height on the ground before takeoff and at the end,
and the time to ``health().converged``.  About 20-40 s of CPU per seed.

    python benchmarks/ekf_height_replay.py [--seeds 0 1 2 3 4]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "autopilot")]

from autopilot.estimator import EARTH_RADIUS_M  # noqa: E402
from ekf_replay import HOME, airborne, replay  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    a = ap.parse_args(argv)
    k_deg = math.pi / 180.0 * EARTH_RADIUS_M
    print("seed  z_rms  z_max  h_rms  h_max  alt@59s  alt@end  converged_s  cpu_s")
    for seed in a.seeds:
        c0 = time.process_time()
        r = replay(seed)
        home = r.est.state().home
        # the estimate's global position is home + p_ned: compare it with the truth's
        off = np.array([(home[0] - HOME[0]) * k_deg,
                        (home[1] - HOME[1]) * k_deg * math.cos(math.radians(HOME[0]))])
        air = airborne(r)
        ez = r.p_est[air, 2] - r.p_true[air, 2]
        eh = np.linalg.norm(r.p_est[air, :2] + off - r.p_true[air, :2], axis=1)
        k59 = np.searchsorted(r.t, 59.0)
        print(f"{seed:4d}  {np.sqrt(np.mean(ez ** 2)):.3f}  {np.max(np.abs(ez)):.3f}  "
              f"{np.sqrt(np.mean(eh ** 2)):.3f}  {np.max(eh):.3f}  {-r.p_est[k59, 2]:+.3f}   "
              f"{-r.p_est[-1, 2]:+.3f}   {r.t_converged:.2f}         "
              f"{time.process_time() - c0:.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
