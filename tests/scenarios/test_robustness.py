"""The scenarios that are not the paper's: turbulence and model mismatch.

The analysis functions are checked on systems whose answer is known; the wind on
the scenario's settings against MIL-F-8785C's σ; the flights are shortened
(``hover_s``, ``leg_m``) so the file stays within a minute of CPU.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_tools.scenarios import robustness as rb


def test_damping_ratio_of_a_known_second_order_system():
    wn, zeta = 2.0, 0.3
    A = np.array([[0.0, 1.0], [-wn ** 2, -2.0 * zeta * wn]])
    assert rb.damping_ratio(A) == pytest.approx(zeta, rel=1e-12)
    assert rb.damping_ratio(np.diag([-1.0, -5.0])) == pytest.approx(1.0)
    assert rb.damping_ratio(np.array([[0.0, 1.0], [4.0, 0.0]])) == pytest.approx(-1.0)  # ±2
    with pytest.raises(ValueError, match="zero eigenvalue"):
        rb.damping_ratio(np.zeros((2, 2)))


def test_nominal_margin_is_the_designs_own_poles():
    from autopilot.schedule import design_schedule
    s = design_schedule(None)
    i, j = rb._hover_index(s)
    for mode in ("hold", "hover"):
        poles = s.poles[mode][i, j]
        expected = float(np.min(-poles.real / np.abs(poles)))
        got = rb.closed_loop_damping(s.A[i, j], s.B[i, j], s.K[mode][i, j], mode)
        assert got == pytest.approx(expected, abs=1e-9)
        assert 0.0 < got < 1.0
    with pytest.raises(ValueError, match="needs"):
        rb.closed_loop_damping(s.A[i, j], s.B[i, j], s.K["hover"][i, j], "hold")


def test_mismatched_vehicle_files_differ_and_move_the_margin(tmp_path):
    from sitl.model import load_vehicle
    nominal = load_vehicle(None)
    heavy = load_vehicle(rb.scaled_vehicle(("body", "mass_kg"), 1.2, tmp_path / "m.yaml"))
    light = load_vehicle(rb.scaled_vehicle(("body", "inertia_kg_m2"), 0.8, tmp_path / "j.yaml"))
    kv = load_vehicle(rb.scaled_vehicle(("motor", "kv_rad_s_V"), 0.9, tmp_path / "k.yaml"))
    assert heavy.body.mass_kg == pytest.approx(1.2 * nominal.body.mass_kg)
    assert np.allclose(light.body.inertia_kg_m2, 0.8 * np.asarray(nominal.body.inertia_kg_m2))
    assert kv.motor.kv_rad_s_V == pytest.approx(0.9 * nominal.motor.kv_rad_s_V)
    assert light.body.mass_kg == nominal.body.mass_kg
    z_nom = rb.hover_margins(None)
    z_light = rb.hover_margins(tmp_path / "j.yaml")
    assert abs(z_light["hold"] - z_nom["hold"]) > 1e-3     # the true plant is not the design's


def test_longest_run_and_cross_track():
    t = np.arange(10) * 0.004
    flags = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 1], bool)
    assert rb.longest_run_s(flags, t) == pytest.approx(3 * 0.004)
    assert rb.longest_run_s(np.zeros(10, bool), t) == 0.0
    d = rb.cross_track(np.array([5.0, 25.0, 10.0]), np.array([1.0, 0.0, -2.0]),
                       ((0.0, 0.0), (20.0, 0.0), (0.0, 0.0)))
    assert d == pytest.approx([1.0, 5.0, 2.0])


def test_moderate_turbulence_has_the_dryden_sigma():
    """The scenario's wind, stepped on its own for 6 h at the hover's height and airspeed: the
    RMS of each component within 3 standard deviations of the 8785C σ (the exact
    discretisation keeps σ at any step, so a 0.1 s step serves)."""
    from sitl.wind import WindModel, dryden_parameters
    assert rb.W20_MODERATE_M_S == pytest.approx(15.43, abs=0.01)      # 30 kn
    dt, duration = 0.1, 6 * 3600.0
    wind = WindModel(np.random.default_rng(3), dt)
    wind.set_steady(rb.MEAN_WIND_M_S, rb.MEAN_WIND_FROM_DEG)
    wind.set_turbulence(rb.W20_MODERATE_M_S)
    w = np.array([wind.update(k * dt, rb.ALT_M, (0.0, 0.0, 0.0))
                  for k in range(int(duration / dt))])
    w -= (0.0, rb.MEAN_WIND_M_S, 0.0)            # from the west: the mean blows east
    dp = dryden_parameters(rb.ALT_M, rb.W20_MODERATE_M_S)
    for series, sigma, L, transverse in ((w[:, 1], dp.sigma_u_m_s, dp.L_u_m, False),
                                         (-w[:, 0], dp.sigma_v_m_s, dp.L_v_m, True),
                                         (w[:, 2], dp.sigma_w_m_s, dp.L_w_m, True)):
        tol = rb.sigma_tolerance(sigma, L, rb.MEAN_WIND_M_S, duration, transverse)
        assert tol < 0.06 * sigma
        assert np.sqrt(np.mean(series ** 2)) == pytest.approx(sigma, abs=tol)


@pytest.mark.slow
def test_turbulence_scenario_short(tmp_path):
    r = rb.turbulence(tmp_path, hover_s=20.0, leg_m=6.0, estimators=("truth",))
    m = r.metrics
    sigma_w = m["dryden_sigma_w_m_s"]
    # the plant flew in the turbulence asked for, not in the steady wind alone
    assert abs(m["truth: hover_wind_w_sigma_m_s"] - sigma_w) <= m["sigma_w_tolerance_m_s"]
    assert m["truth: hover_wind_w_sigma_m_s"] > 0.5 * sigma_w
    assert m["truth: hover_horizontal_rms_m"] < 0.5
    assert m["truth: mission_cross_track_rms_m"] < 1.0
    assert len(r.claims) == 3 and len(r.figures) == 2
    for fig in r.figures:
        assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_mismatch_scenario_short(tmp_path):
    """The +20 % mass plant under the nominal design, beside the nominal plant in the same
    wind: it hovers on more voltage (the plant really is heavier).  1.2 times the thrust is
    √1.2 times Ω; u = Ω/K_V + R I with I ∝ Ω², so the back-EMF part grows √1.2 times and
    the resistive part 1.2 times: the ratio lies between."""
    r = rb.mismatch(tmp_path, hover_s=6.0, leg_m=4.0, cases=("nominal", "mass +20 %"))
    m = r.metrics

    def hover_volts(run):
        ctl = np.load(tmp_path / run / "control.npy")
        hover = (ctl["t_s"] > rb.TAKEOFF_S) & (ctl["t_s"] < rb.TAKEOFF_S + 6.0)
        return np.mean([ctl[f"u{j}_V"][hover] for j in range(1, 5)])

    assert math.sqrt(1.2) - 0.01 < hover_volts("run1") / hover_volts("run0") < 1.2 + 0.01
    assert m["nominal: zeta_min_hold"] == pytest.approx(0.7508, abs=1e-3)
    assert 0.0 < m["mass +20 %: zeta_min_hold"] < 1.0
    assert m["mass +20 %: zeta_min_hold"] != pytest.approx(m["nominal: zeta_min_hold"], abs=1e-4)
    assert math.isfinite(m["mass +20 %: longest_saturation_s"])
    assert m["mass +20 %: hover_horizontal_rms_m"] < 0.5
    assert len(r.claims) == 4 and len(r.figures) == 2
    with pytest.raises(ValueError, match="unknown mismatch case"):
        rb.mismatch(tmp_path, cases=("mass +50 %",))
