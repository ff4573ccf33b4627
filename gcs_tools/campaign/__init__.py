"""``quadsitl campaign``: Monte Carlo campaigns of in-process flights, scaled out on Dask.

- ``campaign run SPEC.yaml -o DIR [--workers N | --scheduler tcp://HOST:8786]``:
  the runs of the spec (:mod:`.spec`) without a row in DIR, one durable row per
  run (:mod:`.store`), on a local Dask cluster or an existing one (:mod:`.runner`);
  run again, it continues.
- ``campaign report DIR``: pass rate with its 95 % Wilson interval, percentiles,
  ``report.md``, figures (:mod:`.report`).
- ``campaign rerun DIR RUN_ID``: one run again with its logs and figures, checked
  bit for bit against its row.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DESCRIPTION = ("Monte Carlo campaigns: a base flight flown in process over dispersions "
               "(gust, vehicle-file parameters, sensor seeds), on Dask.")


def register(sub) -> None:
    p = sub.add_parser("campaign", help="run, report and rerun Monte Carlo campaigns",
                       description=DESCRIPTION)
    csub = p.add_subparsers(dest="campaign_command", metavar="ACTION", required=True)
    r = csub.add_parser("run", help="run a campaign spec (continues an interrupted one)")
    r.add_argument("spec", metavar="SPEC", help="campaign spec (YAML)")
    r.add_argument("-o", "--output", required=True, metavar="DIR", help="campaign directory")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N",
                   help="local cluster worker processes (default: one per core)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    r.set_defaults(func=_cmd_run)
    rep = csub.add_parser("report", help="summary, report.md and figures of a campaign")
    rep.add_argument("dir", metavar="DIR")
    rep.set_defaults(func=_cmd_report)
    rr = csub.add_parser("rerun", help="fly one run again, bit for bit, with its logs")
    rr.add_argument("dir", metavar="DIR")
    rr.add_argument("run_id", type=int, metavar="RUN_ID")
    rr.set_defaults(func=_cmd_rerun)


def _cmd_run(args: argparse.Namespace) -> int:
    from ..errors import UserError
    from .runner import run_campaign
    from .spec import load_spec
    spec = load_spec(args.spec)                   # refused here, before anything runs
    if args.workers is not None and args.workers < 1:
        raise UserError("--workers must be at least 1")
    counts = run_campaign(spec, Path(args.output), scheduler=args.scheduler,
                          workers=args.workers)
    print(f"campaign {spec.name}: ran {counts['ran']}, {counts['failed']} failed; "
          f"rows in {Path(args.output) / 'results.parquet'}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report
    s = write_report(Path(args.dir))
    lo, hi = s["pass_rate_ci95"]
    print(f"{s['name']}: {s['passed']}/{s['runs_recorded']} passed "
          f"({100 * s['pass_rate']:.1f} %, 95 % CI {100 * lo:.1f}–{100 * hi:.1f} %), "
          f"{s['failed']} failed; {Path(args.dir) / 'report.md'}")
    return 0


def _cmd_rerun(args: argparse.Namespace) -> int:
    from .report import rerun
    same, diffs, out = rerun(Path(args.dir), args.run_id)
    if same:
        print(f"run {args.run_id}: reproduced bit for bit (truth log digest and every "
              f"metric); logs and figures in {out}")
        return 0
    print(f"run {args.run_id}: NOT reproduced; logs in {out}", file=sys.stderr)
    for d in diffs:
        print(f"  {d}", file=sys.stderr)
    return 1
