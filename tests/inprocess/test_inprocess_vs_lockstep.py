"""The in-process loop flies bit for bit as ``quadsitl up --lockstep``.

The same inputs reach both at the same simulated times:

- the autopilot's ``--takeoff 2`` (it arms and climbs as soon as its estimate is
  ready, on the plant's clock);
- a ground script, through the autopilot's API link (real UDP and pymavlink for
  the two processes, the in-memory ground link in process): it sets the plant's
  ``SIM_PAUSE_AT`` (7 s; 10 s with the EKF, which first converges on the ground),
  routed to the plant's component, and while the simulation is held there uploads
  a two-waypoint mission, switches to Mission mode and releases the hold; the run
  ends at the plant's ``--duration``.

Both truth logs (``truth.npy``, every row of the plant's state and commands at
50 Hz) must be equal, element for element (``np.array_equal``): no tolerance,
because both run the same arithmetic on the same bytes in the same order.

The two-process run is paced at twice real time (``--speed 2``) only so that the
ground script's SIM_PAUSE_AT is surely in before the hold (3.5 wall seconds or
more for about 1 s of connecting); pacing waits between frames and changes
nothing in them.

A lockstep frame the plant resent (no answer within its 50 ms wall-clock
time-out: a stalled process on a busy machine) is harmless with the truth
estimator, whose inputs are idempotent, but the autopilot feeds a resent frame's
RAW_RPM and HIL_GPS to the rotor-speed filter and the EKF a second time before
it recognises the repeated HIL_SENSOR.  So the EKF comparison holds only for a
two-process run without resends; with any, it is skipped and says so.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.link import Link
from gcs_tools.mission_transfer import Status, Upload, WireItem, run_transfer
from gcs_tools.testing import InstanceLease
from gcs_tools.vehicle import Target, run_command, set_mode_command
from sitl.plant import DEFAULT_HOME

REPO = Path(__file__).resolve().parents[2]
PLANT_COMPONENT = 25
# The plant's seed is the launch's seed plus its instance, and the instance is whichever
# is free: each path is given PLANT_SEED - instance, so every run flies the same plant
# seed, whatever instance it leased (a run on another instance flew other sensor noise,
# and with the EKF another flight).
PLANT_SEED = 50
TAKEOFF_M = 2.0
# estimator -> (the hold's simulated time, the run's duration), s
FLIGHTS = {"truth": (7.0, 16.0), "ekf": (10.0, 22.0)}


def _item(n_m: float, e_m: float, up_m: float) -> WireItem:
    return WireItem.at_offset(DEFAULT_HOME, n_m, e_m, up_m)


MISSION = [_item(3.0, 0.0, TAKEOFF_M), _item(3.0, 2.0, 2.5)]


def set_param(link, target: Target, name: str, value: float, component: int,
              timeout_s: float = 10.0) -> float:
    """PARAM_SET and its PARAM_VALUE echo (on the link's clock); the value in force."""
    msg = link.mav.param_set_encode(target.system, component, name.encode(), float(value),
                                    mavlink.MAV_PARAM_TYPE_REAL32)
    deadline = link.clock() + timeout_s
    while link.clock() < deadline:
        link.send(msg, target.system)
        resend = link.clock() + 1.0
        while link.clock() < min(resend, deadline):
            for m in link.recv(0.1):
                if (m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == component
                        and m.param_id.rstrip("\x00") == name):
                    return m.param_value
    raise AssertionError(f"no PARAM_VALUE echo for {name}")


def read_param(link, target: Target, name: str, component: int) -> float:
    msg = link.mav.param_request_read_encode(target.system, component, name.encode(), -1)
    deadline = link.clock() + 10.0
    while link.clock() < deadline:
        link.send(msg, target.system)
        resend = link.clock() + 0.5
        while link.clock() < min(resend, deadline):
            for m in link.recv(0.05):
                if (m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == component
                        and m.param_id.rstrip("\x00") == name):
                    return m.param_value
    raise AssertionError(f"no PARAM_VALUE for {name}")


def hold_at(link, target: Target, hold_s: float) -> None:
    assert set_param(link, target, "SIM_PAUSE_AT", hold_s, PLANT_COMPONENT) == hold_s


def mission_and_release(link, target: Target) -> None:
    """While held: the mission, Mission mode, and the hold released."""
    transfer = run_transfer(link, Upload(target.system, target.component,
                                         mavlink.MAV_MISSION_TYPE_MISSION, MISSION))
    assert transfer.status is Status.SUCCESS, transfer.reason()
    command, params = set_mode_command(target, "mission")
    cmd = run_command(link, target, command, params)
    assert cmd.accepted, cmd.describe()
    assert set_param(link, target, "SIM_PAUSE_AT", -1.0, PLANT_COMPONENT) == -1.0


def fly_two_processes(run_dir: Path, instance: int, estimator: str) -> tuple[np.ndarray, int]:
    """The two processes' truth log, and the number of frames the plant resent."""
    hold_s, duration_s = FLIGHTS[estimator]
    run_dir.mkdir(parents=True)
    state = run_dir / "state"
    argv = [sys.executable, "-m", "gcs_tools.cli", "up", "--lockstep", "--speed", "2",
            "--estimator", estimator, "--seed", str(PLANT_SEED - instance),
            "--instance", str(instance),
            "--duration", str(duration_s), "--run-dir", str(run_dir),
            f"--autopilot-arg=--takeoff={TAKEOFF_M}", f"--autopilot-arg=--state-dir={state}"]
    env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1")
    with open(run_dir / "up.log", "w") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO)
        try:
            deadline = time.monotonic() + 300.0     # a cold design cache takes a while
            while not (run_dir / "ready-autopilot").exists():
                assert proc.poll() is None, (run_dir / "up.log").read_text()[-2000:]
                assert time.monotonic() < deadline, "the vehicle was not ready"
                time.sleep(0.02)
            # no heartbeat of ours: a datalink heard and then silent would be "lost"
            with Link(f"udpin:127.0.0.1:{14540 + instance}", heartbeat=False) as link:
                hb = link.wait_vehicle(1 + instance, 30.0)
                assert hb is not None, "no heartbeat on the API link"
                target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
                hold_at(link, target, hold_s)
                deadline = time.monotonic() + 120.0
                while (t := read_param(link, target, "SIM_TIME", PLANT_COMPONENT)) < hold_s:
                    assert time.monotonic() < deadline, f"not held: SIM_TIME {t}"
                    time.sleep(0.05)
                # the hold must have been set in time, or the runs differ by the inputs
                assert t == hold_s, f"SIM_PAUSE_AT came too late: held at {t} s"
                mission_and_release(link, target)
            assert proc.wait(300) == 0, (run_dir / "up.log").read_text()[-2000:]
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                proc.wait(30)
    # the plant's last line: "... (N frames, B bad datagrams, R rejected, S resent) ..."
    resent = re.search(r"(\d+) resent\)", (run_dir / "plant.log").read_text())
    assert resent, "no summary line in the plant's log"
    return np.load(run_dir / "truth.npy"), int(resent.group(1))


