"""A campaign directory: the spec it runs, one durable file per finished run, the Parquet table.

::

    DIR/campaign.json        name, the spec's digest, the number of runs
    DIR/spec.yaml            the spec as run (``campaign rerun`` reads it)
    DIR/rows/run-000042.json one per finished run, written whole or not at all
    DIR/results.parquet      every row, one per run_id, combined from rows/

A row file is written to a temporary name, flushed to disk and renamed over its
final name (``os.replace``, atomic on POSIX), so an interrupted write leaves the
old state, never half a row.  A run's id names its file, so a run written twice
(a task Dask ran again after its worker died) is still one row.  The Parquet
table is derived from ``rows/`` and rewritten the same way; ``rows/`` is the
record.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from ..errors import UserError
from .spec import CampaignSpec, spec_from_mapping

# a row whose run did not finish for the cluster's sake (a worker lost too often):
# run again when the campaign is run again; a flight's own failure ("failed") is kept
RETRY_STATUSES = ("lost",)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class Store:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.rows_dir = self.root / "rows"
        self.parquet = self.root / "results.parquet"

    # --- opening --------------------------------------------------------------------------------
    @classmethod
    def create_or_continue(cls, root: Path, spec: CampaignSpec) -> "Store":
        """The directory for ``spec``: new, or one holding this spec's runs (refused if it
        holds another spec's: rows of two campaigns never mix)."""
        s = cls(root)
        meta = s.root / "campaign.json"
        if meta.exists():
            info = json.loads(meta.read_text())
            if info.get("spec_sha256") != spec.digest():
                raise UserError(f"{s.root} holds the runs of another spec "
                                f"({info.get('name')!r}, digest {info.get('spec_sha256', '?')[:12]}); "
                                "give a new output directory")
            return s
        if s.root.exists() and any(s.root.iterdir()):
            raise UserError(f"{s.root} is not empty and holds no campaign")
        s.rows_dir.mkdir(parents=True, exist_ok=True)
        _write_atomic(s.root / "spec.yaml", yaml.safe_dump(spec.raw, sort_keys=False).encode())
        _write_atomic(meta, json.dumps({"name": spec.name, "spec_sha256": spec.digest(),
                                        "runs": spec.runs}, indent=1).encode())
        return s

    @classmethod
    def open(cls, root: Path) -> "Store":
        s = cls(root)
        if not (s.root / "campaign.json").exists():
            raise UserError(f"{s.root} holds no campaign (no campaign.json)")
        return s

    def spec(self) -> CampaignSpec:
        return spec_from_mapping(yaml.safe_load((self.root / "spec.yaml").read_text()),
                                 str(self.root / "spec.yaml"))

    # --- rows -----------------------------------------------------------------------------------
    def row_path(self, run_id: int) -> Path:
        return self.rows_dir / f"run-{run_id:06d}.json"

    def write_row(self, row: dict) -> None:
        _write_atomic(self.row_path(int(row["run_id"])),
                      json.dumps(row, sort_keys=True, allow_nan=True).encode())

    def rows(self) -> list[dict]:
        out = []
        for p in sorted(self.rows_dir.glob("run-*.json")):
            out.append(json.loads(p.read_text()))
        return out

    def row(self, run_id: int) -> dict:
        p = self.row_path(run_id)
        if not p.exists():
            raise UserError(f"run {run_id} has no row in {self.root}")
        return json.loads(p.read_text())

    def done(self) -> set[int]:
        """The runs with a row that stands (not to be run again)."""
        return {int(r["run_id"]) for r in self.rows() if r["status"] not in RETRY_STATUSES}

    # --- the table --------------------------------------------------------------------------
    def combine(self):
        """Rewrite results.parquet from rows/ (one row per run_id, by run_id); the frame."""
        import pandas as pd
        rows = self.rows()
        if not rows:
            return pd.DataFrame()
        df = pd.DataFrame(rows).sort_values("run_id").reset_index(drop=True)
        first = ["run_id", "seed", "status", "passed"]
        disp = sorted(c for c in df.columns if c.startswith("d."))
        last = ["error", "truth_sha256", "wall_s", "worker_pid"]
        rest = [c for c in df.columns if c not in first + disp + last + ["traceback"]]
        last = [c for c in last if c in df.columns]
        df = df[first + disp + rest + last + (["traceback"] if "traceback" in df else [])]
        tmp = self.parquet.with_name(f".{self.parquet.name}.tmp-{os.getpid()}")
        df.to_parquet(tmp, engine="pyarrow", index=False)
        os.replace(tmp, self.parquet)
        return df
