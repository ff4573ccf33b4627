"""``quadsitl campaign run``: the runs not yet recorded, handed to Dask, each row kept on arrival.

Dask (``dask.distributed``) schedules; nothing here does.  By default a
:class:`~dask.distributed.LocalCluster` of one single-threaded worker process
per core; with ``scheduler="tcp://HOST:8786"`` the client of a cluster started
with ``dask scheduler`` and ``dask worker`` (the workers need only this package
installed, and the spec's vehicle file at the same path if it names one).

Each run is one task, :func:`gcs_tools.campaign.flight.run_one` (spec, index),
under a key of its own.  A worker that dies takes its running task with it;
the scheduler gives the task to another worker (up to
``distributed.scheduler.allowed-failures`` times, then the row says ``lost``
and the next ``campaign run`` tries it again).  Rows are written here, by the
client, as each result arrives (:class:`~gcs_tools.campaign.store.Store`), so
Ctrl-C loses only runs still in flight, and a second ``campaign run`` with the
same spec and directory runs only the runs without a row.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .flight import run_one, run_seed
from .spec import CampaignSpec
from .store import Store

log = logging.getLogger(__name__)

# one BLAS thread per worker process: the workers are the parallelism, and a BLAS pool
# per process on a 2-core machine only oversubscribes it
BLAS_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class Progress:
    total: int                      # the campaign's runs
    already: int                    # with a row before this command
    done: int = 0                   # rows written by this command
    failed: int = 0
    t0: float = 0.0

    def line(self, now: float) -> str:
        elapsed = max(now - self.t0, 1e-9)
        rate = self.done / elapsed * 60.0
        left = self.total - self.already - self.done
        eta = f"{left / rate:.1f} min" if rate > 0 else "?"
        return (f"{self.already + self.done}/{self.total} done, {self.failed} failed, "
                f"{rate:.1f} runs/min, ETA {eta}")


def local_cluster(workers: int | None = None):
    """A LocalCluster of ``workers`` (default: one per core) single-threaded processes."""
    import dask
    from dask.distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    os.environ.update(BLAS_ENV)         # inherited by the worker processes, and set by
    environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **BLAS_ENV}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):  # their nannies
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            dashboard_address=None)


def run_campaign(spec: CampaignSpec, out_dir: Path, *, scheduler: str | None = None,
                 workers: int | None = None, stream=sys.stderr, every_s: float = 2.0) -> dict:
    """Run the campaign's missing runs into ``out_dir``; returns the counts."""
    from dask.distributed import Client, as_completed
    store = Store.create_or_continue(Path(out_dir), spec)
    if not log.isEnabledFor(logging.DEBUG):
        # the cluster's INFO lines (every worker's start and stop) would bury the progress
        # line; `quadsitl -v` keeps them
        logging.getLogger("distributed").setLevel(logging.WARNING)
    done = store.done()
    todo = [i for i in range(spec.runs) if i not in done]
    progress = Progress(spec.runs, len(done), t0=time.monotonic())
    if not todo:
        store.combine()
        print(f"campaign {spec.name}: all {spec.runs} runs have a row", file=stream)
        return {"runs": spec.runs, "ran": 0, "failed": 0}
    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    print(f"campaign {spec.name}: {len(todo)} of {spec.runs} runs to do on "
          f"{len(client.scheduler_info()['workers'])} workers "
          f"({'local cluster' if cluster else scheduler})", file=stream)
    raw = spec.raw
    last = 0.0
    try:
        futures = [client.submit(run_one, raw, i, key=f"quadsitl-run-{spec.digest()[:12]}-{i}",
                                 pure=False) for i in todo]
        ids = {f.key: i for f, i in zip(futures, todo)}
        for future in as_completed(futures):
            i = ids[future.key]
            try:
                row = future.result()
            except Exception as exc:            # noqa: BLE001 - the cluster's, not the flight's
                row = {"run_id": i, "seed": run_seed(spec.seed, i), "status": "lost",
                       "passed": False, "error": f"{type(exc).__name__}: {exc}"}
            store.write_row(row)
            future.release()
            progress.done += 1
            progress.failed += row["status"] != "ok"
            now = time.monotonic()
            if now - last >= every_s or progress.done == len(todo):
                print(f"campaign {spec.name}: {progress.line(now)}", file=stream, flush=True)
                last = now
    finally:
        try:
            store.combine()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return {"runs": spec.runs, "ran": progress.done, "failed": progress.failed}
