"""The in-process loop: a ground script's sticks and parameters, determinism, the memory wire."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from gcs_tools.memwire import MemoryWire
from gcs_tools.vehicle import Target, run_command, set_mode_command
from sitl.model import load_vehicle
from sitl.plant import Plant
from sitl.server import PlantServer, ServerConfig

_SCHEDULE = None


def schedule():
    global _SCHEDULE
    if _SCHEDULE is None:
        from autopilot.schedule import design_schedule
        _SCHEDULE = design_schedule()
    return _SCHEDULE


def _target(link) -> Target:
    hb = link.wait_vehicle(1, 10.0)
    assert hb is not None, "no heartbeat from the face over the memory wire"
    return Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)


def _param(link, target, name, value=None):
    """PARAM_SET (or PARAM_REQUEST_READ when ``value`` is None) and the autopilot's answer."""
    mav = link.mav
    if value is None:
        link.send(mav.param_request_read_encode(target.system, target.component,
                                                name.encode(), -1))
    else:
        link.send(mav.param_set_encode(target.system, target.component, name.encode(),
                                       float(value), mavlink.MAV_PARAM_TYPE_REAL32))
    for m in link.recv(0.5):
        if m.get_type() == "PARAM_VALUE" and m.param_id.rstrip("\x00") == name:
            return m.param_value
    raise AssertionError(f"no PARAM_VALUE for {name}")


def test_sticks_and_parameters_from_a_ground_script(tmp_path):
    with InProcessLoop.build(estimator="truth", takeoff_alt_m=2.0, run_dir=tmp_path,
                             schedule=schedule()) as loop:
        link = loop.ground()
        target = _target(link)
        assert loop.run_to(6.0) == "time reached"
        # a parameter of the autopilot, set and read back over the memory wire
        before = _param(link, target, "COM_RC_LOSS_T")
        assert _param(link, target, "COM_RC_LOSS_T", before + 1.0) == before + 1.0
        assert _param(link, target, "COM_RC_LOSS_T") == before + 1.0
        # Position mode needs sticks first (its pre-condition), centred ones here
        link.send(link.mav.manual_control_encode(target.system, 0, 0, 500, 0, 0))
        command, params = set_mode_command(target, "position")
        assert run_command(link, target, command, params).accepted
        p0 = loop.plant.x[0:3].copy()
        # pitch stick forward (x = 600 of 1000), throttle centred: the script sends its
        # sticks at 20 Hz of simulated time, as a joystick would in real time
        for _ in range(60):
            # pymavlink's own send helper: the MAVLink object's file is the memory wire
            link.mav.manual_control_send(target.system, 600, 0, 500, 0, 0)
            loop.run_to(loop.time_s + 0.05)
        p1 = loop.plant.x[0:3]
    # in Position mode a forward stick is a forward (north, heading 0) speed: 3 s of it
    # moves the vehicle metres; without it, the hold keeps it within centimetres
    assert p1[0] - p0[0] > 1.0, (p0, p1)
    assert abs(p1[1] - p0[1]) < 0.3 * (p1[0] - p0[0])
    assert abs(p1[2] - p0[2]) < 0.5              # throttle centred: the height held


def _ekf_run(seed: int, run_dir):
    with InProcessLoop.build(seed=seed, estimator="ekf", takeoff_alt_m=1.5, run_dir=run_dir,
                             duration_s=8.0, schedule=schedule()) as loop:
        assert loop.run() == "duration reached"
    return np.load(run_dir / "truth.npy")


def test_an_ekf_run_is_reproducible_and_its_seed_matters(tmp_path):
    a = _ekf_run(5, tmp_path / "a")
    b = _ekf_run(5, tmp_path / "b")
    c = _ekf_run(6, tmp_path / "c")
    assert -a["p_d_m"].min() > 1.0                # it took off on the EKF's estimate
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)               # the sensors' noise comes from the seed


def test_the_memory_wire_keeps_datagrams_and_counts_the_undelivered():
    wire = MemoryWire()
    a, b = wire.port(("127.0.0.1", 1)), wire.port(("127.0.0.1", 2))
    a.sendto(b"one", b.address)
    a.sendto(b"two", b.address)
    a.sendto(b"lost", ("127.0.0.1", 3))
    assert b.recv() == (b"one", a.address) and b.recv() == (b"two", a.address)
    assert b.recv() is None and wire.undelivered == 1
    with pytest.raises(OSError):
        wire.port(("127.0.0.1", 1))              # an address is bound once
    b.close()
    a.sendto(b"late", b.address)
    assert b.recv() is None and wire.undelivered == 2


def test_the_udp_loop_refuses_a_memory_transport():
    wire = MemoryWire()
    server = PlantServer(Plant(load_vehicle(None)), ServerConfig(lockstep=True),
                         transport=wire.port(("127.0.0.1", 4560)))
    with pytest.raises(RuntimeError, match="stepped by the loop"):
        server.run()
