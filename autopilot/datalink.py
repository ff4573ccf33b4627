"""The ground-station datalink as a state machine, on the plant's clock.

PX4's Commander (``dataLinkCheck``) judges the GCS link from the ground
station's HEARTBEATs: the link is *lost* only after a heartbeat had been
heard and then none arrived for ``COM_DL_LOSS_T``; it is *regained* only by
a heartbeat.  A vehicle that never heard a ground station has no link to
lose (a script on the API port that sends no heartbeat is not "lost").
The failsafe (``NAV_DLL_ACT``) acts only in the air; this module only
tracks the state::

    NONE ──heartbeat──▶ CONNECTED ──no heartbeat for COM_DL_LOSS_T──▶ LOST
     ▲                     ▲                                           │
     │                     └──────────────── heartbeat ────────────────┤
     └──────────── forget(): a loss judged on the ground ──────────────┘

``forget`` is how a ground station that came and went while the vehicle sat
on the ground is kept out of the next flight: the Commander calls it when it
arms (and says so), so that flight watches only a ground station heard from
then on.  Nothing here reads a clock; times are inputs.
"""

from __future__ import annotations

import enum


class LinkState(enum.Enum):
    NONE = "none"              # no ground station heard (since boot, or since forget())
    CONNECTED = "connected"
    LOST = "lost"


class DatalinkWatch:
    """One link type's state (the GCS heartbeat link)."""

    def __init__(self):
        self.state = LinkState.NONE
        self.last_s: float | None = None      # last heartbeat (or keep-alive), sim time

    @property
    def lost(self) -> bool:
        return self.state is LinkState.LOST

    @property
    def seen(self) -> bool:
        return self.state is not LinkState.NONE

    def heartbeat(self, t_s: float) -> bool:
        """A ground-station HEARTBEAT arrived; True if it regained a lost link."""
        regained = self.state is LinkState.LOST
        self.state = LinkState.CONNECTED
        self.last_s = t_s
        return regained

    def keepalive(self, t_s: float) -> None:
        """The MAVLink face still hears the link on the wall clock (its heartbeats come at
        1 Hz wall time while the plant's clock may run faster in lockstep): refresh the
        connected link; never regains a lost one (only a heartbeat does)."""
        if self.state is LinkState.CONNECTED:
            self.last_s = t_s

    def report_lost(self) -> bool:
        """The face judged the link lost (its wall-clock time-out); True if newly lost."""
        if self.state is LinkState.CONNECTED:
            self.state = LinkState.LOST
            return True
        return False

    def update(self, t_s: float, timeout_s: float) -> bool:
        """Judge the time-out; True when the link has just been lost."""
        if self.state is LinkState.CONNECTED and self.last_s is not None \
                and t_s - self.last_s > timeout_s:
            self.state = LinkState.LOST
            return True
        return False

    def forget(self) -> None:
        """Back to NONE: a lost link no longer counts (see the module docstring)."""
        self.state = LinkState.NONE
        self.last_s = None
