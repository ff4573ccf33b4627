"""``quadsitl scenario``: the paper's experiments as one-command scenarios.

    quadsitl scenario list
    quadsitl scenario NAME [-o DIR] [--estimator truth|ekf] [--variant V] [--in-process]
    quadsitl scenario all -o DIR        # the paper's eight, then DIR/report.md

A paper scenario flies ``quadsitl up --lockstep`` (two processes, the path a
ground station takes) or, with ``--in-process``, the same objects and MAVLink
bytes in one process on simulated time: about half the wall time and a quarter
of the CPU, and the same run repeats bit for bit.  Each writes its figures and ``metrics.json`` under ``DIR/NAME`` and prints the
paper's claims with the paper's number, ours and whether it holds.  The exit
status is 0 when every claim holds, 1 when one does not (it is reported, never
tuned away), 2 for a user error.  ``turbulence`` and ``mismatch`` are not the
paper's (:mod:`.robustness`, our goals); ``all`` leaves them out (minutes of CPU).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import UserError

DESCRIPTIONS = {
    "hover-misalignment": "§4.1: 20° in every axis, hold the spot",
    "operator-forward": "§4.2: cyclic stick only for 6 s, then stop",
    "automatic-profile": "§4.3: 10 m at 1 m/s, then 2 m/s climbing 1 m/s, stop at 30 m",
    "spiral": "Fig. 12: one working point, r yawed 60° per leg",
    "actuators": "§4.4 Fig. 13: voltages, speeds, currents, power",
    "model-comparison": "§4.4 Fig. 14: extended vs no_gyro vs T ∝ Ω²",
    "gust-hover": "§4.5 Fig. 15: SDG 3.5 m/s X, 3 m/s Y, 5 s rise, in hover",
    "gust-trajectory": "§4.5 Fig. 16: the §4.3 profile against a 4 m/s gust",
    "turbulence": "(not the paper's) hover, leg, Land in moderate Dryden turbulence, 5 m/s wind",
    "mismatch": "(not the paper's) nominal design on plants with mass, inertia, K_V changed",
}


def run_one(name: str, out: Path, estimator: str, variant: str | None,
            drop_logs: bool = False, in_process: bool = False):
    import shutil

    from .paper import SCENARIOS
    from .robustness import SCENARIOS as NOT_THE_PAPERS
    out.mkdir(parents=True, exist_ok=True)
    if name in NOT_THE_PAPERS:           # these fly in process whatever is asked
        result = NOT_THE_PAPERS[name](out, estimator=estimator, variant=variant)
    else:
        result = SCENARIOS[name](out, estimator=estimator, variant=variant,
                                 in_process=in_process)
    result.write(out)
    if drop_logs:                    # keep figures and metrics only (docs/)
        for run_dir in out.glob("run*"):
            shutil.rmtree(run_dir, ignore_errors=True)
    return result


def _cmd_scenario(args: argparse.Namespace) -> int:

    from .report import write_report
    from .session import ScenarioError
    if args.name == "list":
        for name, text in DESCRIPTIONS.items():
            print(f"{name:20s} {text}")
        return 0
    from .paper import SCENARIOS
    names = list(SCENARIOS) if args.name == "all" else [args.name]
    if args.name not in DESCRIPTIONS and args.name != "all":
        raise UserError(f"unknown scenario {args.name!r}; `quadsitl scenario list` names them")
    out = Path(args.output)
    results = []
    t_all = time.monotonic()
    for k, name in enumerate(names, 1):
        if len(names) > 1:
            bar = "#" * k + "." * (len(names) - k)
            print(f"[{bar}] {k}/{len(names)} {name} ...", flush=True)
        t0 = time.monotonic()
        try:
            result = run_one(name, out / name, args.estimator, args.variant, args.drop_logs,
                             args.in_process)
        except ScenarioError as exc:
            raise UserError(f"{name}: {exc}") from None
        results.append(result)
        print(result.table(), flush=True)
        print(f"  ({time.monotonic() - t0:.0f} s)", flush=True)
    if len(names) > 1:
        report = write_report(results, out)
        held = sum(r.holds for r in results)
        print(f"{held}/{len(results)} scenarios hold all their claims; report {report} "
              f"({time.monotonic() - t_all:.0f} s)")
    return 0 if all(r.holds for r in results) else 1


def register(sub) -> None:
    p = sub.add_parser("scenario", help="reproduce the paper's experiments",
                       description="Fly the paper's experiments on the full SITL and check "
                                   "its claims. NAME is one of: list, all (the paper's "
                                   "eight), " + ", ".join(DESCRIPTIONS) + ".")
    p.add_argument("name", metavar="NAME")
    p.add_argument("-o", "--output", default="scenarios", metavar="DIR")
    p.add_argument("--estimator", choices=("truth", "ekf"), default="truth",
                   help="truth: full state measured, as the paper; ekf: the simulated sensors")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"),
                   help="plant model variant (default: the vehicle file's)")
    p.add_argument("--in-process", action="store_true",
                   help="fly in one process on simulated time (reproducible, faster) instead "
                        "of quadsitl up --lockstep; turbulence and mismatch always do")
    p.add_argument("--drop-logs", action="store_true",
                   help="delete each run's logs afterwards, keep figures and metrics")
    p.set_defaults(func=_cmd_scenario)


