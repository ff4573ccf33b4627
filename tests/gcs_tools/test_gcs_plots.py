"""quadsitl plot from a .tlog: the vehicle's clock, one vehicle of several, the flight window."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_sitl import is_png
from gcs_tools.cli import main
from gcs_tools.plots import crop, flight_window, load_run


def write_tlog(path, seconds=20.0):
    """Two vehicles at 10 Hz; the log's wall clock runs 5x slower than the vehicles'."""
    mavs = {s: mavlink.MAVLink(None, s, 1) for s in (1, 2)}
    with open(path, "wb") as f:
        for k in range(int(seconds * 10)):
            t_boot_ms = 100 * k
            wall = 1.7e9 + 0.02 * k
            armed = 128 if 50 <= k < 150 else 0
            for s, mav in mavs.items():
                z = -2.0 * s if armed else 0.0
                msgs = [mavlink.MAVLink_heartbeat_message(2, 12, 1 | armed, 0, 4, 3),
                        mavlink.MAVLink_attitude_message(t_boot_ms, 0.01 * s, 0, 0, 0, 0, 0),
                        mavlink.MAVLink_local_position_ned_message(t_boot_ms, 0.1 * k, 0, z,
                                                                   1, 0, 0),
                        mavlink.MAVLink_battery_status_message(0, 0, 0, 0,
                                                               [12000] + [65535] * 9, 500,
                                                               -1, -1, 90)]
                for m in msgs:
                    f.write(struct.pack(">Q", int(wall * 1e6)) + m.pack(mav))


def test_tlog_on_the_vehicle_clock_for_one_vehicle(tmp_path):
    log = tmp_path / "two.tlog"
    write_tlog(log)
    d = load_run(log)                                 # the first vehicle heard
    assert "system 1" in d["source"]
    assert d["t"][-1] == np.float64(19.9)            # time_boot_ms, not the 4 s of wall time
    assert np.all(d["p_d"] >= -2.0)
    d2 = load_run(log, sysid=2)
    assert d2["p_d"].min() == -4.0
    assert d2["bat_t"][-1] == pytest.approx(19.9) and d2["p_bat"][0] == 60.0
    t0, t1 = flight_window(d2)
    assert (t0, t1) == pytest.approx((3.0, 16.9))     # armed 5.0..14.9 s, 2 s either side
    c = crop(d2, t0, t1)
    assert c["t"][0] >= 2.99 and c["t"][-1] <= 16.91 and len(c["t"]) == len(c["p_n"])
    assert len(c["att_t"]) == len(c["roll"]) and len(c["bat_t"]) == len(c["v_bus"])


def test_plot_cli_from_a_tlog(tmp_path, capsys):
    log = tmp_path / "two.tlog"
    write_tlog(log)
    out = tmp_path / "figs"
    assert main(["plot", str(log), "-o", str(out), "--sysid", "2"]) == 0
    names = {p.name for p in out.glob("*.png")}
    assert {"attitude.png", "position.png", "velocity.png", "battery.png",
            "path3d.png"} <= names
    assert all(is_png(p) for p in out.glob("*.png"))
    assert main(["plot", str(log), "-o", str(out), "--time", "50:60"]) == 2
    assert "no samples between 50 and 60" in capsys.readouterr().err
    (tmp_path / "junk.tlog").write_bytes(b"\x00" * 100)
    assert main(["plot", str(tmp_path / "junk.tlog"), "-o", str(out)]) == 2
    assert main(["plot", str(tmp_path / "nope"), "-o", str(out)]) == 2


def test_attitude_angles_are_the_initial_state_files_e123():
    """Issue 19: a 20/20/20 E123 start plotted as 26/10.7/26 (3-2-1).  The plots' angles are
    the initial-state files' E123, from a quaternion and from MAVLink's 3-2-1 ATTITUDE."""
    from gcs_tools.plots import e123_deg, e123_deg_from_euler321, euler321_deg
    from sitl.initial_state import InitialStateFile, to_initial_state
    spec = InitialStateFile(attitude_e123_deg=(20.0, 20.0, 20.0))
    q = to_initial_state(spec).q_ned_b
    # float64 round trips: 1e-9 deg is far above the ~1e-14 rad rounding of a few products
    assert np.allclose(e123_deg(*q), (20.0, 20.0, 20.0), atol=1e-9)
    r321 = np.radians(euler321_deg(*q))
    assert not np.allclose(np.degrees(r321), 20.0, atol=1.0)     # the other convention
    assert np.allclose(e123_deg_from_euler321(*r321), (20.0, 20.0, 20.0), atol=1e-9)
