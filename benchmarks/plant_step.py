"""Cost of one 1 kHz physics step of the full extended model (sensors off).

Prints µs per step and the real-time factor, for hover and for 5 m/s forward
flight (where every rotor's thrust solve and flapping terms are busy).

    python benchmarks/plant_step.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sitl.model import Model, default_env
from sitl.model import dynamics as dyn


def measure(model: Model, trim, steps: int, dt: float) -> float:
    env = default_env(ground_z=np.inf)
    x = trim.state.copy()
    u = trim.voltage_V.copy()
    dyn.run_open_loop(x, u, model.c, env, model.warm, model.aux, dt, 10)   # compile / warm
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        dyn.run_open_loop(x, u, model.c, env, model.warm, model.aux, dt, steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--dt", type=float, default=1e-3)
    args = ap.parse_args()
    model = Model()
    for name, trim in [("hover", model.trim_hover()), ("5 m/s forward", model.trim_flight(5.0))]:
        per_step = measure(model, trim, args.steps, args.dt)
        print(f"{name:>14}: {per_step * 1e6:7.2f} us per step "
              f"(RK4, 4 rotors x 4 stages), real-time factor {args.dt / per_step:6.1f}x")
    # One step through the Python wrapper, as the plant process calls it.
    env = default_env(ground_z=np.inf)
    trim = model.trim_hover()
    x = trim.state.copy()
    u = trim.voltage_V.copy()
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        x = dyn.step(x, u, model.c, env, model.warm, model.aux, args.dt)
    per_call = (time.perf_counter() - t0) / n
    print(f"{'python call':>14}: {per_call * 1e6:7.2f} us per step including the call overhead")


if __name__ == "__main__":
    main()
