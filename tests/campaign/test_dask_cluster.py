"""A campaign on a real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on
localhost, one of them killed (SIGKILL) while the campaign runs.  No row may be lost or
doubled: every run has exactly one row, flown, with its seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import yaml

from gcs_tools.campaign.flight import run_seed

REPO = Path(__file__).resolve().parents[2]
RUNS = 10
# wall-clock bounds on a shared 2-core machine: a process start with its imports takes
# seconds, a 3-s flight well under one; these bounds only say "hung"
START_TIMEOUT_S = 120.0
CAMPAIGN_TIMEOUT_S = 300.0


def _spec() -> dict:
    return {
        "campaign": {"name": "cluster", "seed": 3, "runs": RUNS},
        "flight": {"base": "gust-hover", "estimator": "truth", "duration_s": 3.0,
                   "gust_start_s": 0.5, "gust_rise_s": 1.0},
        "dispersions": {"gust_toward_deg": {"uniform": [0.0, 360.0]},
                        "gust_speed_m_s": {"uniform": [2.0, 6.0]}},
    }


_LOGS: list = []


def _log(path: Path):
    f = open(path, "w")
    _LOGS.append(f)
    return f


def _dask(*args, env, log: Path) -> subprocess.Popen:
    # the `dask` command of the interpreter's environment (its scripts directory)
    exe = Path(sys.executable).with_name("dask")
    return subprocess.Popen([str(exe), *args], env=env, stdout=_log(log),
                            stderr=subprocess.STDOUT, start_new_session=True)


def test_a_killed_worker_loses_and_doubles_no_row(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(_dask("scheduler", "--host", "127.0.0.1", "--port", "0",
                           "--no-dashboard", "--scheduler-file", str(sched_file),
                           env=env, log=tmp_path / "scheduler.log"))
        deadline = time.monotonic() + START_TIMEOUT_S
        address = None
        while address is None:
            # the scheduler writes its file in place: it can exist and be empty or half
            # written (a CI run on two busy workers read it empty)
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "no scheduler"
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        workers = []
        for k in range(2):
            # no nanny: the killed worker stays dead (a nanny would start it again)
            w = _dask("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                      "--name", f"w{k}", env=env, log=tmp_path / f"worker{k}.log")
            procs.append(w)
            workers.append(w)
        from dask.distributed import Client
        client = Client(address, timeout=START_TIMEOUT_S)
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        w0 = next(a for a, info in client.scheduler_info()["workers"].items()
                  if info["name"] == "w0")
        spec_file = tmp_path / "cluster.yaml"
        spec_file.write_text(yaml.safe_dump(_spec()))
        out = tmp_path / "c"
        camp = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "campaign", "run",
                                 str(spec_file), "-o", str(out), "--scheduler", address],
                                env=env, stdout=_log(tmp_path / "campaign.log"),
                                stderr=subprocess.STDOUT)
        procs.append(camp)
        deadline = time.monotonic() + CAMPAIGN_TIMEOUT_S
        # mid-campaign (two rows in) and mid-run: a task in w0's hands at the kill
        in_hand = ()
        while not in_hand:
            assert camp.poll() is None, (tmp_path / "campaign.log").read_text()
            assert time.monotonic() < deadline, "no rows, or nothing given to w0"
            time.sleep(0.01)
            if len(list((out / "rows").glob("run-*.json"))) >= 2:
                in_hand = tuple(client.processing().get(w0, ()))
        workers[0].send_signal(signal.SIGKILL)
        rowed_at_kill = {int(p.stem.split("-")[1]) for p in (out / "rows").glob("run-*.json")}
        done_at_kill = len(rowed_at_kill)
        assert workers[0].wait(30) == -signal.SIGKILL
        assert camp.wait(CAMPAIGN_TIMEOUT_S) == 0, (tmp_path / "campaign.log").read_text()
        client.close()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        while _LOGS:
            _LOGS.pop().close()
    assert done_at_kill < RUNS, "the campaign ended before the kill: nothing tested"
    assert in_hand, "w0 held no task when killed"
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df["run_id"]) == list(range(RUNS))           # none lost, none doubled
    assert len(list((out / "rows").glob("run-*.json"))) == RUNS
    assert (df["status"] == "ok").all(), df["error"].tolist()
    assert list(df.sort_values("run_id")["seed"]) == [run_seed(3, i) for i in range(RUNS)]
    # the runs in the killed worker's hands were flown again, by the other worker
    # (a worker holds up to two tasks, the one it runs and the next; one may finish between
    # the look and the kill, so: at least one of them was flown again by w1)
    held = {int(str(k).rsplit("-", 1)[1]) for k in in_hand} - rowed_at_kill
    by = df.set_index("run_id")["worker_pid"]
    assert any(by[i] == workers[1].pid for i in held), (in_hand, by.to_dict())
    assert set(by) <= {workers[0].pid, workers[1].pid}
    log = (tmp_path / "campaign.log").read_text()
    assert f"{RUNS}/{RUNS} done, 0 failed" in log and "runs/min" in log, log
