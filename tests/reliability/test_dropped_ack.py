"""A dropped COMMAND_ACK: the retransmitted command is answered again and runs once (issue 18).

The command protocol (https://mavlink.io/en/services/command.html): a sender that hears
no COMMAND_ACK sends the command again with ``confirmation`` raised.  The vehicle must
answer it with the ACK it already gave and not carry it out a second time.  The fake-clock
test of the command service checks the rule; this one checks it on a whole vehicle (the
in-process loop: the real face, commander and plant, the same MAVLink bytes as over UDP),
with a command whose every execution is visible: MAV_CMD_REQUEST_MESSAGE emits the
message once per execution.  The same command sent afresh (``confirmation`` 0 again) runs
again, so the count is not blind.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.inprocess import InProcessLoop
from sitl.plant import InitialState

M = mavlink
VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION


@pytest.fixture(scope="module")
def schedule():
    from autopilot.schedule import design_schedule
    return design_schedule()


def _exchange(link, target, confirmation: int, listen_s: float = 1.0) -> tuple[list, int]:
    """REQUEST_MESSAGE(AUTOPILOT_VERSION) with ``confirmation``: the ACK results heard and
    the number of AUTOPILOT_VERSION messages, listening ``listen_s`` of the face's clock."""
    link.send(link.mav.command_long_encode(target, 1, M.MAV_CMD_REQUEST_MESSAGE, confirmation,
                                           VERSION, 0, 0, 0, 0, 0, 0))
    acks, versions = [], 0
    end = link.clock() + listen_s
    while link.clock() < end:
        for m in link.recv(0.05):
            if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                acks.append(m.result)
            elif m.get_type() == "AUTOPILOT_VERSION":
                versions += 1
    return acks, versions


def test_a_retransmission_after_a_lost_ack_is_answered_and_not_run_again(schedule):
    with InProcessLoop.build(estimator="truth", schedule=schedule,
                             initial_state=InitialState(p_ned=(0.0, 0.0, -5.0),
                                                        airborne=True)) as loop:
        loop.run_to(1.0)
        link = loop.ground()
        hb = link.wait_vehicle(1, 10.0)
        assert hb is not None
        target = hb.get_srcSystem()
        commands = loop.face.commands
        before = commands.retransmissions
        # the first try runs (its ACK is what the sender "lost")
        acks, versions = _exchange(link, target, 0)
        assert acks == [M.MAV_RESULT_ACCEPTED] and versions == 1, (acks, versions)
        # the retransmission: ACK again, nothing emitted again
        acks, versions = _exchange(link, target, 1)
        assert acks == [M.MAV_RESULT_ACCEPTED] and versions == 0, (acks, versions)
        assert commands.retransmissions == before + 1
        # a further retry is still the same command
        acks, versions = _exchange(link, target, 2)
        assert acks == [M.MAV_RESULT_ACCEPTED] and versions == 0, (acks, versions)
        # sent afresh, it is a new command and runs again
        acks, versions = _exchange(link, target, 0)
        assert acks == [M.MAV_RESULT_ACCEPTED] and versions == 1, (acks, versions)
        assert commands.retransmissions == before + 2
