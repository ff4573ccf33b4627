"""A single GPS glitch in hold, EKF, lockstep over real UDP (ArduPilot's GPSGlitchLoiter
criteria): the vehicle stays within 20 m of where it was for 30 s and tilts at most 2°
for 20 s after a 0.001° (111 m) jump of the reported latitude.

The EKF gates the jump out (5σ innovation gate) and, after gps_reset_after_s of
rejections, resets its position to the GPS; the hold point moves with that reset
(as PX4's and ArduPilot's position controllers follow an estimator reset), so the
vehicle does not fly the 111 m back to where the glitched GPS puts its old target.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

from flight_procs import UdpFlight

pytestmark = pytest.mark.slow


def _set_sim_param(port: int, name: str, value: float) -> None:
    link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)
    link.mav.param_set_send(1, 25, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    link.close()


def test_single_glitch_in_hold_stays_within_20m_and_level(tmp_path):
    f = UdpFlight(tmp_path, estimator="ekf")
    st = {"phase": "wait"}

    def script(ap):
        c, t = ap.commander, ap.state.t_s
        ph = st["phase"]
        if ph == "wait" and ap.source.ready() and ap.home() is not None:
            assert c.arm().ok and c.takeoff(5.0).ok
            st["phase"], st["t"] = "up", t
        elif ph == "up" and c.mode.value == "hold" and t > st["t"] + 8.0:
            _set_sim_param(f.plant.control_port, "SIM_GPS_JUMP_N", 0.001)
            st["phase"], st["glitch"] = "glitch", t

    # wall time: about 45 s simulated on the EKF; 600 s allows a busy machine
    f.run(200.0, script, stop=lambda ap: st["phase"] == "glitch" and
          ap.state.t_s > st["glitch"] + 32.0, wall_timeout_s=600.0)
    tr = f.plant.truth()
    t = tr["t_s"]
    # the plant's log says when the jump took effect (its own clock)
    import re
    t_glitch = None
    for line in (tmp_path / "plant.log").read_text().splitlines():
        m = re.search(r"t=([0-9.]+) s: SIM_GPS_JUMP_N", line)
        if m:
            t_glitch = float(m.group(1))
    assert t_glitch is not None
    k0 = np.searchsorted(t, t_glitch)
    p0 = np.array([tr["p_n_m"][k0], tr["p_e_m"][k0]])
    sel30 = (t >= t_glitch) & (t <= t_glitch + 30.0)
    dist = np.hypot(tr["p_n_m"][sel30] - p0[0], tr["p_e_m"][sel30] - p0[1])
    q = np.stack([tr[f"q{k}"] for k in range(4)], axis=1)
    # tilt: the angle between body z and NED down, cos = 1 − 2 (q1² + q2²)
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    sel20 = (t >= t_glitch) & (t <= t_glitch + 20.0)
    print(f"\nGPS glitch 0.001 deg: largest distance {dist.max():.2f} m in 30 s, "
          f"largest tilt {tilt[sel20].max():.2f} deg in 20 s "
          f"(before it {tilt[(t > t_glitch - 5.0) & (t < t_glitch)].max():.2f} deg)")
    assert dist.max() <= 20.0
    assert tilt[sel20].max() <= 2.0
