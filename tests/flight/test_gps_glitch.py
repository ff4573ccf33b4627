"""A single GPS glitch in hold, EKF, in the in-process loop (ArduPilot's GPSGlitchLoiter
criteria): the vehicle stays within 20 m of where it was for 30 s and tilts at most 2°
for 20 s after a 0.001° (111 m) jump of the reported latitude.

The loop is :class:`flight_sim.Sim` on the EKF: plant server and autopilot in this
process, every frame the same MAVLink bytes as over UDP through memory, deterministic
(the jump is the plant's SIM_GPS_JUMP_N, set at an exact frame).

The EKF gates the jump out (5σ innovation gate) and, after gps_reset_after_s of
rejections, resets its position to the GPS; the hold point moves with that reset
(as PX4's and ArduPilot's position controllers follow an estimator reset), so the
vehicle does not fly the 111 m back to where the glitched GPS puts its old target.
"""

from __future__ import annotations

import numpy as np
import pytest

from flight_sim import Sim
from sitl.model.dynamics import X_P, X_Q

pytestmark = pytest.mark.slow


def test_single_glitch_in_hold_stays_within_20m_and_level():
    sim = Sim(estimator="ekf")
    st = {"phase": "wait"}

    def script(s):
        ap, c, t = s.ap, s.cmd, s.t
        ph = st["phase"]
        if ph == "wait" and ap.source.ready() and ap.home() is not None:
            assert c.arm().ok and c.takeoff(5.0).ok
            st["phase"], st["t"] = "up", t
        elif ph == "up" and c.mode.value == "hold" and t > st["t"] + 8.0:
            s.sim_param("SIM_GPS_JUMP_N", 0.001)
            st["phase"], st["glitch"] = "glitch", t

    # about 45 s simulated on the EKF
    sim.run(200.0, script, stop=lambda s: st["phase"] == "glitch" and
            s.t > st["glitch"] + 32.0)
    a = sim.arrays()
    t, x = a["t"], a["x"]
    # the plant's event log says when the jump took effect (its own clock): the first
    # frame whose sensors carry it
    t_glitch = next((tt for tt, text in sim.plant.status.events
                     if text.startswith("SIM_GPS_JUMP_N")), None)
    assert t_glitch is not None
    k0 = np.searchsorted(t, t_glitch)
    p0 = x[k0, X_P:X_P + 2]
    sel30 = (t >= t_glitch) & (t <= t_glitch + 30.0)
    dist = np.hypot(x[sel30, X_P] - p0[0], x[sel30, X_P + 1] - p0[1])
    q = x[:, X_Q:X_Q + 4]
    # tilt: the angle between body z and NED down, cos = 1 − 2 (q1² + q2²)
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    sel20 = (t >= t_glitch) & (t <= t_glitch + 20.0)
    print(f"\nGPS glitch 0.001 deg: largest distance {dist.max():.2f} m in 30 s, "
          f"largest tilt {tilt[sel20].max():.2f} deg in 20 s "
          f"(before it {tilt[(t > t_glitch - 5.0) & (t < t_glitch)].max():.2f} deg)")
    assert dist.max() <= 20.0
    assert tilt[sel20].max() <= 2.0
