"""Lockstep polls only while the machine has a CPU to spare (sitl/spare_cpu.py): the run
delay read from a /proc/self/schedstat of the test's own, and the plant's and the
autopilot's loops obeying the answer."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from sitl.spare_cpu import SpareCpu


def _schedstat(path, run_delay_s: float) -> str:
    path.write_text(f"123456789 {int(run_delay_s * 1e9)} 4711\n")
    return str(path)


def test_polling_stops_while_this_process_waits_for_a_cpu_and_is_tried_again(tmp_path):
    f = tmp_path / "schedstat"
    spare = SpareCpu(every_s=0.1, hold_off_s=2.0, max_wait=0.1, path=_schedstat(f, 5.0))
    assert spare.check(100.0)                       # a window of polling begins
    _schedstat(f, 5.005)                            # waited 5 ms of 100: 5 %
    assert spare.check(100.1)
    assert spare.check(100.15)                      # within the window: not read again
    _schedstat(f, 5.040)                            # 35 ms of the next 100: 35 %
    assert not spare.check(100.2)
    assert spare.hold_offs == 1
    _schedstat(f, 9.0)                              # whatever it waited while blocking ...
    assert not spare.check(102.1)                   # ... the hold-off lasts 2 s
    assert spare.check(102.2)                       # then polling is tried again ...
    _schedstat(f, 9.001)
    assert spare.check(102.3)                       # ... judged on its own window only
    assert spare.hold_offs == 1


def test_without_the_kernels_figure_polling_stays_allowed(tmp_path):
    f = tmp_path / "schedstat"
    f.write_text("garbage\n")
    assert SpareCpu(path=str(f)).check(0.0)
    missing = SpareCpu(every_s=0.0, path=str(tmp_path / "none"))
    assert missing.check(0.0) and missing.check(1.0) and missing.hold_offs == 0


def test_the_gate_and_the_test_double_keep_the_loops_contract():
    from typing import get_type_hints

    from sitl.spare_cpu import PollGate
    for gate in (SpareCpu(), _Says(True)):
        for name in get_type_hints(PollGate):
            assert isinstance(getattr(gate, name), int), name
        assert callable(gate.check)


def test_the_kernel_counts_a_wait_for_a_cpu():
    """On this machine: the real file, and a figure that grows."""
    spare = SpareCpu()
    first = spare.run_delay_ns()
    if first is None:
        pytest.skip("no /proc/self/schedstat here")
    assert first >= 0 and spare.run_delay_ns() >= first


class _Says:
    """A PollGate with a fixed answer."""

    def __init__(self, answer: bool):
        self.answer = answer
        self.calls = 0
        self.hold_offs = 0

    def check(self, now: float) -> bool:
        self.calls += 1
        return self.answer


@pytest.mark.parametrize("spare", [True, False])
def test_the_lockstep_plant_polls_only_when_told_there_is_a_cpu(spare):
    from harness import Responder
    from sitl.model import load_vehicle
    from sitl.plant import Plant
    from sitl.server import PlantServer, ServerConfig
    says = _Says(spare)
    srv = PlantServer(Plant(load_vehicle(None), seed=0),
                      ServerConfig(port=0, lockstep=True, duration_s=0.2, spin_s=0.002),
                      spare_cpu=says)
    r = Responder(srv.link.address[1], system_id=1)
    done = threading.Event()

    def answer():          # every frame; the plant ends at 0.2 s, before a frame at 0.2 s
        while not done.is_set():
            try:
                r.run(until_s=0.2, wall_timeout=0.5)
            except TimeoutError:
                pass

    t = threading.Thread(target=answer, daemon=True)
    t.start()
    try:
        assert srv.run() == "duration reached"
    finally:
        done.set()
        srv.link.close()
        t.join(10.0)
        r.close()
    assert not t.is_alive()
    assert srv.plant.status.frames == 50
    assert says.calls > 0
    if spare:
        assert srv.polled_frames > 0
    else:
        assert srv.polled_frames == 0


@pytest.mark.parametrize("spare", [True, False])
def test_the_autopilot_polls_for_the_next_frame_only_when_told_there_is_a_cpu(spare):
    from autopilot.app import Autopilot, AutopilotConfig
    from autopilot.schedule import design_schedule
    ap = Autopilot(AutopilotConfig(instance=39, spin_s=0.001), design_schedule(),
                   spare_cpu=_Says(spare))
    try:
        ap._partner_fast = True            # the plant came back within half the window
        ap.send_actuators(0, np.zeros(4))
        assert (ap._spin_until > 0.0) is spare
        assert ap.polled_frames == int(spare)
    finally:
        ap.hil.close()
