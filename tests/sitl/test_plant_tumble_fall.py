"""A motors-off fall from 20 m in a tumble, through the plant process in lockstep.

The vehicle starts at 20 m with its rotors at the hover trim, tilted 150° (nearly
inverted) and tumbling at (3, -4, 2) rad/s; the responder sends zero commands,
disarmed, for 6 simulated seconds.  It must land (docs/model.md §4.5, §9):

- without a NaN anywhere in the truth log;
- with the air's and the motors' moment on the body inside the physics bound of
  tests/physics_bounds.py at every logged state;
- with no contact point (landing gear or hull: hubs, top) deeper in the ground than
  the impact's energy allows, and the CoM above the ground.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_tools.testing import SitlPlant
from harness import Responder, constant_policy
from physics_bounds import aero_load_norms, load_bounds

from sitl.model import Model, load_vehicle
from sitl.model import dynamics as dyn

pytestmark = pytest.mark.usefixtures("warm_kernels")

DURATION_S = 6.0
START_HEIGHT_M = 20.0


def _states(log) -> np.ndarray:
    cols = (["p_n_m", "p_e_m", "p_d_m", "v_n_m_s", "v_e_m_s", "v_d_m_s", "q0", "q1", "q2", "q3",
             "w_x_rad_s", "w_y_rad_s", "w_z_rad_s"]
            + [f"omega{j}_rad_s" for j in range(1, 5)] + ["soc"])
    return np.column_stack([log[c] for c in cols])


def test_motors_off_tumbling_fall_lands_physically(tmp_path):
    init = Path(tmp_path) / "initial_state.yaml"
    init.write_text(yaml.safe_dump({
        "position_ned_m": [0.0, 0.0, -START_HEIGHT_M], "velocity_ned_m_s": [0.0, 0.0, 0.0],
        "attitude_e123_deg": [150.0, 20.0, 30.0], "body_rates_rad_s": [3.0, -4.0, 2.0],
        "airborne": True}))
    with SitlPlant(tmp_path, seed=0, initial_state=init,
                   plant_args=("--duration", DURATION_S, "--log-rate", 250)) as plant:
        r = Responder(plant.port, constant_policy([0.0] * 4, armed=False),
                      system_id=plant.system_id)
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
        assert plant.wait(10) == 0, plant.output()
        log = plant.truth()
    assert all(np.all(np.isfinite(log[name])) for name in log.dtype.names)    # no NaN
    assert log["t_s"][-1] >= DURATION_S - 0.01

    vehicle = load_vehicle(None)
    model = Model(vehicle)
    c = model.c
    env = dyn.default_env()
    x_all = _states(log)
    pts = np.vstack([c.gear, c.hull])
    deepest = 0.0
    for x in x_all:
        f_norm, m_norm = aero_load_norms(model, x, np.zeros(4), env)
        f_bound, m_bound = load_bounds(c, x, env)
        # 1e-9: round-off of the bound's sums of positive terms
        assert m_norm <= m_bound * (1.0 + 1e-9) + 1e-12, (x, m_norm, m_bound)
        assert f_norm <= f_bound * (1.0 + 1e-9) + 1e-12, (x, f_norm, f_bound)
        R = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
        deepest = max(deepest, float(np.max(x[dyn.X_P + 2] + (R @ pts.T)[2])))
    assert np.all(log["p_d_m"] < 0.0)                       # the CoM never goes under
    landed = np.flatnonzero(log["f_ground_d_N"] < 0.0)
    assert landed.size, "it never reached the ground"
    # Energy bound on the deepest point (as in tests/model/test_model_physical.py): one
    # contact spring storing the kinetic energy just before touchdown plus the potential
    # of the CoM's height then (it may tip onto other points): ½ k d² = E + m g d.  The
    # motors are off, so the air only takes energy out after touchdown; 1 % for RK4's
    # energy error with 10 substeps.
    k = max(landed[0] - 1, 0)
    v = x_all[k, dyn.X_V:dyn.X_V + 3]
    w = x_all[k, dyn.X_W:dyn.X_W + 3]
    J = np.array([c.Jxx, c.Jyy, c.Jzz])
    energy = (0.5 * c.mass * float(v @ v) + 0.5 * float(J @ (w * w))
              + c.mass * c.g * -float(x_all[k, dyn.X_P + 2]))
    mg = c.mass * c.g
    d_max = 1.01 * (mg + math.sqrt(mg * mg + 2.0 * c.k_ground * energy)) / c.k_ground
    assert deepest <= d_max, (deepest, d_max)
    print(f"touchdown at {log['t_s'][landed[0]]:.3f} s, {np.linalg.norm(v):.2f} m/s; "
          f"deepest contact point {deepest * 1e3:.2f} mm (energy bound {d_max * 1e3:.2f} mm)")
