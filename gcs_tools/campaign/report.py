"""``campaign report DIR`` and ``campaign rerun DIR RUN_ID``.

The report reads the rows (``results.parquet``, rebuilt from ``rows/``) and
writes ``summary.json``, ``report.md`` and figures: a histogram of each metric,
and each metric against each dispersed parameter.  The pass rate counts every
recorded run (a failed flight does not pass) with its Wilson score interval.

``rerun`` flies one run again from the spec kept in the directory and the
run's index (so the same seed and draws), keeping its logs and figures in
``DIR/rerun/run-NNNNNN/``, and compares the truth log's digest and every metric
with the row: bit for bit, or it says what differs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .flight import run_one
from .spec import BOOLEAN_METRICS, METRICS
from .store import Store

PERCENTILES = (5, 50, 95)
Z_95 = 1.959963984540054            # the standard normal's 97.5 % quantile


def wilson_interval(passed: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % for the default z)."""
    if n == 0:
        return (0.0, 1.0)
    p = passed / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(df, spec) -> dict:
    n = len(df)
    ok = df[df["status"] == "ok"] if n else df
    passed = int(df["passed"].sum()) if n else 0
    lo, hi = wilson_interval(passed, n)
    out = {"name": spec.name, "runs_planned": spec.runs, "runs_recorded": n,
           "ok": int(len(ok)), "failed": int(n - len(ok)), "passed": passed,
           "pass_rate": passed / n if n else math.nan, "pass_rate_ci95": [lo, hi],
           "criteria": [c.describe() for c in spec.criteria], "metrics": {}}
    for m in spec.metrics:
        if m not in ok:
            continue
        if m in BOOLEAN_METRICS:
            out["metrics"][m] = {"true": int(ok[m].astype(bool).sum()), "of": int(len(ok))}
            continue
        v = ok[m].astype(float).to_numpy()
        v = v[np.isfinite(v)]
        if not len(v):
            out["metrics"][m] = {"n": 0}
            continue
        q = np.percentile(v, PERCENTILES)
        out["metrics"][m] = {"n": int(len(v)), "min": float(v.min()), "max": float(v.max()),
                             "mean": float(v.mean()),
                             **{f"p{p}": float(x) for p, x in zip(PERCENTILES, q)}}
    return out


