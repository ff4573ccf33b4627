"""The plant binds to one autopilot (issue 18, defect 1).

The plant associates with the first address whose HEARTBEAT or HIL_ACTUATOR_CONTROLS
carries system 1 + N, component 1 (MAV_COMP_ID_AUTOPILOT1); everything else sent to its
HIL port is ignored and counted (SIM_RX_FOREIGN).  A new address takes over only after
the associated one has been silent for 0.5 s (a restarted autopilot).
"""

from __future__ import annotations

import time

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.testing import SitlPlant

from .procs import Peer, pump, up

M = mavlink
INSTANCE = 21
FULL = (1.0, 1.0, 1.0, 1.0)          # full power on every motor, armed: the worst command


def test_foreign_motor_commands_change_nothing_in_real_time(tmp_path):
    """On the ground, disarmed, in real time: a stranger (any ids) and a misconfigured
    second autopilot (the same system and component) both send full-power armed
    HIL_ACTUATOR_CONTROLS at 250 Hz from their own sockets for 3 s.  The rotors stay at
    0 rad/s, no frame goes to either, the vehicle's heartbeat stays STANDBY, and the plant
    counts what it ignored."""
    with up(tmp_path, INSTANCE, lockstep=False) as sim:
        g = sim.gcs()
        hb = g.recv("HEARTBEAT", 20.0, lambda h: h.system_status == M.MAV_STATE_STANDBY)
        assert hb is not None, sim.logs()
        plant = ("127.0.0.1", sim.hil_port)
        stranger = Peer(plant, system_id=200, component_id=50, controls=FULL, armed=True)
        twin = Peer(plant, system_id=sim.sysid, component_id=1, controls=FULL, armed=True)
        try:
            t_end = time.monotonic() + 3.0
            k = 0
            while time.monotonic() < t_end:
                for p in (stranger, twin):
                    p.actuators(k * 4000)        # any time stamp: real time has none to match
                    p.take()
                if k % 50 == 0:
                    twin.hello()                 # as a real autopilot says it is there
                    g.beat()
                k += 1
                time.sleep(0.004)
            stranger.take()
            twin.take()
            g.drain(0.3)
            hb = g.recv("HEARTBEAT", 3.0)
            g.mav.param_request_read_send(sim.sysid, 25, b"SIM_RX_FOREIGN", -1)
            foreign = g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_RX_FOREIGN",
                             comp=25)
            pos = g.recv("LOCAL_POSITION_NED", 3.0)
        finally:
            stranger.close()
            twin.close()
            g.close()
        logs = sim.logs()
    truth = np.load(tmp_path / "truth.npy")
    assert stranger.frames == [] and twin.frames == []          # frames went to the autopilot
    assert hb.system_status == M.MAV_STATE_STANDBY, hb
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert foreign is not None and foreign.param_value >= 0.9 * 2 * k, (foreign, k, logs)
    omega = np.column_stack([truth[f"omega{j}_rad_s"] for j in range(1, 5)])
    assert np.max(np.abs(omega)) == 0.0, logs                   # never a turn of a rotor
    # resting on its gear throughout (the defect lifted it 0.2 m); 1 mm: gear compression
    # settles within the first frames, far below that
    assert np.ptp(truth["p_d_m"][10:]) < 1e-3, logs
    assert pos is not None
    plant_log = (tmp_path / "plant.log").read_text()
    assert plant_log.count("autopilot at") == 1, plant_log
    assert "ignoring HIL_ACTUATOR_CONTROLS" in plant_log


