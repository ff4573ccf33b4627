"""Simulated seconds per wall second of plant + autopilot in lockstep over UDP.

Runs ``quadsitl up --lockstep`` twice per configuration, for a short and a long
simulated duration; the difference of the wall times removes the start-up cost
(process start, kernel load, design cache).  The truth estimator hovers after the
paper's 20° start in the air; the EKF starts on the ground (an estimator cannot
converge in mid-air), takes off to 5 m as soon as it is ready and hovers there;
its short run ends after the climb, so both figures are hover (a vehicle on the
ground would measure the plant's contact sub-steps instead).

Configurations: the truth estimator (the paper's assumption, the issue's goal of
15x) and the EKF, both with the default lockstep polling, and the truth estimator
with ``--spin-us 0`` (both processes block in ``select`` between datagrams) for
comparison.

    python benchmarks/sitl_lockstep.py [--estimator truth|ekf|all] [--seconds 40]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def wall_time(duration_s: float, estimator: str, work: Path, spin_us: float | None) -> float:
    run_dir = work / f"run-{estimator}-{spin_us}-{duration_s:g}"
    argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep", "--estimator", estimator,
            "--duration", str(duration_s), "--run-dir", str(run_dir)]
    if estimator == "truth":            # the paper's hover test: 20° in every axis, 10 m up
        init = work / "init.yaml"
        init.write_text(yaml.safe_dump({"position_ned_m": [0, 0, -10],
                                        "attitude_e123_deg": [20, 20, 20], "airborne": True}))
        argv += ["--initial-state", str(init)]
    else:                               # an estimator converges on the ground: take off
        argv += ["--autopilot-arg=--takeoff", "--autopilot-arg=5"]
    if spin_us is not None:
        argv += ["--spin-us", str(spin_us)]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, cwd=REPO,
                   env=dict(os.environ, PYTHONPATH=str(REPO)))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", choices=("truth", "ekf", "all"), default="all")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds of the long run")
    args = ap.parse_args()
    configs = {"truth": [("truth", None)], "ekf": [("ekf", None)],
               "all": [("truth", None), ("ekf", None), ("truth", 0.0)]}[args.estimator]
    print(f"plant + autopilot in lockstep over UDP, {os.cpu_count()} CPUs:")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for estimator, spin_us in configs:
            # the short run covers the EKF's time on the ground and its climb (armed at
            # about 8 s, at 5 m by 14 s): the difference is hover in both cases
            first = 2.0 if estimator == "truth" else 16.0
            short = wall_time(first, estimator, work, spin_us)
            long = wall_time(first + args.seconds, estimator, work, spin_us)
            rate = args.seconds / (long - short)
            how = "default polling" if spin_us is None else f"--spin-us {spin_us:g} (blocking)"
            print(f"  estimator {estimator:5s}, {how:26s}: {args.seconds:g} simulated s in "
                  f"{long - short:5.2f} wall s -> {rate:5.1f}x real time "
                  f"({(long - short) / args.seconds / 250 * 1e6:3.0f} us per 250 Hz frame); "
                  f"start-up {short:.1f} s")
    print("  goal (issue 4): >= 15x real time")


if __name__ == "__main__":
    main()
