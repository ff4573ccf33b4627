"""Run plant + autopilot as real processes through ``quadsitl up`` (tests of behaviour across them)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from gcs_tools.testing import InstanceLease

REPO = Path(__file__).resolve().parents[2]


def run_up(run_dir: Path, duration_s: float, *args: str, initial_state: dict | None = None,
           timeout_s: float = 300.0, instance: int | None = None,
           params: dict | None = None) -> subprocess.CompletedProcess:
    """``quadsitl up --lockstep --duration D`` to completion; returns the finished process.

    The autopilot keeps its parameters in a state directory of the run's own, starting
    from ``params`` (e.g. ``{"QS_POS_INT": 0}`` for the paper's hover design)."""
    lease = InstanceLease() if instance is None else InstanceLease(instance=instance)
    try:
        return _run_up(lease.instance, run_dir, duration_s, *args, initial_state=initial_state,
                       timeout_s=timeout_s, params=params)
    finally:
        lease.release()


def _run_up(instance: int, run_dir: Path, duration_s: float, *args: str,
            initial_state: dict | None, timeout_s: float,
            params: dict | None) -> subprocess.CompletedProcess:
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    state = run_dir / "state"
    if params:
        path = state / f"instance{instance}" / "params.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(params, indent=1, sort_keys=True) + "\n")
    argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep", "--duration",
            str(duration_s), "--run-dir", str(run_dir), "--instance", str(instance),
            f"--autopilot-arg=--state-dir={state}", *args]
    if initial_state is not None:
        path = run_dir / "initial_state.yaml"
        path.write_text(yaml.safe_dump(initial_state))
        argv += ["--initial-state", str(path)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, env=env,
                          cwd=REPO)
    if proc.returncode != 0:
        logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in run_dir.glob("*.log"))
        raise AssertionError(f"quadsitl up failed ({proc.returncode}):\n{proc.stdout}\n"
                             f"{proc.stderr}\n{logs}")
    return proc


def truth(run_dir: Path) -> np.ndarray:
    return np.load(Path(run_dir) / "truth.npy")


def control(run_dir: Path) -> np.ndarray:
    return np.load(Path(run_dir) / "control.npy")
