"""Where the test suite's time goes: CPU and wall seconds per test file.

Runs the README's test command (``python -m pytest -q -n auto --dist loadfile``, or
the pytest arguments given after ``--``) with a small plugin in every worker that
reads the worker's own CPU time and that of the children it reaped
(``getrusage``) around each test.  A vehicle's processes (``quadsitl up``, the plant,
the autopilot, MAVProxy, a MAVSDK server) are children: their CPU counts for the
file whose test or module fixture stopped them.  A module fixture's set-up and
teardown count for its file's first and last test.

Prints per file, largest first: the CPU of the worker itself (in-process flights,
unit tests), of its children, and the wall seconds the file held its worker; then
the totals, the suite's wall time and the load average before and after.  CPU time
hardly depends on how busy the machine is; wall time does.

    python benchmarks/suite_cpu.py [--top 30] [-- PYTEST_ARGS ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PLUGIN = '''
import collections, json, os, resource, time
import pytest

_files = collections.defaultdict(lambda: [0.0, 0.0, 0.0])


def _cpu():
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    me0, kids0 = _cpu()
    wall0 = time.perf_counter()
    yield
    me1, kids1 = _cpu()
    row = _files[item.nodeid.split("::")[0]]
    row[0] += me1 - me0
    row[1] += kids1 - kids0
    row[2] += time.perf_counter() - wall0


def pytest_sessionfinish(session):
    out = os.environ["QUADSITL_SUITE_CPU_DIR"]
    name = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(os.path.join(out, name + ".json"), "w") as f:
        json.dump(dict(_files), f)
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=30, help="files to list")
    ap.add_argument("pytest_args", nargs="*",
                    help="after --: pytest's arguments (default the README's)")
    args = ap.parse_args()
    pytest_args = args.pytest_args or ["-q", "-n", "auto", "--dist", "loadfile"]
    with tempfile.TemporaryDirectory(prefix="quadsitl-suite-cpu-") as tmp:
        Path(tmp, "quadsitl_suite_cpu.py").write_text(PLUGIN)
        env = dict(os.environ, QUADSITL_SUITE_CPU_DIR=tmp,
                   PYTHONPATH=os.pathsep.join(p for p in (tmp, os.environ.get("PYTHONPATH"))
                                              if p))
        load0 = os.getloadavg()
        wall0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "pytest", "-p", "quadsitl_suite_cpu",
                               *pytest_args], cwd=REPO, env=env, capture_output=True,
                              text=True)
        wall = time.perf_counter() - wall0
        load1 = os.getloadavg()
        files: dict[str, list[float]] = {}
        for part in Path(tmp).glob("*.json"):
            files.update(json.loads(part.read_text()))
    summary = [line for line in done.stdout.splitlines() if " in " in line and "passed" in line]
    print(f"pytest {' '.join(pytest_args)}: exit {done.returncode}, "
          f"{summary[-1] if summary else 'no summary line'}")
    print(f"{os.cpu_count()} CPUs, load average {load0[0]:.2f} before, {load1[0]:.2f} after "
          f"(1 min)")
    print(f"{'CPU s':>8} {'worker':>8} {'children':>9} {'wall s':>8}  file")
    rows = sorted(files.items(), key=lambda kv: -(kv[1][0] + kv[1][1]))
    for name, (me, kids, held) in rows[:args.top]:
        print(f"{me + kids:8.1f} {me:8.1f} {kids:9.1f} {held:8.1f}  {name}")
    me = sum(r[0] for r in files.values())
    kids = sum(r[1] for r in files.values())
    held = sum(r[2] for r in files.values())
    print(f"{me + kids:8.1f} {me:8.1f} {kids:9.1f} {held:8.1f}  all {len(files)} files")
    print(f"suite wall {wall:.0f} s: {(me + kids) / wall:.2f} CPUs busy on average, the "
          f"files held their workers {held:.0f} worker-s")
    if done.returncode != 0:
        print(done.stdout[-3000:], done.stderr[-2000:], sep="\n")
        sys.exit(done.returncode)


if __name__ == "__main__":
    main()
