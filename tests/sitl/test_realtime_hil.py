"""Plant and autopilot as real-time processes, with what real time adds (issue 18).

1. **10 % of the HIL datagrams lost:** the vehicle hovers within 0.5 m.
   A seeded proxy between the two processes drops 10 % of the datagrams each way: the
   plant's sensor frames and the autopilot's HIL_ACTUATOR_CONTROLS answers.  A lost
   frame is a 4 ms step in the autopilot's ``time_usec`` (a gap only beyond its
   ``imu_dt_max``); a lost answer leaves the ESCs on the previous command for one frame
   (the plant's actuator time-out is 0.5 s, 125 frames).  Neither may move the hover:
   from 4 s after the autopilot's first command (the plant's clock runs from its own
   start, so the vehicle falls until then and is caught), within 0.5 m of where it was
   then, and the motors never cut.  The bound is the issue's figure.  What loss could
   do is far less: a lost answer holds the previous command 4 ms longer, a lost frame
   delays one control step by 4 ms.  Measured in this window (the end of the catch):
   0.14 m without loss and 0.13 m with it.  So the margin is there to catch a loop that
   loses its estimate or its peer, not to measure the controller.
2. **A 0.2 s, a 1 s and a 3 s sensor gap in real time** (``SIM_DROP_FOR`` through the plant's
   control port; 0.2 s is shorter than the actuator time-out, so there the motors never stop):
   the lockstep cases are ``tests/reliability/test_sensor_gap.py``; here the plant runs on
   on the wall clock while nothing reaches the autopilot.  The motors hold the last
   command for the actuator time-out (0.5 s) and then stop, so the vehicle falls; the
   autopilot must say so and hold, never reach the ground faster than 1 m/s, and be back
   in a hover (|v_d| < 0.3 m/s) 6 s after the frames resume.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gcs_tools.testing import SitlPlant
from harness import REPO, LossyProxy, SimClient, airborne, stop_process

LOSS = 0.1
RUN_S = 14.0                       # real seconds of the plant's run (--duration)
SETTLE_S = 4.0                     # the catch after the autopilot's first command (it fell 0.8 s)


class _RealTimePair:
    """``python -m sitl`` (real time) and ``python -m autopilot`` (truth estimator,
    starting in the air) on a leased instance, the autopilot talking to the plant through
    ``LossyProxy`` (``loss`` 0: it only relays).  ``run()`` lets the plant's ``--duration``
    pass, then stops the autopilot and returns the truth log."""

    def __init__(self, tmp_path, loss: float, run_s: float, *plant_args):
        self.tmp_path, self.loss, self.run_s, self.plant_args = tmp_path, loss, run_s, plant_args

    def __enter__(self) -> "_RealTimePair":
        tmp = self.tmp_path
        # the plant of instance n takes only system 1 + n, the autopilot of instance n
        self.plant = SitlPlant(tmp, seed=3, lockstep=False, initial_state=airborne(z_m=-30.0),
                               plant_args=("--duration", self.run_s, *self.plant_args)).start()
        n = self.plant.instance
        self.proxy = LossyProxy(self.plant.port, loss=self.loss, seed=11).__enter__()
        # the autopilot's plant address is --plant-port + its instance: the proxy's
        argv = [sys.executable, "-m", "autopilot", "--instance", str(n),
                "--plant-port", str(self.proxy.port - n), "--estimator", "truth",
                "--start-airborne", "--hold-heading", "0", "--run-dir", str(tmp),
                "--state-dir", str(tmp / "state")]
        self.out = open(tmp / "autopilot.out", "w")
        self.ap = subprocess.Popen(argv, stdout=self.out, stderr=subprocess.STDOUT,
                                   env=dict(os.environ, PYTHONPATH=str(REPO)), cwd=REPO)
        return self

    def run(self):
        code = self.plant.wait(self.run_s + 60.0)
        stop_process(self.ap)
        assert code == 0, self.plant.output()
        return self.plant.truth()

    def autopilot_log(self) -> str:
        return (self.tmp_path / "autopilot.out").read_text(errors="replace")

    def __exit__(self, *exc) -> None:
        try:
            stop_process(self.ap)
            self.out.close()
            self.proxy.__exit__(*exc)
        finally:
            self.plant.close()


def _first_command(truth) -> int:
    cmd = np.stack([truth[f"u{j}_cmd_V"] for j in range(1, 5)], axis=1)
    return int(np.flatnonzero(cmd.min(axis=1) > 3.0)[0])


ACTUATOR_TIMEOUT_S = 0.5
GAPS_S = (0.2, 1.0, 3.0)


def _open_gap(pair: _RealTimePair, gap_s: float, failures: list) -> None:
    """Once the catch is over (as in the loss test), a gap of ``gap_s``."""
    try:
        client = SimClient(pair.plant.control_port, target_system=pair.plant.system_id)
        try:
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and client.param_get("SIM_TIME") < 5.0:
                time.sleep(0.05)
            client.param_set("SIM_DROP_FOR", gap_s)
        finally:
            client.close()
    except Exception as exc:                    # noqa: BLE001 - reported by the fixture
        failures.append(f"{gap_s} s gap: {exc!r}")


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """The four real-time flights of this module, flown at once, each a pair of its own
    (its own leased instance and proxy).  Real time cannot be sped up, so one after the
    other they took four flights' wall time (59 s); side by side they take the longest
    one's.  Eight real-time processes at 250 Hz need about a CPU between them."""
    out = {}
    with contextlib.ExitStack() as stack:
        pairs = {"loss": stack.enter_context(
            _RealTimePair(tmp_path_factory.mktemp("loss"), LOSS, RUN_S))}
        for gap_s in GAPS_S:
            # the gap at 5 s, then 6 s to be back in a hover, and a second to spare
            pairs[gap_s] = stack.enter_context(_RealTimePair(
                tmp_path_factory.mktemp(f"gap{gap_s}"), 0.0, 5.0 + gap_s + 7.0))
        failures: list = []
        threads = [threading.Thread(target=_open_gap, args=(pairs[g], g, failures))
                   for g in GAPS_S]
        for th in threads:
            th.start()
        for th in threads:
            th.join(60.0)
        for key, pair in pairs.items():
            truth = pair.run()
            out[key] = dict(truth=truth, log=pair.autopilot_log(),
                            dropped=dict(pair.proxy.dropped), passed=dict(pair.proxy.passed))
        assert not failures, failures
    return out


