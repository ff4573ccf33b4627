"""The flight logic's phase machine and who owns the reference, without a plant or an LQR:
the transition table is the module's diagram, an arrow the diagram lacks raises, steps
hand back their reference instead of writing it, and a flight walks the diagram's arrows."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from autopilot import flight_state
from autopilot.flight import (FlightLogic, HoldStep, Phase, PhaseError, PhaseEvent, Step,
                              StepOutput, VehicleState)
from autopilot.flight_state import TRANSITIONS, next_phase


def state(t=0.0, p=(0.0, 0.0, -0.1), v=(0.0, 0.0, 0.0), yaw=0.0):
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return VehicleState(t, np.array(p, float), np.array(v, float), q, np.zeros(3), np.zeros(4))


def diagram_arrows():
    """(phase, event) → phase for every arrow ``A ──event──▶ B`` of flight_state's docstring."""
    arrows = {}
    for m in re.finditer(r"^\s*(\(any phase\)|[A-Z]+) ──(\w+)─*▶ ([A-Z]+)",
                         flight_state.__doc__, re.M):
        sources = list(Phase) if m[1] == "(any phase)" else [Phase[m[1]]]
        for phase in sources:
            arrows[(phase, PhaseEvent(m[2]))] = Phase[m[3]]
    return arrows


def test_the_transition_table_is_the_diagram():
    arrows = diagram_arrows()
    assert len(arrows) >= 12                    # the parse found the diagram (12 + 5 disarms)
    assert arrows == TRANSITIONS
    assert {event for _, event in TRANSITIONS} == set(PhaseEvent)     # no event unused


def test_an_arrow_the_diagram_lacks_raises_and_names_it():
    with pytest.raises(PhaseError, match="'touchdown' from phase DISARMED"):
        next_phase(Phase.DISARMED, PhaseEvent.TOUCHDOWN)
    with pytest.raises(PhaseError, match="'takeoff' from phase AIRBORNE"):
        next_phase(Phase.AIRBORNE, PhaseEvent.TAKEOFF)


class _AsksAtAltitude(Step):
    """A step that asks for 'at altitude' although no takeoff is running."""
    name = "bad"

    def update(self, fl, st, dt):
        return StepOutput(fl.hover_setpoint(st.p_ned, 0.0), fl.ref, PhaseEvent.AT_ALTITUDE)


def test_a_step_asking_for_an_illegal_transition_is_refused_logged_and_flown_on(caplog):
    """A defect must not stop the flight controller (the plant would cut the motors): the
    transition is refused, logged as an error and counted; the vehicle keeps its phase
    and its hover setpoint."""
    fl = FlightLogic()
    fl.hold(state(p=(0.0, 0.0, -5.0)))          # airborne start: AIRBORNE
    assert fl.phase is Phase.AIRBORNE
    fl.run([_AsksAtAltitude()])
    with caplog.at_level("ERROR", logger="autopilot.flight"):
        sp = fl.update(state(0.004, p=(0.0, 0.0, -5.0)), 0.004)
    assert fl.phase is Phase.AIRBORNE            # unchanged by the refused transition
    assert fl.phase_errors == 1
    assert sp is not None                        # still flying the step's setpoint
    assert any("'at_altitude' from phase AIRBORNE" in r.getMessage() for r in caplog.records)


def test_a_step_returns_its_reference_and_leaves_the_flight_logics_alone():
    fl = FlightLogic()
    st = state(p=(1.0, 2.0, -5.0), yaw=0.4)
    fl.hold(st)
    ref_before = fl.ref
    step = HoldStep(p_ned=(3.0, -1.0, -6.0))
    started = step.start(fl, st, fl.ref)
    assert started.ref is ref_before             # valid: the step starts from it
    out = step.update(fl, state(0.004, p=(1.0, 2.0, -5.0), yaw=0.4), 0.004)
    assert fl.ref is ref_before                  # not written behind the flight logic's back
    assert out.ref.p_ned == pytest.approx([3.0, -1.0, -6.0])
    assert out.ref.heading_rad == pytest.approx(0.4) and out.ref.valid
    assert out.setpoint.p_ref_ned == pytest.approx([3.0, -1.0, -6.0])
    assert out.event is None and out.ground_z_ned is None


def test_a_flight_walks_the_diagrams_arrows():
    """Arm, take off, land (touchdown by the stopped-while-descending rule: no rotor
    speeds), auto-disarm, on a vehicle that is where its reference is."""
    fl = FlightLogic()
    dt, t, p = 0.004, 0.0, np.array([0.0, 0.0, -0.1])
    fl.takeoff(state(t, p), 2.0)
    phases = [fl.phase]
    landing = False
    while t < 60.0 and fl.armed:
        sp = fl.update(state(t, p), dt)
        if fl.phase is not phases[-1]:
            phases.append(fl.phase)
        if not landing and any(name == "takeoff_done" for _, name in fl.events):
            fl.land(state(t, p))
            landing = True
        if sp is not None:
            p = sp.p_ref_ned.copy()
        p[2] = min(p[2], -0.1)                   # the ground: the CoM on the gear
        t += dt
    assert phases == [Phase.ARMED, Phase.TAKEOFF, Phase.AIRBORNE, Phase.LAND, Phase.ARMED,
                      Phase.DISARMED]
    names = [name for _, name in fl.events]
    assert names.index("takeoff_done") < names.index("landed") < names.index("auto_disarmed")
