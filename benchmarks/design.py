"""Cost of the controller design: trims, linearizations and LQRs of the whole gain schedule.

Prints the wall time of a full design (12 working points x 3 modes), its
parts, and the time to load the cached result.

    python benchmarks/design.py [--repeat N]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from autopilot.design import (MODES, DesignWeights, bryson, design_env, design_schedule,
                              linearize, lqr_gain, mode_system)
from sitl.model import Model


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    t0 = time.perf_counter()
    design_schedule(cache=False)                 # first call: numba dispatch, imports
    print(f"first design in this process : {time.perf_counter() - t0:8.3f} s")
    full = best_of(lambda: design_schedule(cache=False), args.repeat)
    print(f"full design (12 points x 3)  : {full:8.3f} s  (best of {args.repeat})")

    model = Model()
    env = design_env()
    trim = model.trim_flight(2.0, 1.0)
    t_trim = best_of(lambda: model.trim_flight(2.0, 1.0), args.repeat)
    t_lin = best_of(lambda: linearize(model, trim, env), args.repeat)
    print(f"  one trim (V=2, Vz=+1)      : {t_trim * 1e3:8.2f} ms")
    print(f"  one linearization (40 f)   : {t_lin * 1e3:8.2f} ms")
    lin = linearize(model, trim, env)
    w = DesignWeights()

    def lqrs():
        for mode in MODES:
            lqr_gain(*mode_system(lin.A, lin.B, mode), *bryson(w, mode))
    print(f"  three LQRs                 : {best_of(lqrs, args.repeat) * 1e3:8.2f} ms")

    with tempfile.TemporaryDirectory() as tmp:
        design_schedule(cache=True, cache_directory=tmp)
        load = best_of(lambda: design_schedule(cache=True, cache_directory=tmp), args.repeat)
        print(f"load from the cache          : {load * 1e3:8.2f} ms (incl. the vehicle file "
              f"and the cache key)")


if __name__ == "__main__":
    main()
