"""The ground contact's penetration at a 3 m/s touchdown, between the samples too
(docs/model.md §9: "at most 1 mm penetration at a 3 m/s touchdown").

Level touchdown, four legs at once: m ẍ = m g − 4 c_g ẋ − 4 k_g x (x down, from the
touching gear), x(0) = 0, ẋ(0) = v₀ = 3 m/s, the vehicle file's m = 1 kg,
k_g = 3.1e5 N/m, c_g = 550 N s/m: ω_n = √(4k_g/m) = 1113.6 rad/s, ζ = 4c_g /
(2 m ω_n) = 0.9878 (under-damped), ω_d = ω_n √(1 − ζ²) = 173.5 rad/s.  The peak
is where ẋ = 0, t* = 0.90 ms: x_max = 0.9992 mm when the rotors carry the weight
(g cancelled), 1.0013 mm with the motors off (gravity adds 2 µm in the 0.9 ms).
So "at most 1 mm" holds when the rotors carry the weight and is exceeded by
1.3 µm (0.13 %) with the motors off.  The simulated peak, sampled every 10 µs
(a hundred samples per 1 ms physics step, each step with the model's own
contact substeps), matches the closed form; samples 1 ms apart see less (the
issue logged 0.884 mm at 1 ms).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.model import default_env, make_state
from sitl.model import dynamics as dyn

V0 = 3.0


def closed_form_peak(m: float, k: float, c: float, g: float, v0: float) -> tuple[float, float]:
    """(t*, x_max) of m ẍ = m g − c ẋ − k x, x(0) = 0, ẋ(0) = v0 (under-damped)."""
    wn = math.sqrt(k / m)
    zeta = c / (2.0 * math.sqrt(k * m))
    sigma, wd = zeta * wn, wn * math.sqrt(1.0 - zeta * zeta)
    xs = m * g / k                                   # static deflection
    a, b = -xs, (v0 - sigma * xs) / wd               # x = xs + e^{−σt}(a cos + b sin)

    def xdot(t):
        e = math.exp(-sigma * t)
        return e * ((-sigma * a + wd * b) * math.cos(wd * t) + (-sigma * b - wd * a)
                    * math.sin(wd * t))

    lo, hi = 0.0, math.pi / wd                       # ẋ > 0 at 0, < 0 by half a period
    for _ in range(200):                             # bisection to machine precision
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if xdot(mid) > 0 else (lo, mid)
    t = 0.5 * (lo + hi)
    x = xs + math.exp(-sigma * t) * (a * math.cos(wd * t) + b * math.sin(wd * t))
    return t, x


def test_closed_form_peak_of_the_vehicle_files_legs(model):
    c = model.c
    n = c.gear.shape[0]
    K, C = n * c.k_ground, n * c.c_ground
    t_hover, x_hover = closed_form_peak(c.mass, K, C, 0.0, V0)
    t_off, x_off = closed_form_peak(c.mass, K, C, c.g, V0)
    print(f"\n3 m/s touchdown: peak {x_hover * 1e3:.4f} mm at {t_hover * 1e3:.3f} ms (rotors "
          f"carry the weight), {x_off * 1e3:.4f} mm (motors off)")
    assert x_hover <= 1.0e-3                        # the stated bound, thrust = weight
    assert 1.0e-3 < x_off < 1.0e-3 * 1.002          # 0.13 % over it with the motors off
    assert x_off - x_hover <= 2 * c.mass * c.g / K + 1e-12


def test_simulated_peak_between_samples_matches_the_closed_form(model):
    c = model.c
    env = default_env(ground_z=0.0)
    depth = float(np.max(c.gear[:, 2]))              # gear 0.1 m below the CoM
    # start 0.1 mm above the ground, falling at v0 (the 0.1 mm free fall adds 0.3 µm/s)
    x = make_state(p_ned=(0.0, 0.0, -depth - 1e-4), v_ned=(0.0, 0.0, V0))
    dt_fine = 1e-5
    pen, pen_1ms = [], []
    for i in range(300):                             # 3 ms: past the peak at 0.9 ms
        x = model.step(x, np.zeros(4), env, dt_fine)
        pen.append(x[dyn.X_P + 2] + depth)
        if (i + 1) % 100 == 0:
            pen_1ms.append(pen[-1])
    peak = max(pen)
    _, x_off = closed_form_peak(c.mass, c.gear.shape[0] * c.k_ground,
                                c.gear.shape[0] * c.c_ground, c.g, V0)
    print(f"\nsimulated peak {peak * 1e3:.4f} mm (10 us samples), closed form "
          f"{x_off * 1e3:.4f} mm; 1 ms samples of the same run: {max(pen_1ms) * 1e3:.4f} mm")
    # RK4 at 10 us on ω_n = 1114 rad/s: (ω_n Δt)^4 / 120 ≈ 1e-9 relative per step; the
    # touchdown falls between two steps (≤ 10 us of 3 m/s = 30 µm of onset timing, of
    # which the peak keeps a fraction): 0.5 % covers both
    assert peak == pytest.approx(x_off, rel=5e-3)
    assert max(pen_1ms) <= peak
