"""The design's Jacobians are exact (docs/model.md §8): converged rotor solves, no warm state.

At three working points off the design grid the central differences of
``linearize`` (step 1e-6 relative) match a Richardson-extrapolated reference to
1e-5 relative, above a noise floor derived from the rotor solve's round-off.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autopilot.linearize import (C_OMEGA, C_V, C_W, N_CTRL, N_INPUT, controller_derivative,
                                 design_env, exact_constants, linearize, working_point)
from sitl.model import Model
from sitl.model.rotor import EXACT_WIDTH_ULPS

EPS = np.finfo(float).eps
OFF_GRID = ((1.5, -0.5), (2.5, 0.5), (4.0, 1.0))     # the grid is V in 0..3, Vz in -1..1
V_I_MAX = 4.0        # m/s: induced velocity at these points (hover v_h = 3.76 m/s)


@pytest.fixture(scope="module")
def model():
    return Model()


def richardson_reference(model, trim, env, h0=1e-3):
    """(A, B) by central differences at steps h and h/2, Richardson-extrapolated: O(h^4)."""
    c = exact_constants(model)
    x0, u0 = working_point(trim)

    def jac(fun, z0, n):
        out = np.empty((N_CTRL, n))
        for k in range(n):
            h = h0 * max(1.0, abs(z0[k]))
            d = []
            for step in (h, 0.5 * h):
                zp, zm = z0.copy(), z0.copy()
                zp[k] += step
                zm[k] -= step
                d.append((fun(zp) - fun(zm)) / (2.0 * step))
            out[:, k] = (4.0 * d[1] - d[0]) / 3.0
        return out

    A = jac(lambda x: controller_derivative(model, x, u0, env, c), x0, N_CTRL)
    B = jac(lambda u: controller_derivative(model, x0, u, env, c), u0, N_INPUT)
    return A, B


def noise_floor(model, trim, V, Vz):
    """Per-row evaluation noise of ẋ (the numerator of a difference quotient).

    Each exact thrust solve ends in a bracket of EXACT_WIDTH_ULPS ulp of T0 (T0 <= 2T at
    these points), so δT <= 8 eps T per rotor, 4 rotors.  It reaches the rows through
    1/m (v̇), a lever arm l doubled for the hub spring and the tilt (ẇ) and
    ∂Q/∂T = (V_c + 2κ v_i)/Ω, |V_c| <= V + |Vz|, over I_w (Ω̇, plus the ẇ_z coupling of
    E2).  The angle and position rows (Eq. 3, ṗ = v) involve no solve: round-off only.
    """
    c = model.c
    t_max = float(np.max(trim.thrust_N))
    l = float(np.max(np.linalg.norm(c.rotor_pos[:, :2], axis=1)))
    jzz_b = c.Jzz - 4.0 * c.I_w
    sens = np.zeros(N_CTRL)
    sens[C_W:C_W + 3] = [2.0 * l / c.Jxx, 2.0 * l / c.Jyy, 2.0 * l / jzz_b]
    sens[C_OMEGA:C_OMEGA + 4] = ((V + abs(Vz) + 2.0 * c.kappa * V_I_MAX)
                                 / (float(np.min(trim.omega_rad_s)) * c.I_w) + sens[C_W + 2])
    sens[C_V:C_V + 3] = 1.0 / c.mass
    return 4.0 * EXACT_WIDTH_ULPS * 2.0 * EPS * t_max * sens


@pytest.mark.parametrize("V, Vz", OFF_GRID)
def test_jacobians_match_a_richardson_reference(model, V, Vz):
    env = design_env()
    trim = model.trim_flight(V, Vz)
    lin = linearize(model, trim, env)
    A_ref, B_ref = richardson_reference(model, trim, env)
    x0, u0 = working_point(trim)
    floor = noise_floor(model, trim, V, Vz)
    shares, max_ratio = [], [0.0]
    for J, J_ref, z0 in ((lin.A, A_ref, x0), (lin.B, B_ref, u0)):
        h = 1e-6 * np.maximum(1.0, np.abs(z0))            # linearize's steps
        # 1e-5 relative (the design's requirement), plus the noise of the two
        # evaluations over 2h (factor 2 margin: δf/h), plus 1e-12 absolute for the
        # rows with no rotor solve.  The reference's own error: truncation O(h0^4) and
        # noise/1e-3, both below 1e-7 relative.
        tol = 1e-5 * np.abs(J_ref) + 2.0 * floor[:, None] / h[None, :] + 1e-12
        err = np.abs(J - J_ref)
        max_ratio[0] = max(max_ratio[0], float(np.max(err / tol)))
        assert np.all(err <= tol), (np.unravel_index(np.argmax(err / tol), err.shape),
                                    float(np.max(err / tol)))
        # Entries whose tolerance is the 1e-5 term itself (floor below it): the share
        # of the matrix held to 1e-5 relative.
        at_1e5 = 2.0 * floor[:, None] / h[None, :] + 1e-12 <= 1e-5 * np.abs(J_ref)
        shares.append(at_1e5.sum() / max(1, np.count_nonzero(np.abs(J_ref) > 1e-12)))
    print(f"V = {V}, Vz = {Vz}: max err/tol {max_ratio[0]:.3f}; share of the nonzero "
          f"entries held to 1e-5 relative: A {shares[0]:.2f}, B {shares[1]:.2f}")
    assert shares[0] >= 0.5 and shares[1] >= 0.5

def test_jacobians_do_not_depend_on_the_warm_state(model):
    env = design_env()
    trim = model.trim_flight(2.5, 0.5)
    results = []
    for warm in (trim.thrust_N, 0.5 * trim.thrust_N, np.full(4, 7.0), np.zeros(4)):
        model.warm[:] = warm
        lin = linearize(model, trim, env)
        results.append((lin.A, lin.B))
    for A, B in results[1:]:
        assert np.array_equal(A, results[0][0]) and np.array_equal(B, results[0][1])


def test_a_changed_linearization_invalidates_the_design_cache(monkeypatch, tmp_path):
    """The cache key hashes the linearization's and the rotor solver's sources."""
    import shutil

    import autopilot.linearize
    import sitl.model.rotor
    from autopilot import schedule
    names = {p.name for p in schedule.code_sources()}
    assert {"linearize.py", "lqr.py", "schedule.py", "rotor.py", "dynamics.py",
            "model.py", "vehicle.py"} <= names
    vehicle = Model().vehicle
    from autopilot.lqr import DesignWeights
    key = schedule.cache_key(vehicle, "extended", DesignWeights(), (0.0,), (0.0,))
    for module in (autopilot.linearize, sitl.model.rotor):
        edited = tmp_path / module.__name__ / Path(module.__file__).name
        edited.parent.mkdir()
        shutil.copy(module.__file__, edited)
        edited.write_text(edited.read_text() + "\n# edited\n")
        real = schedule.code_sources()
        monkeypatch.setattr(schedule, "code_sources", lambda: [
            edited if p.name == edited.name else p for p in real])
        schedule.code_version.cache_clear()
        assert schedule.cache_key(vehicle, "extended", DesignWeights(), (0.0,), (0.0,)) != key
        monkeypatch.undo()
        schedule.code_version.cache_clear()
