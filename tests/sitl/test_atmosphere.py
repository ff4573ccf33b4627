"""ISA troposphere (docs/model.md §9): values against the standard table, inverse, hydrostatics."""

import math

import pytest

from sitl.model.atmosphere import H_ZERO_KELVIN_M, isa, pressure_altitude_m


def test_sea_level():
    T, p, rho = isa(0.0)
    assert T == 288.15
    assert p == 101325.0
    assert round(rho, 4) == 1.2250          # docs/model.md §6: 1.225 kg/m^3
    assert all(type(x) is float for x in (T, p, rho))


def test_1000_m():
    T, p, rho = isa(1000.0)
    assert T == pytest.approx(281.65, abs=1e-12)
    assert p == pytest.approx(89875.0, abs=5.0)     # ISA table: 89 875 Pa
    assert rho == pytest.approx(1.1117, abs=1e-4)


def test_5000_m():
    T, p, rho = isa(5000.0)
    assert T == pytest.approx(255.65, abs=1e-12)
    assert p == pytest.approx(54020.0, abs=5.0)     # ISA table: 54 020 Pa
    assert rho == pytest.approx(0.7361, abs=1e-4)


@pytest.mark.parametrize("h", [-400.0, 0.0, 0.5, 123.4, 1000.0, 5000.0, 11000.0, 20000.0])
def test_pressure_altitude_inverts_isa(h):
    assert pressure_altitude_m(isa(h)[1]) == pytest.approx(h, abs=1e-8)


def test_hydrostatic_balance():
    # dp/dh = -rho g0 with g0 = 287.05 * 0.0065 * 5.2559 = 9.8067 m/s^2.
    for h in (0.0, 1000.0, 5000.0):
        dh = 0.01
        dpdh = (isa(h + dh)[1] - isa(h - dh)[1]) / (2 * dh)
        assert dpdh == pytest.approx(-isa(h)[2] * 9.80665, rel=2e-5)


def test_limits():
    assert pressure_altitude_m(0.0) == pytest.approx(44330.77, abs=0.01)
    assert H_ZERO_KELVIN_M == pytest.approx(44330.77, abs=0.01)
    with pytest.raises(ValueError, match="altitude"):
        isa(44331.0)
    with pytest.raises(ValueError):
        isa(math.nan)
    with pytest.raises(ValueError, match="pressure"):
        pressure_altitude_m(-1.0)
    with pytest.raises(ValueError):
        pressure_altitude_m(math.inf)
