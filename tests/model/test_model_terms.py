"""Model terms as switches in the vehicle file (docs/model.md §2 variants).

Each term (rotor momentum, thrust model, flapping, H force, body drag, battery sag,
ground contact) is a switch of the vehicle file's ``model`` section; ``extended``,
``no_gyro`` and ``simple_thrust`` are named presets of them.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sitl.model import (DEFAULT_VEHICLE, PRESETS, ConfigError, Model, ModelTerms, load_vehicle,
                        make_state)
from sitl.model import dynamics as dyn
from sitl.model.powertrain import bus_voltage, open_circuit_voltage
from sitl.model.rotor import rotor_loads

REPO = Path(__file__).resolve().parents[2]


def vehicle_file(tmp_path: Path, name: str = "v.yaml", **model) -> Path:
    data = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    data["model"].update(model)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


STATES = [
    make_state(v_ned=(3.0, -1.0, 0.5), q_ned_b=(0.99, 0.05, -0.08, 0.1), w_b=(0.4, -0.3, 0.2),
               omega=(350.0, 362.0, 371.0, 340.0)),
    make_state(v_ned=(-8.0, 4.0, 6.0), q_ned_b=(0.3, 0.9, 0.1, 0.2), w_b=(3.0, -4.0, 2.0),
               omega=(15.0, 0.0, 120.0, 800.0)),
]
U = np.array([4.5, 4.4, 4.6, 4.3])


def test_presets_are_the_named_variants():
    for name in ("extended", "no_gyro", "simple_thrust"):
        assert Model(variant=name).terms == PRESETS[name]
    assert PRESETS["extended"] == ModelTerms()


@pytest.mark.parametrize("preset, switches", [
    ("no_gyro", {"rotor_momentum": False}),
    ("simple_thrust", {"rotor_momentum": False, "thrust_model": "quadratic", "flapping": False,
                       "h_force": False}),
])
def test_a_preset_equals_its_switches(tmp_path, preset, switches):
    by_preset = Model(variant=preset)
    by_switches = Model(vehicle_file(tmp_path, **switches))
    assert by_switches.terms == by_preset.terms
    for x in STATES:
        a = by_preset.derivative(x, U)
        b = by_switches.derivative(x, U)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("switches, key", [
    ({"thrust_model": "quadratic"}, "model.flapping"),        # extended keeps flapping on
    ({"thrust_model": "quadratic", "flapping": False}, "model.h_force"),
    ({"variant": "simple_thrust", "h_force": True}, "model.h_force"),
    ({"k_T_N_s2": 2e-5}, "model.k_T_N_s2"),                  # k_T with the BET rotor
    ({"variant": "no_gyro", "k_Q_N_m_s2": 3e-7}, "model.k_Q_N_m_s2"),
])
def test_an_invalid_combination_is_an_error_that_names_it(tmp_path, switches, key):
    with pytest.raises(ConfigError) as err:
        load_vehicle(vehicle_file(tmp_path, **switches))
    assert err.value.key == key
    assert "thrust_model" in str(err.value)


def test_a_cli_preset_cannot_hide_an_invalid_combination(tmp_path):
    path = vehicle_file(tmp_path, h_force=True)          # fine with the file's extended
    Model(path)
    with pytest.raises(ConfigError, match="h_force"):
        Model(path, variant="simple_thrust")


# Trims over switch combinations: each exists (docs/model.md §8 acceptance max|ẋ| < 1e-9).
COMBINATIONS = {
    "extended": {},
    "no flapping": {"flapping": False},
    "no H force": {"h_force": False},
    "no body drag": {"body_drag": False},
    "no rotor momentum": {"rotor_momentum": False},
    "flapping only": {"h_force": False, "body_drag": False},
    "quadratic with gyroscopics": {"thrust_model": "quadratic", "flapping": False,
                                   "h_force": False},
    "quadratic, given k": {"thrust_model": "quadratic", "flapping": False, "h_force": False,
                           "k_T_N_s2": 2.0e-5, "k_Q_N_m_s2": 3.2e-7},
    "no sag, no ground": {"battery_sag": False, "ground_contact": False},
}


@pytest.fixture(scope="module")
def combination_models(tmp_path_factory):
    d = tmp_path_factory.mktemp("terms")
    return {name: Model(vehicle_file(d, f"{k}.yaml", **sw))
            for k, (name, sw) in enumerate(COMBINATIONS.items())}


@pytest.mark.parametrize("name", list(COMBINATIONS))
@pytest.mark.parametrize("speed, climb", [(0.0, 0.0), (3.0, 0.0), (2.0, 1.0)])
def test_trims_exist_for_switch_combinations(combination_models, name, speed, climb):
    model = combination_models[name]
    trim = model.trim_flight(speed, climb)
    assert trim.residual < 1e-9
    assert trim.terms == model.terms_in_force()
    assert {k: trim.terms[k] for k in ("rotor_momentum", "thrust_model", "flapping", "h_force",
                                       "body_drag", "battery_sag", "ground_contact")} \
        == {k: v for k, v in model.terms.as_dict().items() if not k.startswith("k_")}
    if model.terms.thrust_model == "quadratic":       # the coefficients in use, not 0
        assert trim.terms["k_T_N_s2"] == model.k_T > 0.0



def test_switched_off_drag_terms_need_less_pitch(combination_models):
    """At 3 m/s every drag term the trim must tilt against (H force, body drag, the
    disk's flapping tilt back) asks for more nose-down pitch: switched off, less."""
    pitch = {n: combination_models[n].trim_flight(3.0).pitch_rad
             for n in ("extended", "no flapping", "no H force", "no body drag")}
    assert pitch["extended"] < 0.0
    for name in ("no flapping", "no H force", "no body drag"):
        assert pitch["extended"] < pitch[name] < 0.0, pitch


def test_quadratic_coefficients_given_or_matched(combination_models):
    given = combination_models["quadratic, given k"]
    assert given.k_T == 2.0e-5 and given.k_Q == 3.2e-7
    hover = given.trim_hover()
    c = given.c
    # T = k_T Ω² = m g / 4 exactly (the quadratic hover trim is closed form)
    assert math.isclose(hover.omega_rad_s[0], math.sqrt(c.mass * c.g / 4.0 / 2.0e-5),
                        rel_tol=1e-15)
    matched = combination_models["quadratic with gyroscopics"]
    # matched at hover to the BET rotor (docs/model.md §2: k_T = 1.881e-5, k_Q = 3.030e-7)
    assert abs(matched.k_T - 1.881e-5) <= 0.5e-8 and abs(matched.k_Q - 3.030e-7) <= 0.5e-10


def test_each_switch_acts_in_the_kernel(combination_models):
    ext = combination_models["extended"]
    # body drag: rotors stopped (no rotor loads at Ω = 0) in 10 m/s of air
    x = make_state(v_ned=(10.0, 0.0, 0.0))
    assert ext.derivative(x, np.zeros(4))[dyn.X_V] < -1.0
    assert combination_models["no body drag"].derivative(x, np.zeros(4))[dyn.X_V] == 0.0
    # flapping: no hub moment in 5 m/s forward flight at hover rotor speed
    nf = combination_models["no flapping"]
    out = rotor_loads(nf.c, -1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 361.0, 1.225, 2.45)
    assert out[3] == 0.0 and out[4] == 0.0                  # M_hub = 0
    out_h = rotor_loads(combination_models["no H force"].c, -1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                        361.0, 1.225, 2.45)
    out_e = rotor_loads(ext.c, -1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 361.0, 1.225, 2.45)
    # without H the in-plane force is the tilted thrust alone: F_x = T t_x/|n|, smaller drag
    assert out_e[0] < out_h[0] < 0.0
    # battery sag off: the bus sits at the open-circuit voltage whatever the load
    ns = combination_models["no sag, no ground"]
    assert bus_voltage(ns.c, 0.35, 500.0) == open_circuit_voltage(ns.c, 0.35)
    assert bus_voltage(ext.c, 0.35, 500.0) < open_circuit_voltage(ext.c, 0.35)
    # ground contact off: a vehicle 5 cm into the ground feels nothing from it
    x = make_state(p_ned=(0.0, 0.0, -0.05))
    env = dyn.default_env(ground_z=0.0)
    assert ns.derivative(x, np.zeros(4), env)[dyn.X_V + 2] == pytest.approx(ns.c.g, abs=0.0)
    assert ext.derivative(x, np.zeros(4), env)[dyn.X_V + 2] < -100.0


def test_trim_json_reports_the_switches_in_force(tmp_path):
    path = vehicle_file(tmp_path, h_force=False, battery_sag=False)
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "trim", "--json",
                          "--vehicle", str(path)], capture_output=True, text=True, check=True,
                         cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=300)
    terms = json.loads(out.stdout)["terms"]
    assert terms == {**ModelTerms().as_dict(), "h_force": False, "battery_sag": False}
