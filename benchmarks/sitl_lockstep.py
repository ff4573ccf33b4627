"""Simulated seconds per wall second of plant + autopilot in lockstep over UDP.

Runs ``quadsitl up --lockstep`` twice, for a short and a long simulated
duration, hovering after the paper's 20° start; the difference of the wall
times removes the start-up cost (process start, kernel load, design cache).

    python benchmarks/sitl_lockstep.py [--estimator truth|ekf] [--seconds 40]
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


def wall_time(duration_s: float, estimator: str, work: Path) -> float:
    run_dir = work / f"run-{duration_s:g}"
    init = work / "init.yaml"
    init.write_text(yaml.safe_dump({"position_ned_m": [0, 0, -10],
                                    "attitude_e123_deg": [20, 20, 20], "airborne": True}))
    argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep", "--estimator", estimator,
            "--duration", str(duration_s), "--run-dir", str(run_dir), "--initial-state",
            str(init)]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, cwd=REPO,
                   env=dict(os.environ, PYTHONPATH=str(REPO)))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", choices=("truth", "ekf"), default="truth")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds of the long run")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        short = wall_time(2.0, args.estimator, work)
        long = wall_time(2.0 + args.seconds, args.estimator, work)
    rate = args.seconds / (long - short)
    print(f"estimator {args.estimator}: {args.seconds:g} simulated s in {long - short:.2f} wall s "
          f"-> {rate:.1f}x real time ({(long - short) / args.seconds / 250 * 1e6:.0f} us per "
          f"250 Hz frame, plant + autopilot + 2 UDP hops); start-up {short:.1f} s")


if __name__ == "__main__":
    main()