def fly_in_process(run_dir: Path, instance: int, estimator: str) -> tuple[np.ndarray, list]:
    hold_s, duration_s = FLIGHTS[estimator]
    with InProcessLoop.build(seed=PLANT_SEED - instance, estimator=estimator,
                             instance=instance,
                             takeoff_alt_m=TAKEOFF_M, run_dir=run_dir,
                             duration_s=duration_s) as loop:
        link = loop.ground()
        hb = link.wait_vehicle(1 + instance, 30.0)
        assert hb is not None
        target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        hold_at(link, target, hold_s)
        assert loop.run() == "held by SIM_PAUSE_AT"
        assert read_param(link, target, "SIM_TIME", PLANT_COMPONENT) == hold_s
        mission_and_release(link, target)
        assert loop.run() == "duration reached"
        reached = [m.seq for m in link.recv() if m.get_type() == "MISSION_ITEM_REACHED"]
    return np.load(run_dir / "truth.npy"), reached


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["truth", "ekf"])
def test_truth_log_is_bit_identical_to_quadsitl_up_lockstep(tmp_path, estimator):
    # the same instance in both: the plant's seed is seed + instance
    with InstanceLease() as lease:
        instance = lease.instance
        udp, resent = fly_two_processes(tmp_path / "udp", instance, estimator)
    mem, reached = fly_in_process(tmp_path / "mem", instance, estimator)
    assert udp.dtype == mem.dtype
    assert len(mem) == round(FLIGHTS[estimator][1] * 50)      # 50 Hz rows from t = 0
    # the flight did what the inputs say: took off, then flew the mission's legs (3 m
    # north, then 2 m east), each to within a metre (the waypoints' acceptance) on the
    # position the controller flew, its estimate.  (The truth, with the EKF, is off that by
    # the GPS's error, 0.58 m 1σ (docs/model.md §9): a clean CI run, whose leased instance
    # gave it another seed, flew the first leg to 1.89 m north in truth.)
    ctl = np.load(tmp_path / "mem" / "control.npy")
    assert -mem["p_d_m"].min() > TAKEOFF_M - 1.0
    assert np.nanmax(ctl["p_n_m"]) > 2.0 and np.nanmax(ctl["p_e_m"]) > 1.0
    if estimator == "truth":
        assert mem["p_n_m"].max() > 2.0 and mem["p_e_m"].max() > 1.0
    assert reached and reached[-1] == len(MISSION) - 1, reached
    if estimator == "ekf" and resent:
        pytest.skip(f"the two-process run resent {resent} frames (a process stalled > 50 ms); "
                    "the autopilot takes a resent frame's RAW_RPM and HIL_GPS twice")
    assert np.array_equal(udp, mem), _first_difference(udp, mem)


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    if len(a) != len(b):
        return f"{len(a)} rows against {len(b)}"
    for name in a.dtype.names:
        k = np.flatnonzero(a[name] != b[name])
        if len(k):
            return (f"first difference in {name!r} at row {k[0]} (t = {a['t_s'][k[0]]:.3f} s): "
                    f"{a[name][k[0]]!r} against {b[name][k[0]]!r}")
    return "equal"
