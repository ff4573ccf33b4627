"""Height (and horizontal) error of the EKF in a closed-loop lockstep flight with climbs.

Runs plant + autopilot (``quadsitl up --lockstep --estimator ekf``) for each seed:
waits on the ground, arms, takes off to 5 m, climbs to 8 m, flies a box, descends
to 3 m, returns to 5 m and holds until ``--flight-s`` of flight; then lands and
sits.  From the plant's truth log and the autopilot's control log it prints,
per seed, the vertical error (RMS, max) in the air, the horizontal error, the
estimate's height on the ground before takeoff (at ``--ground-s``) and after
landing, and the time from start to armable.

    python benchmarks/ekf_height_flight.py [--seeds 0 1 2] [--flight-s 300] [--ground-s 120]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs_tools.scenarios.paper import _home, _ned_to_item, _speed_item  # noqa: E402
from gcs_tools.scenarios.session import ScenarioError, Session  # noqa: E402


def flight_items(home, flight_s: float):
    """Takeoff 5 m, climb to 8 m, a 20 m box at 8 m, down to 3 m, back to 5 m and hold."""
    wp = lambda n, e, up, hold=0.0: _ned_to_item(home, n, e, up, p1=hold, p2=0.5)  # noqa: E731
    items = [_ned_to_item(home, 0.0, 0.0, 5.0, command=mavlink.MAV_CMD_NAV_TAKEOFF),
             _speed_item(2.0),
             wp(0.0, 0.0, 5.0, 10.0), wp(0.0, 0.0, 8.0, 15.0), wp(20.0, 0.0, 8.0, 5.0),
             wp(20.0, 20.0, 8.0, 5.0), wp(0.0, 20.0, 3.0, 15.0), wp(0.0, 0.0, 3.0, 10.0),
             wp(0.0, 0.0, 5.0, max(flight_s - 120.0, 5.0))]
    return items


def arm_when_ready(s: Session, timeout_s: float = 120.0) -> float:
    """Arm as soon as the vehicle accepts; returns the simulated time of the accepted arm."""
    t0 = s.t_s
    while True:
        try:
            s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            return s.t_s
        except ScenarioError:
            if s.t_s > t0 + timeout_s:
                raise
            s.wait_until(s.t_s + 0.2)


def fly(seed: int, run_dir: Path, flight_s: float, ground_s: float):
    with Session(run_dir, estimator="ekf", seed=seed) as s:
        s.wait_until(1.0)
        t_armable = arm_when_ready(s)
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        s.wait_until(ground_s)
        home = _home(s)
        items = flight_items(home, flight_s)
        s.upload_mission(items)
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        s.set_mode("mission")
        t_start = s.t_s
        reached = None
        while reached is None:
            for m in s.pump(0.05):
                if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == len(items) - 1:
                    reached = s.t_s
            if s.t_s > t_start + flight_s + 200.0:
                raise ScenarioError("mission did not finish")
        s.wait_until(t_start + flight_s)
        s.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                  float("nan"))
        t_land_cmd = s.t_s
        s.wait_until(t_land_cmd + 40.0)
    return s.truth(), s.control(), t_armable, t_start, t_land_cmd


def figures(truth, ctl, t_armable, t_start, t_land_cmd, ground_s):
    t = truth["t_s"]
    est = {k: np.interp(t, ctl["t_s"], ctl[k]) for k in ("p_n_m", "p_e_m", "p_d_m")}
    # the estimate's height is from where the vehicle stood at the start (its CoM resting
    # on the gear), the plant's from the ground under it
    z0 = truth["p_d_m"][0]
    z_err = est["p_d_m"] - (truth["p_d_m"] - z0)
    h_err = np.hypot(est["p_n_m"] - truth["p_n_m"], est["p_e_m"] - truth["p_e_m"])
    air = (t > t_start) & (t < t_land_cmd) & (truth["p_d_m"] < -0.5)
    k_ground = np.searchsorted(t, ground_s - 1.0)
    ground_alt = -est["p_d_m"][k_ground]
    ground_true = -(truth["p_d_m"][k_ground] - z0)
    after = t > t_land_cmd + 35.0
    return dict(z_rms=float(np.sqrt(np.mean(z_err[air] ** 2))),
                z_max=float(np.max(np.abs(z_err[air]))),
                h_rms=float(np.sqrt(np.mean(h_err[air] ** 2))),
                h_max=float(np.max(h_err[air])),
                ground_alt=float(ground_alt), ground_true=float(ground_true),
                landed_alt=float(-np.mean(est["p_d_m"][after])),
                landed_true=float(-np.mean(truth["p_d_m"][after] - z0)),
                t_armable=t_armable, air_s=float(air.sum() * np.median(np.diff(t))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--flight-s", type=float, default=300.0)
    ap.add_argument("--ground-s", type=float, default=120.0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the run dirs here")
    a = ap.parse_args(argv)
    print("seed  z_rms  z_max  h_rms  h_max  alt@ground(true)  alt_landed(true)  armable_s  wall_s")
    for seed in a.seeds:
        base = a.keep or Path(tempfile.mkdtemp(prefix="ekf_height_"))
        run_dir = base / f"seed{seed}"
        w0 = time.monotonic()
        res = fly(seed, run_dir, a.flight_s, a.ground_s)
        f = figures(*res, a.ground_s)
        print(f"{seed:4d}  {f['z_rms']:.3f}  {f['z_max']:.3f}  {f['h_rms']:.3f}  {f['h_max']:.3f}"
              f"  {f['ground_alt']:+.3f} ({f['ground_true']:+.3f})"
              f"     {f['landed_alt']:+.3f} ({f['landed_true']:+.3f})"
              f"     {f['t_armable']:.2f}  {time.monotonic() - w0:.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
