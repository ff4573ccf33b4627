"""Heartbeat, ground-station presence and link-loss detection, and TIMESYNC.

- Our HEARTBEAT (1 Hz on every ground-station link, scheduled with the other
  streams by :mod:`.telemetry`) carries the identity, the mode in the
  identity's encoding, the armed flag and the system state.
- :class:`LinkMonitor` tracks who is there: every ground station (a
  HEARTBEAT of ``MAV_TYPE_GCS``), with the wall time it was last heard.  The
  datalink is *lost* when no ground-station heartbeat arrived for
  ``COM_DL_LOSS_T`` wall seconds after one had been heard, and *regained* on
  the next one.  Manual control (MANUAL_CONTROL) and offboard setpoints
  (SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET) are watched the same way with
  ``COM_RC_LOSS_T`` and ``COM_OF_LOSS_T``.  The monitor only *detects*; the
  flight logic acts (NAV_DLL_ACT, NAV_RCL_ACT, ...).  It tells the Commander
  through ``commander.gcs_link(seen, lost, keepalive)``: ``seen=True`` on
  every ground-station heartbeat (the only thing that regains a lost link)
  and, with ``keepalive=True``, while the link is alive on the wall clock,
  on every slow tick of the face (the Commander times COM_DL_LOSS_T on the
  plant's clock, which may run 20 times faster than the 1 Hz heartbeats it
  would otherwise see); ``lost=True`` when the wall-clock time-out expires.
  The link's states are :mod:`autopilot.datalink`'s
  (:class:`autopilot.vehicle_api.DatalinkReports`).  The Commander's failsafes
  act on the losses and announce them; the monitor itself only logs them and
  keeps :attr:`LinkMonitor.events`.  These time-outs are on the wall clock
  because the senders' rates are (see :mod:`.clock`).
- :func:`timesync_reply`: a TIMESYNC request (``tc1 == 0``) is answered with
  our time in ``tc1`` (the plant's simulated time in ns, the clock of every
  timestamp we send, as PX4 SITL does in lockstep) and the request's ``ts1``.
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import DatalinkReports

log = logging.getLogger(__name__)

SYSTEM_SEEN_TIMEOUT_S = 30.0


def system_status(armed: bool, ready: bool, failsafe: bool = False) -> int:
    if failsafe:
        return mavlink.MAV_STATE_CRITICAL
    if armed:
        return mavlink.MAV_STATE_ACTIVE
    return mavlink.MAV_STATE_STANDBY if ready else mavlink.MAV_STATE_BOOT


class LinkMonitor:
    """Ground stations heard, and the loss of their heartbeats, sticks and setpoints."""

    KINDS = ("datalink", "manual_control", "offboard")

    def __init__(self, clock, params, commander: DatalinkReports):
        self.clock = clock
        self.params = params
        self.commander = commander
        self.gcs_seen: dict[tuple, float] = {}         # (sysid, compid) -> wall time
        self._last = {k: None for k in self.KINDS}     # wall time of the last message
        self._lost = {k: False for k in self.KINDS}
        self.events: list[tuple[float, str]] = []

    # --- what arrives ----------------------------------------------------------------------
    def on_heartbeat(self, msg, src) -> None:
        if msg.type != mavlink.MAV_TYPE_GCS:
            return
        now = self.clock()
        self.gcs_seen[(src.sysid, src.compid)] = now
        self._heard("datalink", now)
        self._tell_commander(seen=True)

    def _tell_commander(self, seen: bool = False, lost: bool = False,
                        keepalive: bool = False) -> None:
        try:
            if keepalive:
                self.commander.gcs_link(seen, lost, keepalive=True)
            else:
                self.commander.gcs_link(seen, lost)
        except Exception:                        # noqa: BLE001 - the face must keep running
            log.exception("commander.gcs_link failed")

    def on_manual_control(self) -> None:
        self._heard("manual_control", self.clock())

    def on_offboard(self) -> None:
        self._heard("offboard", self.clock())

    def _heard(self, kind: str, now: float) -> None:
        self._last[kind] = now
        if self._lost[kind]:
            self._lost[kind] = False
            self._event(kind, "regained")

    # --- queries ---------------------------------------------------------------------------
    def seconds_since(self, kind: str) -> float | None:
        """Wall seconds since the last ``kind`` message (None: never heard)."""
        t = self._last[kind]
        return None if t is None else self.clock() - t

    def lost(self, kind: str) -> bool:
        return self._lost[kind]

    def gcs_connected(self) -> bool:
        return self._last["datalink"] is not None and not self._lost["datalink"]

    def timeout(self, kind: str) -> float:
        return self._timeout(kind)

    def _timeout(self, kind: str) -> float:
        name = {"datalink": "COM_DL_LOSS_T", "manual_control": "COM_RC_LOSS_T",
                "offboard": "COM_OF_LOSS_T"}[kind]
        return float(self.params.get(name))

    # --- per loop turn ---------------------------------------------------------------------
    def tick(self) -> None:
        now = self.clock()
        for kind in self.KINDS:
            t = self._last[kind]
            if t is not None and not self._lost[kind] and now - t > self._timeout(kind):
                self._lost[kind] = True
                self._event(kind, "lost")
        if self.gcs_connected():
            self._tell_commander(seen=True, keepalive=True)
        for key in [k for k, t in self.gcs_seen.items() if now - t > SYSTEM_SEEN_TIMEOUT_S]:
            del self.gcs_seen[key]

    def _event(self, kind: str, what: str) -> None:
        self.events.append((self.clock(), f"{kind} {what}"))
        text = {"datalink": "Ground station link", "manual_control": "Manual control",
                "offboard": "Offboard setpoints"}[kind]
        log.warning("%s %s (wall clock)", text, what)
        # The Commander's failsafes act on the losses and announce them themselves: it times
        # the sticks and setpoints on the plant's clock (guided.py keeps them fresh while
        # they are fresh here) and is told of the ground-station link's loss.
        if kind == "datalink" and what == "lost":
            self._tell_commander(lost=True)


def timesync_reply(mav, msg, now_ns: int):
    """The answer to a TIMESYNC request, or None for a TIMESYNC that is itself an answer."""
    if msg.tc1 != 0:
        return None
    return mav.timesync_encode(int(now_ns), msg.ts1)
