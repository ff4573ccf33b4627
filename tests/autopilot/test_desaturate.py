"""The mixer's attitude priority (QS_MIX_PRIO = 1): autopilot.control.desaturate."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.control import desaturate

V_BUS = 11.1
YAW = np.array([1.0, -1.0, 1.0, -1.0])


def _parts(u):
    d = u - np.mean(u)
    yaw = YAW * (d @ YAW) / 4.0
    return np.mean(u), d - yaw, yaw


def test_a_command_within_the_bus_is_unchanged():
    u = np.array([3.0, 4.5, 6.0, 11.1])
    assert np.array_equal(desaturate(u, V_BUS), u)


def test_the_collective_gives_way_and_the_differential_is_kept():
    # the catch after a gap: all four above V_bus, a roll and pitch differential of 4 V
    u = np.array([16.0, 14.0, 12.0, 14.0])
    out = desaturate(u, V_BUS)
    assert out.max() == pytest.approx(V_BUS) and out.min() >= 0.0
    # clipping each motor would give four equal voltages: no attitude control at all
    assert np.ptp(np.clip(u, 0.0, V_BUS)) == 0.0
    np.testing.assert_allclose(out - out.mean(), u - u.mean(), atol=1e-12)


def test_yaw_gives_way_before_roll_and_pitch():
    rp = np.array([4.0, 0.0, -4.0, 0.0])              # pitch: 8 V across
    yaw = 4.0 * YAW                                   # with it 12 V across > V_bus
    out = desaturate(6.0 + rp + yaw, V_BUS)
    _, out_rp, out_yaw = _parts(out)
    np.testing.assert_allclose(out_rp, rp, atol=1e-6)  # pitch kept whole
    assert 0.0 < np.abs(out_yaw).max() < 4.0           # yaw shrunk, not removed
    # the yaw fraction is the largest that fits, to the bisection's 2^-30
    assert np.ptp(out) == pytest.approx(V_BUS, abs=1e-6)


def test_roll_and_pitch_are_scaled_together_when_they_alone_do_not_fit():
    rp = np.array([8.0, 3.0, -8.0, -3.0])             # 16 V across
    out = desaturate(6.0 + rp + 1.0 * YAW, V_BUS)
    _, out_rp, out_yaw = _parts(out)
    assert np.abs(out_yaw).max() < 1e-12
    np.testing.assert_allclose(out_rp, rp * V_BUS / 16.0, atol=1e-9)  # the same direction
    assert out.min() == pytest.approx(0.0, abs=1e-9) and out.max() == pytest.approx(V_BUS)
