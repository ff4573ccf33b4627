"""Simulated seconds per wall second of the in-process closed loop, in hover and on a mission.

One process, one thread: :class:`gcs_tools.inprocess.InProcessLoop` steps the
plant, the autopilot (with its ground-station face) and the HIL frames' MAVLink
bytes through memory.  Each figure is measured over a stretch of flight after
the start-up (design cache, take-off), as

- simulated s / wall s: what a user sees on this machine now;
- simulated s / CPU s of this process: the rate per core, which the load of
  other processes on the machine does not change (a single-threaded loop
  uses one core at most), the figure to set against the goals (>= 40x with the
  truth estimator, >= 20x with the EKF).

Flights: hover (truth: airborne at 5 m from the first frame; EKF: take off to
5 m on the ground-converged estimate, then hover), a mission (a 4-waypoint
square of 10 m at 5 m/s cruise, uploaded through the in-memory ground link and
flown in Mission mode) and ground (on the gear, disarmed, from 2 s on).  The load average of the machine is printed before and
after.  ``--profile [truth|ekf]`` adds a cProfile of a hover (truth by default): per-frame time by
package (plant, autopilot, its face, MAVLink codec, the loop) and the top
functions.

    python benchmarks/inprocess.py [--seconds 20] [--estimator truth|ekf|all] [--profile [truth|ekf]]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.mission_transfer import Status, Upload, WireItem, run_transfer
from gcs_tools.vehicle import Target, run_command, set_mode_command
from sitl.plant import DEFAULT_HOME, InitialState


def _item(n_m: float, e_m: float, up_m: float) -> WireItem:
    return WireItem.at_offset(DEFAULT_HOME, n_m, e_m, up_m)


SQUARE = [_item(10, 0, 5), _item(10, 10, 5), _item(0, 10, 5), _item(0, 0, 5)]


def _loop(estimator: str, schedule) -> InProcessLoop:
    if estimator == "truth":
        return InProcessLoop.build(estimator="truth", schedule=schedule,
                                   initial_state=InitialState(p_ned=(0.0, 0.0, -5.0),
                                                              airborne=True))
    return InProcessLoop.build(estimator="ekf", takeoff_alt_m=5.0, schedule=schedule)


def _settle(loop: InProcessLoop, estimator: str) -> float:
    """Past the start (and the EKF's take-off): the time measurements begin at."""
    t = 2.0 if estimator == "truth" else 15.0
    loop.run_to(t)
    return t


def _measure(loop: InProcessLoop, seconds: float) -> tuple[float, float]:
    t0 = loop.time_s
    w0, c0 = time.perf_counter(), time.process_time()
    loop.run_to(t0 + seconds)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim = loop.time_s - t0
    return sim / wall, sim / cpu


def _start_mission(loop: InProcessLoop) -> None:
    link = loop.ground()
    hb = link.wait_vehicle(1, 10.0)
    target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
    speed = WireItem(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 5.0, -1.0)
    t = run_transfer(link, Upload(target.system, target.component,
                                  mavlink.MAV_MISSION_TYPE_MISSION, [speed, *SQUARE]))
    if t.status is not Status.SUCCESS:
        raise SystemExit(f"mission upload failed: {t.reason()}")
    command, params = set_mode_command(target, "mission")
    if not run_command(link, target, command, params).accepted:
        raise SystemExit("Mission mode refused")


def flights(estimator: str, seconds: float, schedule) -> dict:
    out = {}
    with _loop(estimator, schedule) as loop:
        _settle(loop, estimator)
        out["hover"] = _measure(loop, seconds)
    with _loop(estimator, schedule) as loop:
        _settle(loop, estimator)
        _start_mission(loop)
        out["mission"] = _measure(loop, seconds)
    # on its gear, disarmed, as a vehicle waits for its take-off: the plant finds it at
    # rest and skips the physics (docs/architecture.md), the autopilot runs as ever
    with InProcessLoop.build(estimator=estimator, schedule=schedule) as loop:
        loop.run_to(2.0)
        out["ground"] = _measure(loop, seconds)
    return out


PARTS = (("plant (sitl)", "/sitl/"), ("face (autopilot/gcs)", "/autopilot/gcs/"),
         ("autopilot", "/autopilot/"), ("MAVLink codec (pymavlink)", "pymavlink"),
         ("loop and wire (gcs_tools)", "/gcs_tools/"), ("numpy", "numpy"))


def profile(estimator: str, seconds: float, schedule) -> None:
    with _loop(estimator, schedule) as loop:
        _settle(loop, estimator)
        frames0 = loop.plant.frame_index
        prof = cProfile.Profile()
        prof.enable()
        loop.run_to(loop.time_s + seconds)
        prof.disable()
        frames = loop.plant.frame_index - frames0
    stats = pstats.Stats(prof)
    total = sum(v[2] for v in stats.stats.values())
    by_part = {name: 0.0 for name, _ in PARTS}
    by_part["other (builtins, stdlib)"] = 0.0
    for (path, _line, _fn), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        for name, key in PARTS:
            if key in path:
                by_part[name] += tottime
                break
        else:
            by_part["other (builtins, stdlib)"] += tottime
    print(f"\ncProfile of a {estimator} hover, {frames} frames, {total / frames * 1e6:.0f} us a frame "
          "under the profiler (its overhead inflates every call; the shares are what counts):")
    for name, t in sorted(by_part.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<28} {t / frames * 1e6:7.1f} us  {100 * t / total:5.1f} %")
    print("\ntop functions by own time:")
    stats.sort_stats("tottime").print_stats(18)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", choices=("truth", "ekf", "all"), default="all")
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="simulated seconds measured per flight")
    ap.add_argument("--profile", nargs="?", const="truth", choices=("truth", "ekf"),
                    help="also profile a hover with this estimator (default: truth)")
    args = ap.parse_args()
    from autopilot.schedule import design_schedule
    schedule = design_schedule()
    load0 = os.getloadavg()
    print(f"in-process closed loop, {os.cpu_count()} CPUs, load average "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} (1, 5, 15 min) before")
    print(f"{'estimator':<10}{'flight':<9}{'sim s / wall s':>16}{'sim s / CPU s':>16}")
    for estimator in (("truth", "ekf") if args.estimator == "all" else (args.estimator,)):
        for flight, (per_wall, per_cpu) in flights(estimator, args.seconds, schedule).items():
            print(f"{estimator:<10}{flight:<9}{per_wall:>15.1f}x{per_cpu:>15.1f}x", flush=True)
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.profile:
        profile(args.profile, min(args.seconds, 10.0), schedule)


if __name__ == "__main__":
    main()
