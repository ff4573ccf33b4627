"""CPU a vehicle start costs: ``quadsitl up --lockstep`` to its ready file, per process.

Every SITL test starts at least one vehicle (a launcher, a plant and an autopilot
process), so this is paid by the suite some hundred times.  For each run the CPU time
(user + system, from ``/proc/PID/stat``) of the launcher and of each child is read once
the autopilot's ready file exists (plus 0.3 s), then the vehicle is stopped.  CPU time
hardly depends on how busy the machine is; the wall time to ready does, and the load
average is printed beside it.  Linux only.

    python benchmarks/startup.py [--runs 5] [--instance 37]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK          # utime + stime


def _role(pid: int) -> str:
    argv = Path(f"/proc/{pid}/cmdline").read_text().split("\0")
    return next((w for w in ("plant", "autopilot") if w in argv), argv[-1])


def one_start(instance: int) -> dict:
    run_dir = Path(tempfile.mkdtemp(prefix="quadsitl-startup-"))
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep",
                             "--run-dir", str(run_dir), "--instance", str(instance)],
                            stdout=open(run_dir / "up.out", "w"), stderr=subprocess.STDOUT,
                            cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    try:
        while not (run_dir / "ready-autopilot").exists():
            if proc.poll() is not None:
                raise SystemExit((run_dir / "up.out").read_text())
            time.sleep(0.02)
        ready_s = time.monotonic() - t0
        time.sleep(0.3)
        kids = subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)],
                              capture_output=True, text=True).stdout.split()
        out = {"launcher": _cpu_s(proc.pid), "ready_s": ready_s}
        for k in kids:
            out[_role(int(k))] = _cpu_s(int(k))
        return out
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--instance", type=int, default=37, help="a free instance (0..39)")
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    one_start(args.instance)                   # warm: kernels and design cached
    runs = [one_start(args.instance) for _ in range(args.runs)]
    print(f"{args.runs} starts (after one to warm the caches), median [min, max]:")
    for key in ("launcher", "plant", "autopilot"):
        v = [r.get(key, float("nan")) for r in runs]
        print(f"  {key:<10} CPU {statistics.median(v):5.2f} s  [{min(v):.2f}, {max(v):.2f}]")
    total = [r["launcher"] + r.get("plant", 0.0) + r.get("autopilot", 0.0) for r in runs]
    print(f"  {'all three':<10} CPU {statistics.median(total):5.2f} s  "
          f"[{min(total):.2f}, {max(total):.2f}]")
    wall = [r["ready_s"] for r in runs]
    print(f"  wall to ready {statistics.median(wall):.2f} s  [{min(wall):.2f}, {max(wall):.2f}]")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