def _figures(df, spec, root: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = df[df["status"] == "ok"]
    numeric = [m for m in spec.metrics if m not in BOOLEAN_METRICS and m in ok
               and np.isfinite(ok[m].astype(float)).any()]
    paths = []
    if numeric and len(ok):
        cols = min(3, len(numeric))
        rows = math.ceil(len(numeric) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.2 * rows), squeeze=False)
        for ax, m in zip(axes.flat, numeric):
            v = ok[m].astype(float)
            ax.hist(v[np.isfinite(v)], bins=min(30, max(5, len(v) // 5)))
            ax.set_xlabel(m)
            ax.set_ylabel("runs")
        for ax in list(axes.flat)[len(numeric):]:
            ax.axis("off")
        fig.suptitle(f"{spec.name}: {len(ok)} runs")
        fig.tight_layout()
        paths.append(root / "histograms.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    disp = [c for c in ok.columns if c.startswith("d.")]
    if numeric and disp and len(ok):
        fig, axes = plt.subplots(len(numeric), len(disp),
                                 figsize=(3.6 * len(disp), 2.8 * len(numeric)), squeeze=False)
        for r, m in enumerate(numeric):
            for c, d in enumerate(disp):
                ax = axes[r][c]
                colour = np.where(ok["passed"].astype(bool), "tab:blue", "tab:red")
                ax.scatter(ok[d], ok[m], s=8, c=colour)
                ax.set_xlabel(d[2:])
                ax.set_ylabel(m)
        fig.suptitle(f"{spec.name}: metric against dispersed parameter (red: did not pass)")
        fig.tight_layout()
        paths.append(root / "metric_vs_dispersion.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    if "track_h_m" in ok and len(ok):
        paths.append(_envelope(ok, spec, root / "envelope.png", plt))
    return paths


def _envelope(ok, spec, path: Path, plt) -> Path:
    """Every flown run's offset against time (thin), and the p5-p95 band and median of
    the runs at each instant: the envelope of trajectories."""
    tracks = [(np.asarray(t, float), np.asarray(h, float), np.asarray(z, float))
              for t, h, z in zip(ok["track_t_s"], ok["track_h_m"], ok["track_dz_m"])]
    n = min(len(t) for t, _, _ in tracks)
    t = tracks[0][0][:n]
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    what = "the reference" if spec.flight["base"] == "mission" else "the spot"
    for ax, k, label in ((axes[0], 1, f"horizontal error from {what} (m)"),
                         (axes[1], 2, "height error, + down (m)")):
        rows = np.array([tr[k][:n] for tr in tracks])
        for r in rows[:200]:                       # at most 200 lines: the band says the rest
            ax.plot(t, r, color="0.6", lw=0.4, alpha=0.5)
        lo, mid, hi = np.nanpercentile(rows, [5, 50, 95], axis=0)
        ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.3, label="p5-p95")
        ax.plot(t, mid, color="tab:blue", lw=1.5, label="median")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left")
    axes[1].set_xlabel("t (s)")
    fig.suptitle(f"{spec.name}: envelope of {len(tracks)} trajectories")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(root: Path) -> dict:
    store = Store.open(root)
    spec = store.spec()
    df = store.combine()
    if not len(df):
        from ..errors import UserError
        raise UserError(f"{root} has no rows yet")
    s = summarize(df, spec)
    figs = _figures(df, spec, store.root)
    (store.root / "summary.json").write_text(json.dumps(s, indent=1) + "\n")
    lo, hi = s["pass_rate_ci95"]
    lines = [f"# Campaign {spec.name}", "",
             f"{s['runs_recorded']} of {s['runs_planned']} runs recorded: {s['ok']} flown, "
             f"{s['failed']} failed. Seed {spec.seed}; base flight {spec.flight['base']} "
             f"({spec.flight['estimator']} estimator, {spec.flight['duration_s']:g} s).", "",
             "## Pass rate", "",
             f"**{s['passed']} / {s['runs_recorded']} = {100 * s['pass_rate']:.1f} %** "
             f"(95 % Wilson interval {100 * lo:.1f}–{100 * hi:.1f} %), passing: "
             + ("; ".join(s["criteria"]) or "no criteria (every flown run passes)") + ".", "",
             "## Dispersions", ""]
    for d in spec.dispersions:
        what = (f"grid [{', '.join(f'{v:g}' for v in d.values)}]" if d.kind == "grid"
                else f"{d.kind} [{d.a:g}, {d.b:g}]")
        lines.append(f"- `{d.name}`: {what}"
                     + (" relative" if d.relative else "")
                     + (f", clipped to [{d.clip[0]:g}, {d.clip[1]:g}]" if d.clip else ""))
    if not spec.dispersions:
        lines.append("- none")
    lines += ["", "## Metrics (flown runs)", "",
              "| metric | n | min | p5 | p50 | p95 | max |", "|---|---|---|---|---|---|---|"]
    for m, v in s["metrics"].items():
        if "true" in v:
            lines.append(f"| {m} | {v['of']} | {v['true']} true | | | | |")
        elif v.get("n"):
            lines.append(f"| {m} | {v['n']} | {v['min']:.4g} | {v['p5']:.4g} | {v['p50']:.4g} "
                         f"| {v['p95']:.4g} | {v['max']:.4g} |")
    fails = df[df["status"] != "ok"]
    if len(fails):
        lines += ["", "## Failed runs", "", "| run | seed | error |", "|---|---|---|"]
        for _, r in fails.head(50).iterrows():
            lines.append(f"| {r['run_id']} | {r['seed']} | {str(r['error'])[:160]} |")
    lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figs]
    lines += ["", "Metric meanings: " + "; ".join(f"`{k}` {v}" for k, v in METRICS.items()
                                                 if k in spec.metrics) + "."]
    (store.root / "report.md").write_text("\n".join(lines) + "\n")
    s["figures"] = [str(p) for p in figs]
    return s


def rerun(root: Path, run_id: int) -> tuple[bool, list[str], Path]:
    """Fly run ``run_id`` again with its logs kept; (identical, what differs, its dir)."""
    store = Store.open(root)
    spec = store.spec()
    if not 0 <= run_id < spec.runs:
        from ..errors import UserError
        raise UserError(f"run {run_id} is not in the campaign (0 … {spec.runs - 1})")
    old = store.row(run_id)
    out = store.root / "rerun" / f"run-{run_id:06d}"
    new = run_one(spec.raw, run_id, keep_dir=str(out))
    skip = {"wall_s", "traceback", "worker_pid"}
    diffs = []
    for k in sorted(set(old) | set(new)):
        if k in skip:
            continue
        a, b = old.get(k), new.get(k)
        same = (a == b) or (isinstance(a, float) and isinstance(b, float)
                            and math.isnan(a) and math.isnan(b))
        if not same:
            diffs.append(f"{k}: recorded {a!r}, now {b!r}")
    (out / "row.json").write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
    if new["status"] == "ok":
        _run_figure(out)
    return not diffs, diffs, out


def _run_figure(out: Path) -> None:
    from ..scenarios.report import panels
    log_ = np.load(out / "truth.npy")
    t = log_["t_s"]
    panels(out / "flight.png", "the run: position and wind", t,
           [("north (m)", [("n", log_["p_n_m"])]), ("east (m)", [("e", log_["p_e_m"])]),
            ("down (m)", [("d", log_["p_d_m"])]),
            ("wind (m/s)", [("north", log_["wind_n_m_s"]), ("east", log_["wind_e_m_s"])])])
