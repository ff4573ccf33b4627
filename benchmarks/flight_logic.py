"""Cost of the flight logic (the controller's upper level) per 250 Hz frame.

Flies ``autopilot.flight.FlightLogic`` alone, without a plant or an LQR: the
"vehicle" is wherever the last setpoint's reference was (p = p_ref, v = v_ref,
yaw = ψ of R_ir), standing on the ground below its gear height.  The program is
arm, takeoff to 5 m, a 20 m square at the cruise speed, a landing (touchdown by
the stopped-while-descending rule: no rotor speeds are given) and the
auto-disarm; then operator mode with the cyclic stick held for a while.  Prints
µs per ``update`` call (mean, median, 99th percentile, max) for the whole run and
per step, and the share of the 4 ms frame.

    python benchmarks/flight_logic.py [--repeat N]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from autopilot.flight import (FlightLogic, FollowStep, LandStep, OperatorStep, Sticks,
                              VehicleState)
from autopilot.trajectory import Trajectory, plan_profile, polyline_path

DT_S = 0.004
GROUND_Z_NED = -0.1          # CoM on the gear (the flight logic's default home)


def _square(fl, p0, psi, t0):
    z = p0[2]
    pts = [p0] + [np.array([x, y, z]) for x, y in ((20, 0), (20, 20), (0, 20), (0, 0))]
    path, _, stops = polyline_path(pts, [0.0] + [2.0] * 4)
    zones = path.zones(fl.caps())
    return Trajectory(path, plan_profile(zones, fl.limits(), 0.0, set(stops)), t0, psi, zones)


def _state(t, p, v, yaw):
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return VehicleState(t, p.copy(), v.copy(), q, np.zeros(3), np.zeros(4))


def fly(seconds_operator: float = 20.0):
    """One run; returns [(step name, µs)] per frame."""
    fl = FlightLogic()
    t, p, v, yaw = 0.0, np.array([0.0, 0.0, GROUND_Z_NED]), np.zeros(3), 0.0
    fl.arm(_state(t, p, v, yaw))
    fl.takeoff(_state(t, p, v, yaw), 5.0)
    flown = []
    plan_set = False
    clock = time.perf_counter
    phase = "auto"
    t_op = None
    while t < 400.0:
        st = _state(t, p, v, yaw)
        t0 = clock()
        sp = fl.update(st, DT_S)
        dt_us = (clock() - t0) * 1e6
        flown.append((fl.step.name if fl.step is not None else "-", dt_us))
        if not plan_set and any(name == "takeoff_done" for _, name in fl.events):
            fl.run([FollowStep(_square, "square"), LandStep()], "square")
            plan_set = True
        if phase == "auto" and not fl.armed:
            phase = "operator"            # re-arm on the ground, operator mode, cyclic held
            fl.arm(st)
            fl.run([OperatorStep(position=True)], "position")
            t_op = t
        if phase == "operator":
            since = t - t_op
            throttle = 0.8 if since < 3.0 else 0.5
            pitch = -0.5 if 5.0 < since < 10.0 else 0.0
            fl.sticks = Sticks(pitch, 0.2 * pitch, throttle, 0.1, t)
            if since > seconds_operator:
                break
        if sp is not None:
            p = sp.p_ref_ned.copy()
            v = sp.v_ref_ned.copy()
            if sp.mode == "operator":        # the vehicle climbs at the commanded rate
                p[:2] = st.p_ned[:2]
            yaw = math.atan2(sp.R_ir[1, 0], sp.R_ir[0, 0])
        if p[2] > GROUND_Z_NED:              # the ground
            p[2], v = GROUND_Z_NED, np.zeros(3)
        t += DT_S
    return flown


def _row(label, us):
    us = np.asarray(us)
    print(f"{label:<22} {len(us):7d} {us.mean():8.1f} {np.median(us):8.1f} "
          f"{np.percentile(us, 99):8.1f} {us.max():8.1f}   {us.mean() / 40.0:5.2f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs; the figures pool them")
    args = ap.parse_args()
    fly(2.0)                                 # warm-up (imports, first plans)
    flown = []
    for _ in range(args.repeat):
        flown += fly()
    print(f"{'FlightLogic.update':<22} {'frames':>7} {'mean':>8} {'median':>8} {'p99':>8} "
          f"{'max':>8}   of 4 ms (µs)")
    _row("all", [us for _, us in flown])
    for name in dict.fromkeys(n for n, _ in flown):
        _row(name, [us for n, us in flown if n == name])


if __name__ == "__main__":
    main()
