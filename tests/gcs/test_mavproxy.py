"""MAVProxy, headless, against ``quadsitl up --lockstep``: connects, fetches every parameter,
lists the waypoints a pymavlink ground station uploaded, and flies with the commands the
README gives (MAVProxy's own ``mode`` sends nothing to a PX4-identified vehicle):
``long DO_SET_MODE 1 4 2`` (Takeoff) then ``arm throttle`` climbs."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from .sim import Sim, env, mission_items

M = mavlink
INSTANCE = 6


def mavproxy_cmd() -> list[str] | None:
    exe = shutil.which("mavproxy.py")
    if exe:
        return [sys.executable, exe]
    import importlib.util
    if importlib.util.find_spec("MAVProxy") is None:
        return None
    return [sys.executable, "-m", "MAVProxy.mavproxy"]


@pytest.mark.slow
def test_mavproxy_connects_fetches_parameters_and_lists_waypoints(tmp_path):
    cmd = mavproxy_cmd()
    if cmd is None:
        pytest.skip("MAVProxy is not installed (pip install '.[test]')")
    with Sim(tmp_path / "run", INSTANCE) as sim:
        g = sim.gcs()
        assert g.recv("HEARTBEAT", 10.0)
        items = mission_items(g.mav, sim.sysid, 7)
        assert g.upload(items) == M.MAV_MISSION_ACCEPTED
        count = len(g.params())
        g.close()
        work = tmp_path / "mavproxy"
        work.mkdir()
        # udpout to the autopilot's ground-station port: it answers whoever sends to it
        out = run_mavproxy(cmd + [f"--master=udpout:127.0.0.1:{sim.gcs_local}",
                                  "--source-system=250"], work, sim,
                           [("Received", "wp list"),
                            ("Saved 7 waypoints", "long DO_SET_MODE 1 4 2"),
                            ("DO_SET_MODE: ACCEPTED", "arm throttle"),
                            ("COMPONENT_ARM_DISARM: ACCEPTED", None)], 60.0)
        assert f"online system {sim.sysid}" in out, out
        got = re.search(r"Received (\d+) parameters", out)
        assert got and int(got.group(1)) == count, out
        assert re.search(r"Saved 7 waypoints", out) or "Requesting 7 waypoints" in out, out
        saved = list(work.glob("way*.txt"))
        assert saved and saved[0].read_text().startswith("QGC WPL 110")
        assert len(saved[0].read_text().splitlines()) == 1 + 7
        assert "fence breach" not in out
        assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED" in out, out
        # Takeoff was selected disarmed; arming climbed. The climb is judged on the plant's truth log: in lockstep it is over within a
        # second of wall time, while MAVProxy may take its 10 s to exit (after which the
        # datalink failsafe, 10 s without MAVProxy's heartbeat, rightly returns the
        # vehicle). MIS_TAKEOFF_ALT is 2.5 m by default; 0.3 m below it is well into the
        # climb, whatever the hold's settling.
        deadline = time.monotonic() + 30.0
        top = 0.0
        while time.monotonic() < deadline and top < 2.2:
            try:
                top = float(np.max(-np.load(sim.run_dir / "truth.npy")["p_d_m"]))
            except (OSError, ValueError):
                pass
            time.sleep(0.5)
        assert top > 2.2, sim.logs()


def run_mavproxy(argv, cwd, sim, script, timeout: float) -> str:
    """Run MAVProxy as its user would (commands on stdin): each (wait_for, command) pair
    types ``command`` once ``wait_for`` has been printed.  Returns everything printed."""
    import threading
    import time
    proc = subprocess.Popen(argv, cwd=cwd, env=env(sim.state_dir), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, stdin=subprocess.PIPE, text=True,
                            bufsize=1)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")),
                              daemon=True)
    reader.start()
    deadline = time.monotonic() + timeout
    try:
        for wait_for, command in script:
            while not any(wait_for in line for line in lines):
                if time.monotonic() > deadline or proc.poll() is not None:
                    return "".join(lines)
                time.sleep(0.1)
            if command is None:
                break
            proc.stdin.write(command + "\n")
            proc.stdin.flush()
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        reader.join(5)
    return "".join(lines)