def test_second_autopilot_ignored_while_first_alive_then_takes_over(tmp_path):
    """Lockstep: two peers with the autopilot's ids answer from two ports.  The first
    associated gets every frame; the second gets none while the first answers.  When the
    first falls silent, the second takes over after the plant's 0.5 s peer time-out (with
    its HEARTBEAT, as a restarted autopilot does), the plant logs it, and no frame is
    lost."""
    with SitlPlant(tmp_path, plant_args=("--duration", 2.0)) as plant:
        target = ("127.0.0.1", plant.port)
        first = Peer(target, system_id=plant.system_id)
        second = Peer(target, system_id=plant.system_id)
        try:
            pump([first], 5.0, until=lambda: len(first.frames) >= 5)
            assert len(first.frames) >= 5, plant.output()
            pump([first, second], 2.0, until=lambda: len(first.frames) >= 200)
            got_while_first_alive = list(second.frames)
            n_first = len(first.frames)
            first.close()                                  # the first autopilot "crashes"
            silent_at = time.monotonic()
            pump([second], 10.0, until=lambda: len(second.frames) > 0)
            took_over_s = time.monotonic() - silent_at
            pump([second], 60.0, until=lambda: plant.proc.poll() is not None)
        finally:
            first.close()
            second.close()
        assert plant.proc.wait(20) == 0
        log = plant.output()
    assert n_first >= 200 and got_while_first_alive == []
    # the plant waited for 0.5 s of silence (wall), then took the second at its heartbeat
    # (every 0.2 s here): 0.5 to 0.7 s, plus scheduling on a loaded machine
    assert 0.5 <= took_over_s < 3.0, took_over_s
    frames = first.frames + second.frames
    assert sorted(set(frames)) == list(range(0, 2_000_000, 4000))   # none lost or skipped
    assert "re-associated" in log, log
    assert "ignoring HEARTBEAT" in log or "ignoring HIL_ACTUATOR_CONTROLS" in log, log


def test_sim_controls_only_through_the_autopilot_or_the_control_port(tmp_path):
    """A tool on its own socket gets no SIM_* parameter and no failure injection on the
    HIL port, and the plant applies nothing of it; on the control port it is served."""
    with SitlPlant(tmp_path, plant_args=("--duration", 0.4)) as plant:
        ap = Peer(("127.0.0.1", plant.port), system_id=plant.system_id)
        tool_hil = Peer(("127.0.0.1", plant.port), system_id=255, component_id=190,
                        answer=False)
        tool_ctl = Peer(("127.0.0.1", plant.control_port), system_id=255, component_id=190,
                        answer=False)
        for t in (tool_hil, tool_ctl):
            t.say_hello = False
        try:
            pump([ap], 5.0, until=lambda: len(ap.frames) >= 5)
            ap.answer = False             # the plant now waits (lockstep) and serves the tools
            for t in (tool_hil, tool_ctl):
                t.send(t.mav.param_set_encode(plant.system_id, 25, b"SIM_WIND_SPD", 9.0,
                                              M.MAV_PARAM_TYPE_REAL32))
                t.send(t.mav.command_long_encode(plant.system_id, 25, M.MAV_CMD_INJECT_FAILURE, 0,
                                                 M.FAILURE_UNIT_SYSTEM_MOTOR,
                                                 M.FAILURE_TYPE_OFF, 1, 0, 0, 0, 0))
            pump([ap, tool_hil, tool_ctl], 1.0,
                 until=lambda: len([m for m in tool_ctl.other
                                    if m.get_type() == "COMMAND_ACK"]) >= 1)
            pump([ap, tool_hil, tool_ctl], 0.3)            # whatever else would come back
            ap.answer = True
            ap.actuators(ap.frames[-1])                    # answer the frame it waits on
            pump([ap], 60.0, until=lambda: plant.proc.poll() is not None)
        finally:
            for p in (ap, tool_hil, tool_ctl):
                p.close()
        log = plant.output()
    assert tool_hil.other == [], tool_hil.other
    kinds = {m.get_type() for m in tool_ctl.other}
    assert {"PARAM_VALUE", "COMMAND_ACK"} <= kinds, tool_ctl.other
    # applied once, from the control port only (the plant logs each change)
    assert log.count("SIM_WIND_SPD = 9") == 1, log
    assert log.count("motor 1 failed") == 1, log
