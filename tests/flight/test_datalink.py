"""The ground-station datalink's state machine (autopilot.datalink) and what the Commander
does with it, in the in-process closed loop (no sockets: the Commander is told of
heartbeats as the MAVLink face would).  The same sequences over real UDP with real
processes are in tests/gcs_tools/test_link_loss_sitl.py.
"""

from __future__ import annotations

import numpy as np

from autopilot.datalink import DatalinkWatch, LinkState
from autopilot.failsafe import Action
from autopilot.vehicle_api import FlightMode
from flight_sim import Sim, airborne


def texts(sim):
    return sim.texts()


def test_state_machine_lost_only_after_seen_and_regained_only_by_heartbeat():
    w = DatalinkWatch()
    assert not w.update(100.0, 5.0) and w.state is LinkState.NONE      # never heard: no loss
    w.keepalive(1.0)
    assert w.state is LinkState.NONE                                  # keep-alive is no heartbeat
    assert not w.heartbeat(1.0) and w.state is LinkState.CONNECTED
    w.keepalive(3.0)
    assert not w.update(8.0, 5.0)                                     # 5.0 s: not beyond
    assert w.update(8.01, 5.0) and w.lost
    assert not w.update(9.0, 5.0)                                     # reported once
    w.keepalive(9.0)
    assert w.lost                                                     # keep-alive never regains
    assert w.heartbeat(10.0) and w.state is LinkState.CONNECTED
    assert w.report_lost() and not w.report_lost()
    w.forget()
    assert w.state is LinkState.NONE and not w.update(1e6, 5.0)


def test_gcs_that_left_on_the_ground_does_not_fail_the_next_flight():
    """Issue 19 item 1: a GCS connects and leaves while the vehicle sits on the ground;
    after more than COM_DL_LOSS_T a client that never sends a heartbeat takes off."""
    sim = Sim()
    sim.cmd.set_param_override("COM_DL_LOSS_T", 1.0)
    st = {}

    def script(s):
        if s.t < 0.5:
            s.cmd.gcs_link(seen=True)                  # the GCS's heartbeats, then it leaves
        if s.t >= 2.5 and "to" not in st:             # 2 s after its last one (> 1 s)
            st["lost_before"] = s.cmd.datalink.lost
            st["status_before"] = s.cmd.failsafe
            st["arm"] = s.cmd.arm()                # a script: arm, then take off
            st["to"] = s.cmd.takeoff(3.0)

    sim.run(8.0, script)
    a = sim.arrays()
    assert st["lost_before"] and not st["status_before"]   # lost, but nothing acts on ground
    assert st["arm"].ok and st["to"].ok
    assert "return" not in set(a["mode"]) and sim.cmd.failsafe_action is Action.NONE
    assert sim.cmd.mode is FlightMode.HOLD                  # takeoff completed, holding
    # 3 m above the resting centre of mass (0.1 m): 0.05 m covers the hold's settling
    assert abs(a["x"][-1, 2] - (-3.1)) < 0.05
    said = texts(sim)
    assert any("Armed without a ground station link" in s for s in said)
    assert not any("regained" in s for s in said)
    assert sim.cmd.datalink.state is LinkState.NONE


def test_loss_in_the_air_fails_safe_and_only_a_heartbeat_regains():
    sim = Sim(airborne((0.0, 0.0, -5.0)))
    sim.cmd.set_param_override("COM_DL_LOSS_T", 1.0)
    st = {}

    def script(s):
        if s.t < 1.0:
            s.cmd.gcs_link(seen=True)
            st["last_hb"] = s.t
        if "lost_at" not in st and s.cmd.mode is FlightMode.RETURN:
            st["lost_at"] = s.t
        if s.t >= 4.0 and "hb" not in st:
            st["regained_before_hb"] = any("regained" in t for t in texts(s))
            st["hb"] = s.cmd.gcs_link(seen=True)

    sim.run(4.5, script)
    # lost strictly after 1 s of silence, at the first frame after that (frames at 250 Hz)
    assert st["last_hb"] + 1.0 < st["lost_at"] <= st["last_hb"] + 1.0 + 0.004 + 1e-9
    assert any("ground station link lost: return" in t for t in texts(sim))
    assert not st["regained_before_hb"]
    assert "Ground station link regained" in texts(sim)


def test_heartbeat_not_critical_after_a_failsafe_landing():
    sim = Sim(airborne((0.0, 0.0, -1.5)))
    sim.cmd.set_param_override("COM_DL_LOSS_T", 1.0)
    sim.cmd.set_param_override("NAV_DLL_ACT", 3)         # land

    def script(s):
        if s.t < 0.2:
            s.cmd.gcs_link(seen=True)

    sim.run(30.0, script, stop=lambda s: s.t > 2.0 and not s.ap.flight.armed)
    a = sim.arrays()
    assert "land" in set(a["mode"]) and not sim.ap.flight.armed
    assert not sim.cmd.failsafe                            # HEARTBEAT: STANDBY, not CRITICAL
    assert not any("regained" in t for t in texts(sim))
    assert np.all(a["x"][-1:, 2] > -0.2)


# --- takeoff while disarmed, COM_DISARM_PRFLT ---------------------------------------------------
def test_takeoff_while_disarmed_selects_takeoff_and_arming_climbs():
    """PX4: NAV_TAKEOFF does not arm; it selects Takeoff, and arming then takes off."""
    sim = Sim()
    st = {}

    def script(s):
        if s.t >= 0.2 and "to" not in st:
            st["to"] = s.cmd.takeoff(2.0)
            st["armed_after_to"] = s.ap.flight.armed
        if s.t >= 1.0 and "arm" not in st:
            st["z_before_arm"] = float(s.plant.x[2])
            st["arm"] = s.cmd.arm()

    sim.run(6.0, script)
    a = sim.arrays()
    assert st["to"].ok and not st["armed_after_to"]
    assert abs(st["z_before_arm"] - (-0.1)) < 0.01              # still resting on the ground
    assert st["arm"].ok
    assert abs(a["x"][-1, 2] - (-2.1)) < 0.05                   # 2 m above the resting CoM
    assert "Takeoff to 2 m when armed" in texts(sim)


def test_disarms_when_armed_on_the_ground_without_takeoff():
    sim = Sim()
    sim.cmd.set_param_override("COM_DISARM_PRFLT", 2.0)
    st = {}

    def script(s):
        if s.t >= 0.2 and "arm" not in st:
            st["arm"] = s.cmd.arm()
            st["t_arm"] = s.t
        if "t_disarm" not in st and "arm" in st and not s.ap.flight.armed:
            st["t_disarm"] = s.t

    sim.run(3.0, script)
    assert st["arm"].ok
    # the timer starts at the first frame after arming (one 4 ms frame)
    assert 2.0 <= st["t_disarm"] - st["t_arm"] <= 2.0 + 0.008 + 1e-9
    assert any("COM_DISARM_PRFLT" in t for t in texts(sim))
    off = Sim()
    off.cmd.set_param_override("COM_DISARM_PRFLT", -1.0)
    off.run(0.3, lambda s: s.cmd.arm() if not s.ap.flight.armed else None)
    off.run(3.0)
    assert off.ap.flight.armed                                   # -1: never
