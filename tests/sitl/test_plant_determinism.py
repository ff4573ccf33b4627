"""Lockstep is reproducible bit for bit: same seed, same truth log bytes, whatever the speed
factor; another seed, another log (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_tools.testing import SitlPlant
from harness import REFERENCE_DURATION_S, REFERENCE_SEED, Responder, airborne, feedback_policy

pytestmark = pytest.mark.usefixtures("warm_kernels")


def lockstep_run(run_dir, u_hover, seed, speed=None):
    with SitlPlant(run_dir, seed=seed, speed=speed, initial_state=airborne(),
                   plant_args=("--duration", REFERENCE_DURATION_S)) as plant:
        r = Responder(plant.port, feedback_policy(u_hover), system_id=plant.system_id)
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
        assert plant.wait(10) == 0, plant.output()
        return plant.truth_bytes(), plant.truth()


def test_same_seed_gives_byte_identical_truth_logs(tmp_path, u_hover, reference_run):
    again, log = lockstep_run(tmp_path, u_hover, REFERENCE_SEED)
    assert again == reference_run["bytes"]
    assert len(log) == int(round(REFERENCE_DURATION_S * 50))      # 50 Hz rows, none missing
    # The commands depend on the noisy accelerometer, so that equality covers the sensors,
    # the wire in both directions and the physics, not only an open-loop integration.
    assert np.ptp(log["u1_cmd_V"]) > 1e-3


def test_speed_factor_does_not_change_the_truth_log(tmp_path, u_hover, reference_run):
    paced, _ = lockstep_run(tmp_path, u_hover, REFERENCE_SEED, speed=20)
    assert paced == reference_run["bytes"]


def test_another_seed_gives_another_log(tmp_path, u_hover, reference_run):
    other, log = lockstep_run(tmp_path, u_hover, REFERENCE_SEED + 1)
    assert other != reference_run["bytes"]
    ref = reference_run["truth"]
    assert np.any(log["accel_z_m_s2"] != ref["accel_z_m_s2"])    # other sensor noise ...
    assert np.any(log["p_d_m"] != ref["p_d_m"])                  # ... hence another flight
    assert np.array_equal(log["t_s"], ref["t_s"])
