"""Failure injection gated by SYS_FAILURE_EN (PX4's name and meaning; 1 by default in this
simulator): with 0, every MAV_CMD_INJECT_FAILURE, to the autopilot or routed to the
plant's component, is non-ACCEPTED and nothing fails; with 1 it is carried out, and
FAILURE_TYPE_OK restores (issue 18, defect 7)."""

from __future__ import annotations

from pymavlink.dialects.v20 import all as mavlink

from .procs import up

M = mavlink
INSTANCE = 24
INJECTIONS = [(unit, kind, inst)
              for unit, kinds in ((M.FAILURE_UNIT_SENSOR_GPS, (M.FAILURE_TYPE_OFF,
                                                               M.FAILURE_TYPE_STUCK)),
                                  (M.FAILURE_UNIT_SENSOR_BARO, (M.FAILURE_TYPE_OFF,)),
                                  (M.FAILURE_UNIT_SENSOR_MAG, (M.FAILURE_TYPE_GARBAGE,)),
                                  (M.FAILURE_UNIT_SYSTEM_MOTOR, (M.FAILURE_TYPE_OFF,)))
              for kind in kinds for inst in (0, 1)]


def _set(g, sim, name, value):
    g.mav.param_set_send(sim.sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_INT32)
    return g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == name)


def test_sys_failure_en_gates_injection_and_ok_restores(tmp_path):
    with up(tmp_path, INSTANCE) as sim:
        g = sim.gcs()
        assert g.recv("HEARTBEAT", 10.0) is not None
        g.mav.param_request_read_send(sim.sysid, 1, b"SYS_FAILURE_EN", -1)
        default = g.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "SYS_FAILURE_EN")
        assert _set(g, sim, "SYS_FAILURE_EN", 0) is not None
        off = []
        for comp in (1, 25):                       # to the autopilot, and to the plant
            for unit, kind, inst in INJECTIONS:
                ack = g.command(M.MAV_CMD_INJECT_FAILURE, unit, kind, inst, comp=comp)
                off.append(None if ack is None else ack.result)
        assert _set(g, sim, "SYS_FAILURE_EN", 1) is not None
        on = g.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0)
        restored = g.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS,
                             M.FAILURE_TYPE_OK, 0)
        g.close()
    plant_log = (tmp_path / "plant.log").read_text()
    assert default.param_value != 0.0                   # 1 (byte-wise or C-cast): enabled
    assert len(off) == 2 * len(INJECTIONS)
    assert all(r is not None and r != M.MAV_RESULT_ACCEPTED for r in off), off   # 100 %
    assert on.result == M.MAV_RESULT_ACCEPTED and restored.result == M.MAV_RESULT_ACCEPTED
    # the plant carried out only the one allowed injection and its restoration
    assert plant_log.count("failure:") == 2, plant_log
    assert "gps failure: off" in plant_log and "gps failure: cleared" in plant_log
