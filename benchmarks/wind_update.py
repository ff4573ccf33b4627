"""Cost of one :meth:`sitl.wind.WindModel.update` call, as the plant makes it.

Prints µs per call (best of five repetitions, Python call overhead included)
for steady wind only, with gusts, and with Dryden turbulence at hover (the
airspeed sits on its 0.5 m/s floor, so the filter gains are cached) and in
forward flight (the airspeed changes every step, so the exact gains are
recomputed every step).  The velocity is passed as a slice of a numpy state
vector, as ``sitl.plant`` does, and, for comparison, as a tuple of floats.

    python benchmarks/wind_update.py [--steps N] [--dt S]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sitl.wind import Gust, WindModel


def measure(model: WindModel, steps: int, moving: bool, as_numpy: bool) -> float:
    x = np.zeros(20)                       # stand-in for the plant state vector
    x[3:6] = (0.0, 0.0, 0.0)
    dt = model.dt
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        if as_numpy:
            v = x[3:6]
            for k in range(steps):
                if moving:
                    x[3] = 5.0 + 1e-6 * k
                model.update(k * dt, 10.0, v)
        else:
            for k in range(steps):
                model.update(k * dt, 10.0, (5.0 + 1e-6 * k if moving else 0.0, 0.0, 0.0))
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def loop_overhead(steps: int, moving: bool, as_numpy: bool) -> float:
    """The same loop with a no-op in place of update, to subtract."""
    x = np.zeros(20)

    def nop(t, h, v):
        return v

    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        if as_numpy:
            v = x[3:6]
            for k in range(steps):
                if moving:
                    x[3] = 5.0 + 1e-6 * k
                nop(k * 1e-3, 10.0, v)
        else:
            for k in range(steps):
                nop(k * 1e-3, 10.0, (5.0 + 1e-6 * k if moving else 0.0, 0.0, 0.0))
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--dt", type=float, default=1e-3)
    args = ap.parse_args()

    def model(turbulence: bool, gusts: int) -> WindModel:
        m = WindModel(np.random.default_rng(1), args.dt)
        m.set_steady(5.0, 45.0)
        if turbulence:
            m.set_turbulence(10.0)
        for j in range(gusts):
            m.add_gust(Gust.from_ned(3.5 if j == 0 else 0.0, 3.0 if j else 0.0, 0.0,
                                     rise_s=1e6, hold_s=0.0, start_s=0.0))   # always ramping
        return m

    cases = [
        ("steady only", False, 0, False),
        ("steady + 2 gusts", False, 2, False),
        ("Dryden, hover", True, 0, False),
        ("Dryden, flight", True, 0, True),
        ("Dryden + 2 gusts, flight", True, 2, True),
    ]
    print(f"WindModel.update, dt = {args.dt:g} s, {args.steps} calls, best of 5 "
          f"(call overhead included; loop overhead subtracted)")
    for as_numpy in (True, False):
        kind = "v_ned = numpy slice" if as_numpy else "v_ned = tuple"
        print(f"  {kind}:")
        for name, turb, gusts, moving in cases:
            cost = measure(model(turb, gusts), args.steps, moving, as_numpy)
            base = loop_overhead(args.steps, moving, as_numpy)
            print(f"    {name:>26}: {(cost - base) * 1e6:6.2f} us per update")


if __name__ == "__main__":
    main()