def test_ten_percent_hil_loss_in_real_time_hovers_within_half_a_metre(flights):
    f = flights["loss"]
    truth, dropped, passed = f["truth"], f["dropped"], f["passed"]
    t = truth["t_s"]
    assert t[-1] > RUN_S - 1.0, t[-1]                          # it did run for the time
    # the loss was real: about 10 % each way of some 2500 frames and answers
    for way in ("up", "down"):
        share = dropped[way] / (dropped[way] + passed[way])
        assert dropped[way] > 100 and 0.07 < share < 0.13, (dropped, passed)
    cmd = np.stack([truth[f"u{j}_cmd_V"] for j in range(1, 5)], axis=1)
    k_on = _first_command(truth)
    hold = t >= t[k_on] + SETTLE_S
    assert t[-1] - t[k_on] - SETTLE_S > 4.0, (t[k_on], t[-1])   # 4 s and more to judge
    pos = np.stack([truth["p_n_m"], truth["p_e_m"], truth["p_d_m"]], axis=1)
    ref = pos[np.flatnonzero(hold)[0]]
    dist = np.linalg.norm(pos[hold] - ref, axis=1)
    figures = (f"{dropped['up']} answers and {dropped['down']} frames lost; control from "
               f"t = {t[k_on]:.2f} s; largest departure {dist.max():.3f} m over "
               f"{t[-1] - t[k_on] - SETTLE_S:.1f} s")
    assert dist.max() < 0.5, figures
    assert np.all(cmd[k_on:] > 3.0), figures                     # the motors never cut
    print(figures)


@pytest.mark.parametrize("gap_s", GAPS_S)
def test_a_sensor_gap_in_real_time_is_caught_and_flown_safely(flights, gap_s):
    truth, log = flights[gap_s]["truth"], flights[gap_s]["log"]
    t = truth["t_s"]
    cmd = np.stack([truth[f"u{j}_cmd_V"] for j in range(1, 5)], axis=1)
    # where the gap was: the motors at zero from the actuator time-out on
    off = np.flatnonzero(cmd.max(axis=1) == 0.0)
    off = off[t[off] > t[_first_command(truth)]]
    assert f"Sensor frames missing for {gap_s:.2f} s: holding" in log, log[-2000:]
    if gap_s < ACTUATOR_TIMEOUT_S:
        # shorter than the plant's actuator time-out: the motors hold the last command
        # through it and never stop, so the vehicle hovers on; the bound is the issue's
        # 0.5 m, as in the loss test (measured 0.12 m, most of it the end of the start's
        # catch, which is still settling at 5 s)
        assert not off.size, "the motors stopped in a gap shorter than the time-out"
        after = t > 5.0
        moved = np.max(np.abs(truth["p_d_m"][after] - truth["p_d_m"][after][0]))
        assert moved < 0.5, f"moved {moved:.3f} m in height after a {gap_s} s gap"
        assert np.all(np.abs(truth["v_d_m_s"][t > t[-1] - 1.0]) < 0.3)
        print(f"{gap_s} s gap: motors never stopped, moved {moved:.3f} m in height")
        return
    assert off.size, "the motors never stopped: no gap?"
    t_off0, t_off1 = t[off[0]], t[off[-1]]
    # the motors off for the gap less the 0.5 s time-out, less one truth row (20 ms) at each end
    assert gap_s - ACTUATOR_TIMEOUT_S - 0.06 < t_off1 - t_off0 < gap_s - ACTUATOR_TIMEOUT_S + 0.02
    assert "no sensor frames for" in log and "holding" in log, log[-2000:]
    on_ground = truth["f_ground_d_N"] < 0.0
    assert not np.any(on_ground & (t > t_off0) & (np.abs(truth["v_d_m_s"]) > 1.0))
    fall = np.max(truth["p_d_m"][t > t_off0]) - truth["p_d_m"][off[0]]
    end = t > t_off1 + 6.0
    assert np.any(end), (t_off1, t[-1])
    figures = (f"motors off {t_off0:.2f}-{t_off1:.2f} s, fell {fall:.2f} m, |v_d| at the end "
               f"{np.max(np.abs(truth['v_d_m_s'][end])):.2f} m/s")
    assert fall > 0.1, figures                                   # it really fell ...
    assert np.all(np.abs(truth["v_d_m_s"][end]) < 0.3), figures  # ... and hovers again
    print(figures)
