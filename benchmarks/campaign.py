"""Runs per minute of a campaign on a local Dask cluster, with 1 and with 2 worker processes.

The campaign is the issue's: the 20-s gust-hover flight (the gust from 2 s, 5 s
rise, held), truth estimator, the paper's design, with dispersed gust direction
(uniform 0–360°), amplitude (uniform 2–6 m/s) and mass (relative N(0, 0.05²)).
Each worker count runs the same ``--runs`` runs into a fresh directory through
:func:`gcs_tools.campaign.runner.run_campaign` (cluster start included, as a
user sees it; the cluster start alone is printed too).  The load average is
printed before and after each: on a machine shared with other work the figures
fall with it, and the speed-up of 2 workers over 1 needs both cores free.

    python benchmarks/campaign.py [--runs 40] [--workers 1 2] [--bare]

``--bare`` also times the same runs without Dask: ``run_one`` in a loop, in one
process and in two processes side by side.  The ratio of the two is what this
machine gives two cores at all, the ceiling of the 2-worker speed-up.

The issue's goal: 1000 such runs in ≤ 10 minutes on a 2-core machine (100 runs/min),
and 2 workers ≥ 1.8× faster than 1.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from pathlib import Path

from gcs_tools.campaign.runner import local_cluster, run_campaign
from gcs_tools.campaign.spec import spec_from_mapping


def spec(runs: int) -> dict:
    return {
        "campaign": {"name": "benchmark", "seed": 1, "runs": runs},
        "flight": {"base": "gust-hover", "estimator": "truth", "duration_s": 20.0,
                   "gust_start_s": 2.0, "gust_rise_s": 5.0, "position_integral": False},
        "dispersions": {"gust_toward_deg": {"uniform": [0.0, 360.0]},
                        "gust_speed_m_s": {"uniform": [2.0, 6.0]},
                        "vehicle.body.mass_kg": {"normal": [0.0, 0.05], "relative": True}},
    }


def _bare_loop(runs: int) -> float:
    """Seconds per run of ``run_one`` in a plain loop (one run first, to warm up)."""
    from gcs_tools.campaign.flight import run_one
    raw = spec(runs + 1)
    run_one(raw, 0)
    t0 = time.perf_counter()
    for i in range(1, runs + 1):
        run_one(raw, i)
    return (time.perf_counter() - t0) / runs


def bare(runs: int) -> None:
    """The runs without Dask, in one process and in two at once."""
    from concurrent.futures import ProcessPoolExecutor
    alone = _bare_loop(runs)
    with ProcessPoolExecutor(2) as pool:
        pair = list(pool.map(_bare_loop, [runs, runs]))
    print(f"no Dask: a run {alone:.2f} s alone, {pair[0]:.2f} and {pair[1]:.2f} s with two "
          f"processes side by side: two cores give {2 * alone / max(pair):.2f}x at most "
          f"(load average {load()})")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--bare", action="store_true",
                    help="also time the runs without Dask, one and two processes")
    args = ap.parse_args()
    print(f"{os.cpu_count()} cores; {args.runs} runs of the 20-s gust hover per worker count")
    rates = {}
    for n in args.workers:
        t0 = time.perf_counter()
        local_cluster(n).close()
        start_s = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            print(f"workers {n}: load average before {load()}")
            t0 = time.perf_counter()
            counts = run_campaign(spec_from_mapping(spec(args.runs)), Path(tmp) / "c",
                                  workers=n, stream=io.StringIO())
            wall = time.perf_counter() - t0
            import pandas as pd
            per_run = pd.read_parquet(Path(tmp) / "c" / "results.parquet")["wall_s"].mean()
        rates[n] = args.runs / wall * 60.0
        print(f"workers {n}: {rates[n]:.1f} runs/min ({wall:.1f} s for {args.runs} runs, "
              f"{counts['failed']} failed; cluster start alone {start_s:.1f} s; a run "
              f"{per_run:.2f} s in its worker, {20.0 / per_run:.1f}x real time); "
              f"load average after {load()}")
    if 1 in rates:
        for n, r in rates.items():
            if n != 1:
                print(f"speed-up of {n} workers over 1: {r / rates[1]:.2f}x")
    best = max(rates.values())
    print(f"1000 runs at the best rate: {1000 / best:.1f} min (goal ≤ 10 min)")
    if args.bare:
        bare(min(args.runs, 8))


if __name__ == "__main__":
    main()
