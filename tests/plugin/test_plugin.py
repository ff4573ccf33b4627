"""The pytest plugin as a user meets it: a pytest run in a subprocess, with the plugin
loaded by its entry point, against real ``quadsitl up`` processes (``quadsitl_vehicle``)
and real plant processes (``quadsitl_plant``).

- a failing test keeps its run directory and shows it, with each log's last lines;
- a plant from the fixture serves the autopilot of its own instance and frees its ports;
- a test that kills its own process mid-flight leaves no process and no bound port;
- pytest-xdist workers take instances of their own;
- instance leases skip locked instances and instances whose ports are in use.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.testing import PLANT_COMPONENT, InstanceLease, _describe_predicate, instance_ports
from gcs_tools.testing import port_free as _bindable

REPO = Path(__file__).resolve().parents[2]


def _pytest(tmp_path: Path, source: str, *args: str, timeout: float = 600.0):
    """Run ``source`` as a test file in a fresh pytest process (the plugin comes from the
    installed package's entry point; the code from this checkout)."""
    test = tmp_path / "test_inner.py"
    test.write_text(textwrap.dedent(source))
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               QS_OUT=str(tmp_path / "out.json"))
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "--rootdir", str(tmp_path), str(test),
                           "--quadsitl-runs", str(tmp_path / "runs"), *args],
                          cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=timeout)


def _processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            out.append(int(entry.name))
    return out


def test_a_failing_test_keeps_its_run_directory_and_reports_the_log_tails(tmp_path):
    run = _pytest(tmp_path, """
        def test_passes(quadsitl_vehicle):
            v = quadsitl_vehicle(estimator="truth")
            assert v.state.mode == "hold"

        def test_fails_on_purpose(quadsitl_vehicle):
            v = quadsitl_vehicle(estimator="truth", seed=4)
            v.wait_until(lambda s: s.armed, sim_s=2.0)      # nobody arms it

        def test_plant_passes(quadsitl_plant):
            assert quadsitl_plant().running()

        def test_plant_fails_on_purpose(quadsitl_plant):
            plant = quadsitl_plant(seed=4)
            plant.wait(timeout=1.0)          # lockstep, and no autopilot: it never ends
    """)
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "2 failed, 2 passed" in out, out
    # the message names what did not happen, on simulated time
    assert "lambda s: s.armed: did not happen within 2 s of simulated time" in out, out
    kept = sorted(re.findall(r"quadsitl run directory kept: (\S+)", out))
    assert len(kept) == 2, out
    kept_dir, kept_plant = (Path(k) for k in kept)
    assert kept_dir.name.startswith("test_fails_on_purpose-"), out
    assert kept_plant.name.startswith("test_plant_fails_on_purpose-"), out
    assert (kept_dir / "autopilot.log").is_file() and (kept_dir / "plant.log").is_file()
    assert f"--- {kept_dir / 'autopilot.log'} (last" in out, out
    assert f"--- {kept_dir / 'plant.log'} (last" in out, out
    # the plant alone: its output's last lines, with the line it logs when it starts
    assert (kept_plant / "plant.log").is_file() and (kept_plant / "truth.json").is_file()
    assert not (kept_plant / "autopilot.log").exists()
    assert f"--- {kept_plant / 'plant.log'} (last" in out, out
    assert re.search(rf"on udp 127\.0\.0\.1:\d+, lockstep, run dir {re.escape(str(kept_plant))}",
                     out), out
    # the passing tests' run directories are gone, the failing ones' stay
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [kept_dir.name,
                                                                     kept_plant.name]
    assert _processes_mentioning(str(tmp_path / "runs")) == []


def _first_frame(port: int, system_id: int, timeout_s: float = 30.0):
    """One HEARTBEAT to the plant's HIL port as the autopilot ``system_id``, component 1;
    the first HIL_SENSOR that comes back (None if none within ``timeout_s``)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
        mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        rx = mavlink.MAVLink(None)
        sock.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                         mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0).pack(mav),
                    ("127.0.0.1", port))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = sock.recv(65535)
            except socket.timeout:
                break
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HIL_SENSOR":
                    return m
        return None
    finally:
        sock.close()


def _sim_param(port: int, system_id: int, name: str, timeout_s: float = 30.0):
    """A SIM_* parameter read from the plant's control port (None without an answer)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        rx = mavlink.MAVLink(None)
        sock.sendto(mav.param_request_read_encode(system_id, PLANT_COMPONENT, name.encode(),
                                                  -1).pack(mav), ("127.0.0.1", port))
        sock.settimeout(timeout_s)
        while True:
            try:
                data = sock.recv(65535)
            except socket.timeout:
                return None
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return m
    finally:
        sock.close()


