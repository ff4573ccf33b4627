"""A vehicle at rest: the plant does not run a frame's physics whose result it already knows.

At rest on the ground with the motors off a frame maps the plant's state, bus voltage,
inflow warm start and outputs exactly onto themselves; :meth:`sitl.plant.Plant.advance`
then serves the next frame with the same inputs without running the physics
(``status.rest_frames``).  These tests hold it to the physics it skips: a plant taking
the shortcut and one made to run the physics every frame stay bit-identical through rest,
a change of charge, motors spinning and running down, and any change of an input (or of
the vehicle's constants) runs the physics again.
"""

from __future__ import annotations

import re

import numpy as np

from sitl.model import load_vehicle
from sitl.model import dynamics as dyn
from sitl.plant import Plant


def _state(plant: Plant) -> bytes:
    m = plant.model
    return b"".join(a.tobytes() for a in (plant.x, plant.u_V, plant.env, m.warm, m.aux))


def _step(plant: Plant, shortcut: bool = True) -> None:
    if not shortcut:
        plant._rest = None          # forget the last frame: the physics runs every frame
    plant.frame()
    plant.advance()


def _twins():
    """Two plants of one seed: the first takes the shortcut, the second never does."""
    return Plant(load_vehicle(None), seed=0), Plant(load_vehicle(None), seed=0)


def test_frames_at_rest_end_where_the_physics_ends():
    a, b = _twins()                                   # on the gear, motors off
    for _ in range(50):
        _step(a)
        _step(b, shortcut=False)
        assert _state(a) == _state(b)
    # the shortcut was taken (a vehicle placed at its rest height is at rest at once)
    assert a.status.rest_frames >= 45 and b.status.rest_frames == 0, a.status.rest_frames
    assert a.status.frames == b.status.frames == 50 and a.time_us == b.time_us
    # and the state it holds is a fixed point of the physics itself
    m = a.model
    x = dyn.advance(a.x.copy(), a.u_V.copy(), m.c, a.env.copy(), m.warm.copy(), m.aux.copy(),
                    a.dt_us * 1e-6, a.steps_per_frame)
    assert x.tobytes() == a.x.tobytes()


def test_any_changed_input_runs_the_physics_again():
    a, b = _twins()
    rests = []
    sequence = ([None] * 10 + [("soc", 0.5)] + [None] * 10 + [("armed", 0.3)] + [None] * 50
                + [("off", 0.0)] + [None] * 200)
    for k, event in enumerate(sequence):
        if k == 21:
            assert float(a.x[dyn.X_SOC]) == 0.5              # at rest, the charge holds
        for plant, shortcut in ((a, True), (b, False)):
            if event is not None:
                what, value = event
                if what == "soc":                    # a charge written at run time (SIM_BAT_SOC)
                    plant.set_soc(value)
                elif what == "armed":                # the rotors spin up, the state moves
                    plant.set_commands([value] * 4, armed=True)
                else:                                # motors off: the rotors run down
                    plant.set_commands([0.0] * 4, armed=False)
            _step(plant, shortcut)
        assert _state(a) == _state(b), (event, a.time_s)
        rests.append(a.status.rest_frames)
    skipped = np.diff([0] + rests).tolist()
    # a new state runs two frames: the first moves the bus voltage (and, at the start, the
    # air density) to the state's own, the second ends where it began; the rest are skipped
    assert skipped[:10] == [0, 0] + [1] * 8, skipped[:10]               # at rest from the start
    assert skipped[10:21] == [0, 0] + [1] * 9, skipped[10:21]           # the new charge
    # spinning, and after: a rotor running down decays exponentially (the friction fades
    # at zero speed) and is never exactly still, so a vehicle that has flown is not at rest
    assert sum(skipped[21:]) == 0


def test_a_new_vehicle_constant_runs_the_physics_again():
    plant = Plant(load_vehicle(None), seed=0)
    for _ in range(10):
        _step(plant)
    skipped = plant.status.rest_frames
    assert skipped > 0
    # SIM_BAT_CAP replaces the constants (the same values but the capacity): not the
    # frame the shortcut remembers
    plant.model.c = plant.model.c._replace(capacity_Ah=plant.model.c.capacity_Ah * 0.5)
    _step(plant)
    assert plant.status.rest_frames == skipped


def test_a_hovering_vehicle_is_never_at_rest():
    plant = Plant(load_vehicle(None), seed=0)
    plant.set_commands([plant.hover.voltage_V[j] / plant.v_bus for j in range(4)], armed=True)
    for _ in range(100):
        _step(plant)
    assert plant.status.rest_frames == 0
    assert np.isfinite(plant.x).all()


def test_the_plant_process_says_how_many_frames_it_found_at_rest(tmp_path, warm_kernels):
    """The plant process, on its gear with a silent-motor autopilot for 1 s: the physics
    ran for the first two frames only, and its last log line says so."""
    from gcs_tools.testing import SitlPlant
    from harness import Responder
    with SitlPlant(tmp_path, plant_args=("--duration", 1.0)) as plant:
        r = Responder(plant.port, system_id=plant.system_id)       # motors off, disarmed
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
        assert plant.wait(10) == 0, plant.output()
    out = plant.output()
    assert re.search(r"\(250 frames, .*\) \d+ foreign, 248 frames at rest, \d+ polled for "
                     r"\(\d+ hold-offs\)$",
                     out, re.M), out[-600:]
    log = plant.truth()
    assert np.ptp(log["p_d_m"]) == 0.0 and len(log) == 50              # and it stood still
