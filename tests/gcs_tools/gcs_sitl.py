"""`quadsitl up --lockstep` in the background, for the ground tools' end-to-end tests."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from gcs_tools.testing import hold_instances

REPO = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Up:
    """One `quadsitl up` process (plant + autopilot per vehicle), stopped by its pid."""

    def __init__(self, run_dir: Path, *args: str, state_dir: Path | None = None,
                 ground_station_port: bool = False):
        """``ground_station_port``: the vehicles' ground-station links send to 14550, as
        for a user (the test listens there); else to the test session's own port."""
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.out_path = self.run_dir.parent / f"{self.run_dir.name}-up.out"
        env = dict(os.environ, PYTHONPATH=str(REPO))
        if state_dir is not None:
            env["QUADSITL_STATE_DIR"] = str(state_dir)    # never the user's parameters
        if ground_station_port:
            env.pop("QUADSITL_GCS_PORT", None)
        self.argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep",
                     "--run-dir", str(self.run_dir), *args]
        # the instances' locks, so that no lease-taking vehicle (the plugin's, another
        # xdist worker's) starts on these ports meanwhile
        self.leases = hold_instances(_opt(args, "--instance", 0), _opt(args, "--instances", 1))
        self.out = open(self.out_path, "w")
        self.proc = subprocess.Popen(self.argv, stdout=self.out, stderr=subprocess.STDOUT,
                                     env=env, cwd=REPO)

    def text(self) -> str:
        return self.out_path.read_text()

    def wait_up(self, timeout: float = 240.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.text()
            if "Ctrl-C stops everything." in text:
                return text
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        self.stop()
        logs = "\n".join(f"--- {p}\n{p.read_text()[-2000:]}"
                         for p in sorted(self.run_dir.rglob("*.log")))
        raise AssertionError(f"quadsitl up did not come up:\n{self.text()}\n{logs}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.out.close()
        for lease in self.leases:
            lease.release()
        return self.proc.returncode


def _opt(args, name: str, default: int) -> int:
    args = list(args)
    return int(args[args.index(name) + 1]) if name in args else default


def is_png(path: Path, min_bytes: int = 10_000) -> bool:
    data = Path(path).read_bytes()
    return data[:8] == PNG_SIGNATURE and len(data) >= min_bytes
