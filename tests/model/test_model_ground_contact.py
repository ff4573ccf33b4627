"""Ground contact: docs/model.md §9 (spring-damper legs, Coulomb friction, never pulling)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model import default_env, make_state
from sitl.model import dynamics as dyn
from sitl.model.frames import dcm_from_quat

DT = 1e-3            # s, the plant's 1 kHz physics step (substeps inside while in contact)
GEAR_DEPTH = 0.10    # m, docs/model.md §9: gear points 0.1 m below the CoM
K_LEG = 3.1e5        # N/m per leg, docs/model.md §9
MU_F = 0.5           # docs/model.md §9


@pytest.fixture
def ground_env():
    return default_env(ground_z=0.0)


def _total_energy(model, x, inertia):
    """Mechanical energy plus the energy stored in the compressed legs (½ k_g d² each)."""
    c = model.c
    v, w = x[dyn.X_V:dyn.X_V + 3], x[dyn.X_W:dyn.X_W + 3]
    R_ib = dcm_from_quat(*x[dyn.X_Q:dyn.X_Q + 4])
    depth = x[dyn.X_P + 2] + (R_ib @ c.gear.T)[2]
    spring = 0.5 * c.k_ground * np.sum(np.maximum(depth, 0.0) ** 2)
    return 0.5 * c.mass * v @ v - c.mass * c.g * x[dyn.X_P + 2] + 0.5 * w @ inertia @ w + spring


def test_gear_matches_the_spec(model):
    c = model.c
    assert np.allclose(np.abs(c.gear), [0.15, 0.15, GEAR_DEPTH]) and c.gear.shape == (4, 3)
    assert c.k_ground == K_LEG and c.mu_ground == MU_F


def test_resting_vehicle_settles_without_drift(model, ground_env, printed):
    """Gear touching, motors off: penetration m g/(4 k_g) = 7.91e−6 m, no drift.

    The legs carry the full weight.
    """
    c = model.c
    x = make_state(p_ned=(0.0, 0.0, -GEAR_DEPTH))
    for _ in range(1000):                                # 1 s
        x = model.step(x, np.zeros(4), ground_env, DT)
    penetration = x[dyn.X_P + 2] + GEAR_DEPTH
    # Each leg is a mass m/4 on k_g = 3.1e5 N/m, c_g = 550 N s/m: ω_n = √(4k_g/m) = 1.1e3
    # rad/s, ζ = 0.99, so after 1 s the transient is e^(−1.1e3): only round-off is left
    # (ε-relative).  The tolerances below are that round-off × a large margin (≥ 1e3) for
    # the contact substeps, and each is still orders below what a wrong contact law gives
    # (a missing leg: 33 % more penetration; a lateral force: drift of mm; no damping: v ~ 1e-2).
    assert penetration == pytest.approx(c.mass * c.g / (4 * K_LEG), rel=1e-3)
    printed(penetration, "7.91e-6")
    assert np.all(np.abs(x[dyn.X_P:dyn.X_P + 2]) < 1e-12)          # no horizontal drift (exact 0)
    assert np.all(np.abs(x[dyn.X_V:dyn.X_V + 3]) < 1e-9)           # at rest
    assert np.allclose(x[dyn.X_Q:dyn.X_Q + 4], (1.0, 0.0, 0.0, 0.0), atol=1e-12)
    assert np.all(np.abs(x[dyn.X_W:dyn.X_W + 3]) < 1e-12)
    force = model.aux[dyn.AUX_GROUND_FORCE:dyn.AUX_GROUND_FORCE + 3]
    # Σ k_g d = m g once at rest (above); 1e−6 relative is the ±1 µm/s residual velocity's
    # damping force c_g v / (m g) = 550 × 1e−9 / 9.81 = 6e−8, ×16 margin
    assert force[2] == pytest.approx(-c.mass * c.g, rel=1e-6) and model.aux[dyn.AUX_CONTACT] == 4
    # the accelerometer truth at rest is (0, 0, −g) (docs/model.md §9): the same force / m
    assert np.allclose(model.aux[dyn.AUX_SPECIFIC_FORCE:dyn.AUX_SPECIFIC_FORCE + 3],
                       (0.0, 0.0, -c.g), atol=1e-6)


def test_sliding_vehicle_stops_by_friction(model, ground_env):
    """Coulomb friction μ_f m g stops a 0.2 m/s slide in v²/(2 μ_f g) = 4.1 mm, and it stays put."""
    c = model.c
    x = make_state(p_ned=(0.0, 0.0, -GEAR_DEPTH + c.mass * c.g / (4 * K_LEG)),
                   v_ned=(0.2, 0.0, 0.0))
    for _ in range(300):
        x = model.step(x, np.zeros(4), ground_env, DT)
    stop = x[dyn.X_P]
    # Coulomb law v²/(2 μ g) exactly in continuous time.  The friction is regularised below
    # v_t = 0.01 m/s (sitl/model/dynamics.py _ground_contact): the last 0.01 m/s decays at
    # μ g / 0.01 = 490 s⁻¹ and adds ≤ 0.01/490 = 2e−5 m (0.5 %); 5 % is that ×10
    assert stop == pytest.approx(0.2 ** 2 / (2 * MU_F * c.g), rel=0.05)
    # stopped: μ g = 4.9 m/s² kills 1e−6 m/s within 0.2 µs; y never moves (exact 0)
    assert abs(x[dyn.X_V]) < 1e-6 and abs(x[dyn.X_P + 1]) < 1e-12
    for _ in range(300):
        x = model.step(x, np.zeros(4), ground_env, DT)
    assert abs(x[dyn.X_P] - stop) < 1e-6          # no creep: 0.3 s × 1e−6 m/s bound above ×3


@pytest.mark.parametrize("tilt_rad, v_horizontal", [(0.0, (0.0, 0.0)), (0.1, (1.0, 0.5))])
def test_drop_never_gains_energy(model, inertia, ground_env, tilt_rad, v_horizontal):
    """A drop from 0.5 m (gear 0.5 m above ground): energy, legs' springs included, never rises.

    Continuous time: dE/dt = −c_g ḋ² while the leg pushes and k_g d ḋ ≤ 0 when
    max(0, ·) cuts it off, so E cannot grow; RK4 adds at most 1e−7 J at the kinks.
    """
    c = model.c
    x = make_state(p_ned=(0.0, 0.0, -GEAR_DEPTH - 0.5), v_ned=(*v_horizontal, 0.0),
                   q_ned_b=(math.cos(tilt_rad / 2), math.sin(tilt_rad / 2), 0.0, 0.0))
    e0 = _total_energy(model, x, inertia)
    energy, height, contact, pulled = [e0], [], [], False
    for _ in range(1500):
        x = model.step(x, np.zeros(4), ground_env, DT)
        energy.append(_total_energy(model, x, inertia))
        height.append(-x[dyn.X_P + 2])
        contact.append(model.aux[dyn.AUX_CONTACT] > 0)
        pulled |= model.aux[dyn.AUX_GROUND_FORCE + 2] > 0.0
    energy = np.array(energy)
    # Continuous time: dE/dt ≤ 0 exactly.  The docstring's 1e−7 J at the kinks is a computed
    # figure, not a bound; 1e−6 J is 1e−6 of the 4.9 J drop energy, ×10 that figure.  A damper
    # of the wrong sign would add c_g v² = 550 × 3.1² W, i.e. 5 J in the first 1 ms step.
    assert np.max(np.diff(energy)) < 1e-6
    assert not pulled                                              # the ground never pulls
    first = contact.index(True)
    # CoM height when a leg touches: 0.1 m level, at most the last free-flight sample tilted
    touch_height = GEAR_DEPTH if tilt_rad == 0.0 else height[first - 1]
    rebound = max(height[first:]) - touch_height
    # ζ ≈ 1 (§9): a critically damped leg lets go at ω t = 2, when k d + c ḋ = 0, with
    # e^−2 = 0.135 of the impact speed, so the rebound is about e^−4 × 0.5 m = 9 mm.
    assert rebound < 0.05 * 0.5
    if tilt_rad == 0.0:
        assert 0.5 * math.exp(-4) * 0.5 < rebound < 1.5 * math.exp(-4) * 0.5
    assert energy[-1] < e0 - c.mass * c.g * 0.5 * 0.99             # the impact was dissipated
    # and it came to rest: 1.5 s after a 3.1 m/s impact; friction μ g = 4.9 m/s² stops the
    # 1.1 m/s slide in 0.23 s, the legs' e^(−ζ ω_n t) in ms; 1 mm/s is far below any motion
    assert np.all(np.abs(x[dyn.X_V:dyn.X_V + 3]) < 1e-3)
