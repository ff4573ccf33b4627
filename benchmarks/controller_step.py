"""Cost of the LQR's per-frame work: the gain schedule's lookup, one command, one log row.

``Schedule.gains`` runs every frame the working point moves (a mission's speed
changes; at a fixed point the controller keeps the last gains), and
``LqrController.command`` and ``ControlLog.append`` (``RUN_DIR/control.npy``) every
frame.  The setpoint and state are those of a
vehicle holding 5 m above its start in the in-process loop, on the truth
estimator, after 3 s.  Each figure is the best of 5 repeats of 20 000 calls, in
µs per call (the best, because what slows a repeat is the machine, not the
code); the load average is printed beside them.

    python benchmarks/controller_step.py
"""

from __future__ import annotations

import os
import tempfile
import timeit
from pathlib import Path

from autopilot.control_log import ControlLog
from autopilot.schedule import design_schedule
from gcs_tools.inprocess import InProcessLoop
from sitl.plant import InitialState

N, REPEAT = 20_000, 5


def best_us(fn) -> float:
    return min(timeit.repeat(fn, number=N, repeat=REPEAT)) / N * 1e6


def main() -> None:
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    schedule = design_schedule()
    with InProcessLoop.build(estimator="truth", schedule=schedule,
                             initial_state=InitialState(p_ned=(0.0, 0.0, -5.0),
                                                        airborne=True)) as loop:
        loop.run_to(3.0)
        ap = loop.ap
        sp, x, c = ap.flight.setpoint, ap.state.sim_vector(), ap.controller
        print(f"mode {sp.mode}, working point ({sp.speed_m_s:g}, {sp.climb_m_s:g}) m/s")
        between = best_us(lambda: schedule.gains("track", 3.3, 0.4))
        on_grid = best_us(lambda: schedule.gains("hold", 0.0, 0.0))
        print(f"Schedule.gains between grid points  {between:6.1f} us")
        print(f"Schedule.gains on a grid point      {on_grid:6.1f} us")
        print(f"LqrController.command               "
              f"{best_us(lambda: c.command(sp, x, ap.v_bus, 0.004)):6.1f} us")
        with tempfile.TemporaryDirectory() as tmp:
            log = ControlLog(Path(tmp) / "control.npy")
            st, u = ap.state, ap.u
            row = best_us(lambda: log.append(3.0, st, sp, u, ap.v_bus, False, True))
            log.close()
        print(f"ControlLog.append                   {row:6.1f} us")
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())


if __name__ == "__main__":
    main()
