"""Closed loop over real UDP: plant and autopilot as two processes in lockstep.

The paper's hover test (§4.1, docs/model.md §8): start in the air with a 20° E123
misalignment in every axis and hold the spot (reference frame r = I).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_tools.testing import SitlVehicle
from sitl.model.frames import dcm_from_quat, e123_from_dcm_br

MISALIGNED = {"position_ned_m": [0.0, 0.0, -10.0], "attitude_e123_deg": [20.0, 20.0, 20.0],
              "airborne": True}
HOLD_NORTH = ("--autopilot-arg=--hold-heading", "--autopilot-arg=0")


def attitude_error_deg(log) -> np.ndarray:
    """Largest E123 angle of the body relative to r = I, per row."""
    out = np.empty(len(log))
    for k in range(len(log)):
        R_ib = dcm_from_quat(log["q0"][k], log["q1"][k], log["q2"][k], log["q3"][k])
        out[k] = max(abs(a) for a in e123_from_dcm_br(R_ib.T))
    return np.degrees(out)


@pytest.fixture(scope="module")
def hover_truth_run(tmp_path_factory):
    """The plugin's vehicle (gcs_tools.testing), 6.5 simulated seconds, then its logs."""
    run_dir = tmp_path_factory.mktemp("hover_truth")
    # the paper's hover design (§4.1): no position integral, from the first frame
    with SitlVehicle(run_dir, estimator="truth", initial_state=MISALIGNED, up_args=HOLD_NORTH,
                     params={"QS_POS_INT": 0}) as v:
        assert v.get_param("QS_POS_INT") == 0            # in force, from the file
        v.wait_until(lambda state: state.t_s >= 6.5, sim_s=10.0)
        v.stop()
        return v.truth(), v.control()


def test_hover_misalignment_recovers_attitude_by_2s(hover_truth_run):
    log, _ = hover_truth_run
    t = log["t_s"]
    err = attitude_error_deg(log)
    assert err[0] == pytest.approx(20.0, abs=1e-6)
    after = err[t >= 2.0]
    # docs/model.md §8: within 1° by 1.5 s in the reference simulation.
    assert after.max() < 1.0, f"attitude error {after.max():.2f} deg after 2 s"


def test_hover_misalignment_returns_to_the_spot(hover_truth_run):
    log, _ = hover_truth_run
    t = log["t_s"]
    dist = np.sqrt(log["p_n_m"] ** 2 + log["p_e_m"] ** 2 + (log["p_d_m"] + 10.0) ** 2)
    # The transient moves it away (docs/model.md §8: 0.32 m in y, 0.37 m horizontally) ...
    assert 0.2 < np.max(np.abs(log["p_e_m"])) < 0.45
    # ... and by 6 s it is back within 5 cm of the spot (reference: 2 mm).
    late = dist[t >= 6.0]
    assert late.max() < 0.05, f"{late.max():.3f} m from the spot at 6 s"


def test_motor_voltages_constant_after_the_transient(hover_truth_run):
    """The paper's Fig. 13 point: after the transient, no bang-bang; voltages steady."""
    log, _ = hover_truth_run
    late = log[log["t_s"] >= 4.0]
    for j in range(1, 5):
        u = late[f"u{j}_V"]
        spread = (u.max() - u.min()) / u.mean()
        assert spread < 0.01, f"motor {j} voltage varies {spread:.2%} after 4 s"
        assert 4.3 < u.mean() < 4.7          # near the hover trim 4.463 V (battery sags)
    # The transient does saturate at first (docs/model.md §8: only at the start), in the
    # autopilot's commands (logged every frame).
    _, ctl = hover_truth_run
    early = ctl[(ctl["t_s"] > 0) & (ctl["t_s"] < 0.2)]
    assert early["saturated"].max() == 1.0
    assert ctl[ctl["t_s"] >= 1.0]["saturated"].max() == 0.0


def test_control_log_matches_the_plant_truth(hover_truth_run):
    """With --estimator truth the autopilot's estimate is the plant's state (ODOMETRY)."""
    plant, ctl = hover_truth_run
    for name in ("p_n_m", "p_e_m", "p_d_m"):
        ours = np.interp(plant["t_s"], ctl["t_s"], ctl[name])
        ok = plant["t_s"] > 0.1
        assert np.max(np.abs(ours[ok] - plant[name][ok])) < 0.02   # one frame of motion
