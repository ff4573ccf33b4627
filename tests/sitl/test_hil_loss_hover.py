"""10 % of the HIL datagrams lost in real time: the vehicle hovers within 0.5 m (issue 18).

The plant (``python -m sitl``, real time) and the autopilot (``python -m autopilot``,
truth estimator, starting in the air) run as processes; a seeded proxy between them drops
10 % of the datagrams each way: the plant's sensor frames and the autopilot's
HIL_ACTUATOR_CONTROLS answers.  A lost frame is a 4 ms step in the autopilot's ``time_usec`` (a gap only
beyond its ``imu_dt_max``); a lost answer leaves the ESCs on the previous command for
one frame (the plant's actuator time-out is 0.5 s, 125 frames).  Neither may move the
hover: from 4 s after the autopilot's first command (the plant's clock runs from its own
start, so the vehicle falls until then and is caught), within 0.5 m of where it was
then, and the motors never cut.

The bound is the issue's figure, 0.5 m.  What loss could do to the hover is far less: a
lost answer holds the previous command 4 ms longer, a lost frame delays one control step
by 4 ms.  Measured in this window (the end of the catch: the plant's clock runs from its
own start, and the vehicle fell 0.8 s before the first command): 0.14 m without loss and
0.13 m with it.  So the margin is there to catch a loop that loses its estimate or its
peer, not to measure the controller.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from gcs_tools.testing import InstanceLease
from harness import REPO, LossyProxy, PlantProcess, airborne_args, free_udp_port

LOSS = 0.1
RUN_S = 12.0                       # real seconds of the plant's run (--duration)
SETTLE_S = 4.0                     # the catch after the autopilot's first command (it fell 0.8 s)


def test_ten_percent_hil_loss_in_real_time_hovers_within_half_a_metre(tmp_path):
    lease = InstanceLease()
    n = lease.instance
    try:
        # the plant of instance n binds --port + n and takes only system 1 + n, the
        # autopilot of instance n: a free port for it, less the offset
        plant_port = free_udp_port()
        with PlantProcess(tmp_path, "--instance", n, "--duration", RUN_S, "--seed", 3,
                          *airborne_args(tmp_path, z_m=-30.0), port=plant_port - n) as plant, \
                LossyProxy(plant_port, loss=LOSS, seed=11) as proxy:
            # the autopilot's plant address is --plant-port + its instance: the proxy's
            argv = [sys.executable, "-m", "autopilot", "--instance", str(n),
                    "--plant-port", str(proxy.port - n), "--estimator", "truth",
                    "--start-airborne", "--hold-heading", "0", "--run-dir", str(tmp_path),
                    "--state-dir", str(tmp_path / "state")]
            with open(tmp_path / "autopilot.out", "w") as out:
                ap = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                      env=dict(os.environ, PYTHONPATH=str(REPO)), cwd=REPO)
                try:
                    code = plant.wait(RUN_S + 60.0)
                finally:
                    ap.terminate()
                    try:
                        ap.wait(20)
                    except subprocess.TimeoutExpired:
                        ap.kill()
                        ap.wait()
            assert code == 0, plant.output()
            truth = plant.truth()
            dropped, passed = dict(proxy.dropped), dict(proxy.passed)
    finally:
        lease.release()
    t = truth["t_s"]
    assert t[-1] > RUN_S - 1.0, (t[-1], plant.output())        # it did run for the time
    # the loss was real: about 10 % each way of some 2000 frames and answers
    for way in ("up", "down"):
        share = dropped[way] / (dropped[way] + passed[way])
        assert dropped[way] > 100 and 0.07 < share < 0.13, (dropped, passed)
    cmd = np.stack([truth[f"u{j}_cmd_V"] for j in range(1, 5)], axis=1)
    k_on = int(np.flatnonzero(cmd.min(axis=1) > 3.0)[0])        # the first command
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
