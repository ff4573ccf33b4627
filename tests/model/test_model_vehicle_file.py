"""The vehicle file: every bad key is a ConfigError naming the key and the file (docs/architecture.md, Config).

Each case copies the default ``sitl/vehicles/zawiski2014.yaml`` with one change.
"""

from __future__ import annotations

import re

import pytest

from sitl.model import DEFAULT_VEHICLE, ConfigError, Model, load_vehicle

DEFAULT_TEXT = DEFAULT_VEHICLE.read_text()


def _variant(tmp_path, old, new, name="vehicle.yaml"):
    assert DEFAULT_TEXT.count(old) == 1, old
    path = tmp_path / name
    path.write_text(DEFAULT_TEXT.replace(old, new))
    return path


def _error(path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    assert str(path) in str(info.value)
    assert info.value.source == str(path)
    return info.value


def test_default_vehicle_loads():
    vehicle = load_vehicle()
    assert vehicle.name == "zawiski2014"
    assert vehicle.body.mass_kg == 1.0 and vehicle.rotor.radius_m == 0.15
    assert vehicle.ground.stiffness_N_m == 3.1e5 and vehicle.model.variant == "extended"
    assert load_vehicle(DEFAULT_VEHICLE).digest == vehicle.digest != ""


def test_unknown_key(tmp_path):
    path = _variant(tmp_path, "  mass_kg: 1.0 ", "  colour: red\n  mass_kg: 1.0 ")
    err = _error(path)
    assert err.key == "body.colour"
    assert "body.colour" in str(err) and "unknown key" in str(err) and "mass_kg" in str(err)


def test_misspelled_key_is_not_ignored(tmp_path):
    """A misspelled key must be an error, never a silent default. """
    path = _variant(tmp_path, "  substeps: 10", "  sub_steps: 10")
    assert _error(path).key == "ground.sub_steps"


def test_unknown_section(tmp_path):
    path = _variant(tmp_path, "environment:\n", "enviroment:\n")
    err = _error(path)
    assert err.key == "enviroment" and "unknown key" in str(err)


def test_out_of_range_value(tmp_path):
    path = _variant(tmp_path, "  mass_kg: 1.0 ", "  mass_kg: -1.0 ")
    err = _error(path)
    assert err.key == "body.mass_kg"
    message = str(err)
    assert "-1.0" in message and "outside the allowed range" in message and "kg" in message
    assert "(0, 1000]" in message                       # the range, lower bound open


def test_out_of_range_vector_entry(tmp_path):
    path = _variant(tmp_path, "[0.0175, 0.0175, 0.0300]", "[0.0175, -0.0175, 0.0300]")
    assert _error(path).key == "body.inertia_kg_m2[1]"


def test_wrong_type(tmp_path):
    path = _variant(tmp_path, "  blades: 2 ", "  blades: two ")
    err = _error(path)
    assert err.key == "rotor.blades"
    assert "expected a number" in str(err) and "'two'" in str(err)


def test_wrong_type_flag_and_choice(tmp_path):
    err = _error(_variant(tmp_path, "  regenerative: false", "  regenerative: 0", "a.yaml"))
    assert err.key == "esc.regenerative" and "true or false" in str(err)
    err = _error(_variant(tmp_path, "  variant: extended ", "  variant: detailed ", "b.yaml"))
    assert err.key == "model.variant" and "'detailed'" in str(err)


def test_wrong_length(tmp_path):
    path = _variant(tmp_path, "[0.03, 0.03, 0.06]", "[0.03, 0.06]")
    err = _error(path)
    assert err.key == "body.drag_area_m2" and "3 numbers" in str(err)


def test_yaml_exponent_without_sign_is_explained(tmp_path):
    """YAML 1.1 reads 3.1e5 as text; the error says how to write it."""
    path = _variant(tmp_path, "  stiffness_N_m: 3.1e+5", "  stiffness_N_m: 3.1e5")
    err = _error(path)
    assert err.key == "ground.stiffness_N_m" and "3.1e+5" in str(err)


def test_missing_required_value(tmp_path):
    line = next(l for l in DEFAULT_TEXT.splitlines(keepends=True) if l.startswith("  radius_m:"))
    path = _variant(tmp_path, line, "")
    err = _error(path)
    assert err.key == "rotor.radius_m" and "missing required value" in str(err)


def test_missing_required_section(tmp_path):
    start = DEFAULT_TEXT.index("esc:\n")
    end = DEFAULT_TEXT.index("battery:")
    path = _variant(tmp_path, DEFAULT_TEXT[start:end], "")
    err = _error(path)
    assert err.key == "esc" and "missing required section" in str(err)


def test_malformed_yaml(tmp_path):
    path = _variant(tmp_path, "  mass_kg: 1.0 ", "  mass_kg: [1.0 ")
    err = _error(path)
    assert err.key == "<yaml>" and "not valid YAML" in str(err)
    assert re.search(r"line \d+", str(err))              # where in the file


def test_unreadable_file(tmp_path):
    err = _error(tmp_path / "does_not_exist.yaml")
    assert err.key == "<file>" and "cannot read" in str(err)


def test_model_reports_the_same_error(tmp_path):
    path = _variant(tmp_path, "  hinge_offset_ratio: 0.05", "  hinge_offset_ratio: 0.5")
    with pytest.raises(ConfigError, match=r"rotor\.hinge_offset_ratio.*outside the allowed range"):
        Model(path)


def test_consistency_checks(tmp_path):
    """Cross-field rules: one OCV per SoC breakpoint."""
    path = _variant(tmp_path, "3.97, 4.06, 4.20]", "3.97, 4.06]")
    err = _error(path)
    assert err.key == "battery.cell_ocv_V" and "11 voltages for 12 breakpoints" in str(err)
