"""Cross-check of the rigid body against a simulator written elsewhere: RotorPy's Multirotor.

Both are driven with the same rotor-speed history, with the extras off. Ours runs with
rotor_momentum off, quadratic thrust, and no flapping, H force, body drag or ground.
RotorPy runs with aero=False and no ground. Both are integrated by the same RK4, with
the rotor speeds prescribed functions of time rather than states. The models use
different frames: ours is NED/FRD with q scalar first, RotorPy's is z-up/FLU with q
scalar last. They are related by T = diag(1, -1, -1) on both sides: R_rotorpy = T R_ned T.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model import Model, ModelTerms, make_state
from sitl.model import dynamics as dyn

multirotor = pytest.importorskip("rotorpy.vehicles.multirotor")
from scipy.spatial.transform import Rotation  # noqa: E402

T_FLIP = np.diag([1.0, -1.0, -1.0])
DT = 1e-3
DURATION_S = 2.0


@pytest.fixture(scope="module")
def ours():
    terms = ModelTerms(rotor_momentum=False, thrust_model="quadratic", flapping=False,
                       h_force=False, body_drag=False, battery_sag=False, ground_contact=False)
    return Model(variant="simple_thrust", terms=terms)


def rotorpy_vehicle(model):
    c = model.c
    params = {
        "mass": c.mass, "Ixx": c.Jxx, "Iyy": c.Jyy, "Izz": c.Jzz, "Ixy": 0.0, "Ixz": 0.0,
        "Iyz": 0.0, "num_rotors": 4,
        "rotor_pos": {f"r{j + 1}": T_FLIP @ c.rotor_pos[j] for j in range(4)},
        # ours: -s_j k_Q Ω² k3 (FRD) = +s_j k_Q Ω² z (FLU); RotorPy: dir_j k_m Ω² z
        "rotor_directions": np.array(c.spin),
        "rotor_speed_min": 0.0, "rotor_speed_max": 5000.0,
        "k_eta": c.k_T, "k_m": c.k_Q, "tau_m": 0.05,
    }
    return multirotor.Multirotor(params, aero=False, enable_ground=False)


def rotor_speeds(t):
    """A history that tumbles the vehicle: each rotor its own sinusoid around hover."""
    base = 361.0866
    return np.array([base * (1.0 + 0.25 * math.sin(2.0 * math.pi * f * t + ph))
                     for f, ph in ((1.3, 0.0), (0.7, 1.0), (1.9, 2.0), (1.1, 3.0))])


def rk4(f, x, t, h):
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def test_rigid_body_matches_rotorpy(ours):
    env = dyn.default_env()
    u = np.zeros(4)

    def f_ours(t, x):
        x = x.copy()
        x[dyn.X_OMEGA:dyn.X_OMEGA + 4] = rotor_speeds(t)
        xd = ours.derivative(x, u, env, record=False)
        xd[dyn.X_OMEGA:dyn.X_OMEGA + 4] = 0.0          # the speeds are prescribed
        return xd

    quad = rotorpy_vehicle(ours)

    def f_rotorpy(t, s):
        s = s.copy()
        s[16:20] = rotor_speeds(t)
        sd = quad._s_dot_fn(t, s, rotor_speeds(t))
        sd[16:20] = 0.0
        return sd

    q0 = np.array([0.95, 0.1, -0.2, 0.2])
    q0 /= np.linalg.norm(q0)
    x = make_state(p_ned=(1.0, -2.0, -30.0), v_ned=(2.0, -1.0, 0.5), q_ned_b=q0,
                   w_b=(0.5, -0.3, 0.2), omega=rotor_speeds(0.0))
    R0 = T_FLIP @ dyn.dcm_from_quat(*q0) @ T_FLIP
    s = np.zeros(20)
    s[0:3] = T_FLIP @ x[dyn.X_P:dyn.X_P + 3]
    s[3:6] = T_FLIP @ x[dyn.X_V:dyn.X_V + 3]
    s[6:10] = Rotation.from_matrix(R0).as_quat()
    s[10:13] = T_FLIP @ x[dyn.X_W:dyn.X_W + 3]
    s[16:20] = rotor_speeds(0.0)

    n = int(round(DURATION_S / DT))
    worst_p = worst_angle = 0.0
    for k in range(n):
        t = k * DT
        x = rk4(f_ours, x, t, DT)
        x[dyn.X_Q:dyn.X_Q + 4] /= np.linalg.norm(x[dyn.X_Q:dyn.X_Q + 4])
        s = rk4(f_rotorpy, s, t, DT)
        s[6:10] /= np.linalg.norm(s[6:10])
        p_theirs = T_FLIP @ s[0:3]
        R_theirs = T_FLIP @ Rotation.from_quat(s[6:10]).as_matrix() @ T_FLIP
        R_ours = dyn.dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
        worst_p = max(worst_p, float(np.linalg.norm(x[dyn.X_P:dyn.X_P + 3] - p_theirs)))
        cos = 0.5 * (np.trace(R_ours.T @ R_theirs) - 1.0)
        rot_err = R_ours.T @ R_theirs - R_theirs.T @ R_ours     # 2 sin(angle) [axis]x
        worst_angle = max(worst_angle, float(math.atan2(
            0.5 * np.linalg.norm([rot_err[2, 1], rot_err[0, 2], rot_err[1, 0]]), cos)))
    # The vehicle really tumbled and travelled, so the comparison covers all of R.
    assert np.linalg.norm(x[dyn.X_W:dyn.X_W + 3]) > 1.0
    print(f"RotorPy cross-check over {DURATION_S:g} s: max |Δp| {worst_p:.2e} m, "
          f"max attitude difference {worst_angle:.2e} rad")
    # Same equations, same RK4 and step, different frames and formulas.  Besides
    # round-off, the one difference is the attitude matrix at RK4's intermediate stages,
    # where |q| is 1 + O((h|ω|)^2): scipy normalises q, our homogeneous form scales
    # with |q|^2.  The thrust direction is exact either way, but the force's magnitude
    # differs at the 1e-7 level within a stage, and most of that cancels over a step.
    # The bound is 1e-9 m and 1e-9 rad, the cross-check's target.
    assert worst_p < 1e-9 and worst_angle < 1e-9
