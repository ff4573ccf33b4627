"""Battery failsafes on the true charge: hover, natural drain, lockstep over real UDP.

Each flight starts in the air with the charge a little above one threshold
(``soc`` of the initial state) and hovers on the truth estimator while the
battery drains at the hover power.  The true crossing time comes from the
plant's truth log (50 Hz rows, linear between them: the charge is linear in
time to 1e-9 over a row at constant hover power); the failsafe's time is the
simulated time of the frame whose control step announced it.  The plant
reports the charge exactly (NAMED_VALUE_FLOAT "BAT_SOC", 10 Hz, rounded up to
float32), so the failsafe must come after the crossing and within one report
period plus one frame of it; the test allows 1 s (the issue's requirement).
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.vehicle_api import FlightMode
from flight_procs import UdpFlight

pytestmark = pytest.mark.slow

MARGIN = 0.001          # charge above the threshold at the start: ~1.3 s of hover drain


def _fly(tmp_path, soc0: float, until_s: float, script=None):
    f = UdpFlight(tmp_path, initial_state={"position_ned_m": [0.0, 0.0, -10.0],
                                           "airborne": True, "soc": soc0},
                  start_airborne=True)
    f.cmd.set_param_override("COM_LOW_BAT_ACT", 3)
    seen = []                                  # (t_s, text, mode after the frame)
    n = [0]

    def hook(ap):
        c = ap.commander
        new = list(c.announcements)[n[0]:] if len(c.announcements) < 64 else []
        n[0] = len(c.announcements)
        for _, text in new:
            seen.append((ap.state.t_s, text, c.mode))
        if script is not None:
            script(ap, seen)

    f.run(until_s, hook)
    return f, seen


def _crossing(truth, thr: float) -> float:
    t, soc = truth["t_s"], truth["soc"]
    k = int(np.argmax(soc < thr))
    assert k > 0 and soc[k - 1] >= thr, "the run must start above the threshold"
    return float(t[k - 1] + (soc[k - 1] - thr) / (soc[k - 1] - soc[k]) * (t[k] - t[k - 1]))


def _fired(seen, words: str):
    hits = [(t, text, mode) for t, text, mode in seen if words in text]
    assert hits, f"no '{words}' announcement in {[s[1] for s in seen]}"
    return hits[0]


@pytest.mark.parametrize("level,thr,action", [("low", 0.15, FlightMode.RETURN),
                                              ("critical", 0.07, FlightMode.LAND)])
def test_battery_level_fires_within_1s_after_the_true_crossing(tmp_path, level, thr, action):
    f, seen = _fly(tmp_path, thr + MARGIN, 3.5)
    t_cross = _crossing(f.plant.truth(), thr)
    t_fire, text, mode = _fired(seen, f"battery {level}")
    print(f"{level}: crossing {t_cross:.4f} s, failsafe {t_fire:.4f} s, "
          f"latency {t_fire - t_cross:.4f} s")
    assert t_cross < t_fire <= t_cross + 1.0
    assert mode is action
    # the exact charge is announced, not a rounded percentage
    assert f"({thr * 100:.2f}%)" in text or f"({thr * 100 - 0.01:.2f}%)" in text


def test_battery_emergency_lands_even_after_the_pilot_took_over(tmp_path):
    thr = 0.05

    def pilot(ap, seen):
        # the critical level (below 7 % from the start) lands; the pilot holds instead
        if any("battery critical" in s[1] for s in seen) and \
                not any("battery emergency" in s[1] for s in seen) and \
                ap.commander.mode is FlightMode.LAND:
            ap.commander.hold()

    f, seen = _fly(tmp_path, thr + MARGIN, 3.5, pilot)
    t_cross = _crossing(f.plant.truth(), thr)
    t_fire, text, mode = _fired(seen, "battery emergency")
    print(f"emergency: crossing {t_cross:.4f} s, failsafe {t_fire:.4f} s, "
          f"latency {t_fire - t_cross:.4f} s")
    assert t_cross < t_fire <= t_cross + 1.0
    assert mode is FlightMode.LAND
    holds = [t for t, text, m in seen if text == "Mode: hold"]
    assert holds and holds[0] < t_cross          # the pilot really had taken over