def test_fixture_plants_serve_their_own_instances_and_free_their_ports(quadsitl_plant):
    """Two plants in one test, each on an instance of its own: HIL port 4560+N, control port
    4600+N, system 1+N.  One HEARTBEAT from that system's autopilot gets a frame (the
    fixture returns once the plant listens); the control port serves its SIM_* parameters.
    Closed, its ports bind again."""
    plants = [quadsitl_plant(seed=k) for k in (0, 1)]
    assert plants[0].instance != plants[1].instance
    for plant in plants:
        n = plant.instance
        assert (plant.port, plant.control_port, plant.system_id) == (4560 + n, 4600 + n, 1 + n)
        assert not _bindable(plant.port) and not _bindable(plant.control_port)
        frame = _first_frame(4560 + n, system_id=1 + n)
        assert frame is not None, plant.log_tail()
        assert (frame.get_srcSystem(), frame.get_srcComponent(), frame.time_usec) == (
            1 + n, PLANT_COMPONENT, 0)
        # lockstep: the plant waits for this frame's answer, at t = 0
        sim_time = _sim_param(4600 + n, 1 + n, "SIM_TIME")
        assert sim_time is not None and sim_time.param_value == 0.0, plant.log_tail()
        assert sim_time.get_srcSystem() == 1 + n
    for plant in plants:
        plant.close()
        assert not plant.running()
        busy = [p for p in (plant.port, plant.control_port) if not _bindable(p)]
        assert busy == [], f"ports still bound: {busy}"


def test_a_test_killed_mid_flight_leaves_no_process_and_no_port(tmp_path):
    run = _pytest(tmp_path, """
        import json, os, signal
        from pathlib import Path

        def test_dies_in_the_air(quadsitl_vehicle):
            v = quadsitl_vehicle(estimator="truth")
            Path(os.environ["QS_OUT"]).write_text(json.dumps(
                {"ports": v.ports, "run_dir": str(v.run_dir)}))
            v.arm()
            v.takeoff(3.0)
            v.wait_until(lambda s: s.relative_alt_m > 1.0,
                         sim_s=30.0)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    assert run.returncode == -9, run.stdout + run.stderr
    info = json.loads((tmp_path / "out.json").read_text())
    # The simulator learns of its parent's death from the kernel (PR_SET_PDEATHSIG) and
    # shuts down; 10 s is a liveness bound, not a speed claim (it takes well under 1 s).
    deadline = time.monotonic() + 10.0
    while _processes_mentioning(info["run_dir"]) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_mentioning(info["run_dir"]) == []
    busy = [p for p in info["ports"].values() if not _bindable(p)]
    assert busy == [], f"ports still bound: {busy}"


def test_xdist_workers_fly_at_once_on_instances_of_their_own(tmp_path):
    pytest.importorskip("xdist")
    run = _pytest(tmp_path, """
        import json, os
        from pathlib import Path

        import pytest

        @pytest.mark.parametrize("k", [0, 1])
        def test_hover(quadsitl_vehicle, k):
            v = quadsitl_vehicle(estimator="truth", seed=k)
            Path(os.environ["QS_OUT"] + str(k)).write_text(json.dumps(v.instance))
            v.arm()
            v.takeoff(2.0)
            v.wait_until(lambda s: s.relative_alt_m > 1.5,
                         sim_s=30.0)
    """, "-n", "2")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "2 passed" in run.stdout
    instances = {json.loads(Path(f"{tmp_path / 'out.json'}{k}").read_text()) for k in (0, 1)}
    assert len(instances) == 2


def test_a_lease_skips_locked_instances_and_busy_ports(tmp_path):
    first = InstanceLease(tmp_path)
    try:
        second = InstanceLease(tmp_path)
        try:
            assert second.instance != first.instance
        finally:
            second.release()
        # the instance a new lease would take next, with one of its ports bound elsewhere
        probe = InstanceLease(tmp_path)
        nxt = probe.instance
        probe.release()
        blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        blocker.bind(("127.0.0.1", instance_ports(nxt)["API remote"]))
        try:
            third = InstanceLease(tmp_path)
            assert third.instance not in (first.instance, nxt)
            third.release()
        finally:
            blocker.close()
    finally:
        first.release()
    # released: the first instance can be taken again
    again = InstanceLease(tmp_path)
    assert again.instance == first.instance
    again.release()


def test_a_wait_names_its_condition():
    assert _describe_predicate(lambda s: s.landed and not s.armed) == \
        "lambda s: s.landed and not s.armed"

    def reached_home(s):
        return False
    assert _describe_predicate(reached_home).startswith("def reached_home")


def test_the_readme_example_is_the_example_ci_runs():
    """The README's plugin example is examples/test_example_quickstart.py, character for character."""
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Testing your own code against quadsitl", 1)[1]
    block = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert block == (REPO / "examples" / "test_example_quickstart.py").read_text()
