"""Claims, metrics, figures and the report of the paper's scenarios."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Claim:
    """One of the paper's claims: its number, ours, and whether it holds."""
    text: str
    paper: str
    ours: str
    holds: bool
    note: str = ""


@dataclass
class Result:
    name: str
    paper_ref: str
    metrics: dict = field(default_factory=dict)
    claims: list = field(default_factory=list)
    figures: list = field(default_factory=list)

    @property
    def holds(self) -> bool:
        return all(c.holds for c in self.claims)

    def claim(self, text, paper, ours, holds, note="") -> Claim:
        c = Claim(text, paper, ours, bool(holds), note)
        self.claims.append(c)
        return c

    def write(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        doc = {"scenario": self.name, "paper": self.paper_ref, "holds": self.holds,
               "metrics": _jsonable(self.metrics), "claims": [asdict(c) for c in self.claims],
               "figures": [str(Path(f).name) for f in self.figures]}
        (out / "metrics.json").write_text(json.dumps(doc, indent=2))

    def table(self) -> str:
        lines = [f"{self.name} ({self.paper_ref})"]
        for c in self.claims:
            mark = "holds" if c.holds else "DOES NOT HOLD"
            lines.append(f"  [{mark:>13}] {c.text}: paper {c.paper}; ours {c.ours}"
                         + (f" ({c.note})" if c.note else ""))
        return "\n".join(lines)


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def e123_relative(log, R_ir_of_t=None) -> np.ndarray:
    """(N, 3) E123 angles (deg) of the body relative to r (r = I unless a function is given)."""
    from sitl.model.frames import dcm_from_quat, e123_from_dcm_br
    out = np.empty((len(log), 3))
    for k in range(len(log)):
        R_ib = dcm_from_quat(log["q0"][k], log["q1"][k], log["q2"][k], log["q3"][k])
        R_ir = np.eye(3) if R_ir_of_t is None else R_ir_of_t(log["t_s"][k])
        out[k] = e123_from_dcm_br(R_ib.T @ R_ir)
    return np.degrees(out)


def panels(path: Path, title: str, t, rows, xlabel: str = "time (s)") -> Path:
    """A figure of stacked panels: rows = [(ylabel, [(label, y, style), ...]), ...]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(rows), 1, figsize=(7.5, 2.1 * len(rows) + 0.6), sharex=True,
                             squeeze=False)
    for ax, (ylabel, series) in zip(axes[:, 0], rows):
        for s in series:
            label, y = s[0], s[1]
            style = s[2] if len(s) > 2 else "-"
            tt = s[3] if len(s) > 3 else t
            ax.plot(tt, y, style, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.4)
        if len(series) > 1:
            ax.legend(fontsize=7, loc="best")
    axes[0, 0].set_title(title, fontsize=10)
    axes[-1, 0].set_xlabel(xlabel)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def path3d(path: Path, title: str, curves) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    for label, n, e, up, style in curves:
        ax.plot(e, n, up, style, label=label)
    ax.set_xlabel("Y east (m)")
    ax.set_ylabel("X north (m)")
    ax.set_zlabel("up (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(results: list, out: Path) -> Path:
    """``report.md``: the claims table of every scenario and its figures."""
    lines = ["# quadsitl: the paper's experiments", "",
             "Zawiski & Błachuta (2014), reproduced on the two-process SITL (lockstep, fixed "
             "seed, `--estimator truth`: the paper's full-state measurement). Blade, flapping, "
             "drag and battery data are assumptions (docs/model.md §6), so numbers differ from the "
             "paper's where those matter; a claim that does not hold is reported as such.", "",
             "| scenario | paper | claim | paper's number | ours | holds |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        for c in r.claims:
            ours = c.ours + (f" ({c.note})" if c.note else "")
            lines.append(f"| `{r.name}` | {r.paper_ref} | {c.text} | {c.paper} | {ours} | "
                         f"{'yes' if c.holds else '**no**'} |")
    lines.append("")
    for r in results:
        lines += [f"## {r.name} ({r.paper_ref})", ""]
        for f in r.figures:
            rel = Path(os.path.relpath(Path(f).resolve(), Path(out).resolve()))
            lines.append(f"![{Path(f).stem}]({rel.as_posix()})")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
