"""Routing between the links (https://mavlink.io/en/guide/routing.html), and the HIL tap.

The autopilot is a MAVLink router between its ground-station links and the
HIL link, behind which sits the plant's own component (system 1+i,
component 25, the SIM_* parameters and MAV_CMD_INJECT_FAILURE).

From a ground station:

- a message without a target, or targeted at system 0: handled here and
  forwarded to the other ground-station links (not to the plant);
- targeted at our system and component 0 (all components): handled here
  *and* forwarded to the plant (QGroundControl's parameter request to every
  component reaches the SIM_* parameters);
- targeted at our system and a component seen on the HIL link (25):
  forwarded to the plant only; any other component of ours: dropped, counted;
- targeted at another system: forwarded to the ground-station links where
  that system was heard, else dropped and counted.

From the plant (:class:`HilTap`), the HIL stream itself (sensor frames, truth,
rotor speeds, battery, heartbeat) is consumed by the autopilot and never
forwarded; everything else (PARAM_VALUE, COMMAND_ACK, STATUSTEXT, ...) is
routed by the same rules to the ground stations, or delivered here when it
is addressed to us (the ACK of a command we sent on a ground station's
behalf).

Messages are forwarded as the bytes that arrived (signatures intact); with
signing on, unsigned frames from the plant are re-signed by the link.
"""

from __future__ import annotations

import logging
import socket
import time

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)

M = mavlink
# What the plant sends every frame for the autopilot itself: consumed, never routed.
HIL_STREAM = frozenset({"RAW_RPM", "ESC_TELEMETRY_1_TO_4", "ODOMETRY", "HIL_GPS",
                        "HIL_STATE_QUATERNION", "BATTERY_STATUS", "HEARTBEAT", "HIL_SENSOR",
                        "HIL_ACTUATOR_CONTROLS", "NAMED_VALUE_FLOAT",
                        "NAMED_VALUE_INT"})
# Messages the plant never needs even when addressed to all components.
NOT_TO_PLANT = frozenset({
    "MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
    "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
    "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "SET_MODE", "TIMESYNC"} | HIL_STREAM)

MESSAGE_CLASS = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
_TARGETS: dict[str, tuple] = {}


def target_of(msg):
    """(target_system, target_component or None), or None for an untargeted message.

    Works for pymavlink messages and for the autopilot's fast HIL records alike."""
    kind = msg.get_type()
    fields = _TARGETS.get(kind)
    if fields is None:
        cls = MESSAGE_CLASS.get(kind)
        names = cls.fieldnames if cls is not None else ()
        ts = "target_system" if "target_system" in names else (
            "target" if kind == "MANUAL_CONTROL" else None)
        tc = "target_component" if "target_component" in names else None
        fields = _TARGETS[kind] = (ts, tc)
    ts, tc = fields
    if ts is None:
        return None
    # the message's own fields, named by its class (not the vehicle)
    return getattr(msg, ts), (getattr(msg, tc) if tc else None)


def as_pymavlink(msg):
    """A pymavlink message with the same content (the HIL link's fast records are not)."""
    if hasattr(msg, "get_msgbuf"):
        return msg
    cls = MESSAGE_CLASS[msg.get_type()]
    out = cls(*[getattr(msg, name) for name in cls.fieldnames])
    out._src = (msg.get_srcSystem(), msg.get_srcComponent())
    return out


class Router:
    def __init__(self, system_id: int, component_id: int, link_indices: tuple = (0, 1)):
        self.system_id = system_id
        self.component_id = component_id
        self.link_indices = tuple(link_indices)             # the ground-station links
        self.systems: dict[int, dict[int, float]] = {}     # sysid -> {link: last heard}
        self.hil_components: set[int] = set()
        self.to_plant = 0
        self.to_gcs = 0
        self.unroutable = 0

    def learn(self, src, now: float) -> None:
        self.systems.setdefault(src.sysid, {})[src.link] = now

    def from_gcs(self, msg, src):
        """(handle here?, [ground-station links to forward to], forward to the plant?)."""
        links = [link for link in self._all_links() if link != src.link]
        t = target_of(msg)
        if t is None:
            return True, links, False
        ts, tc = t
        if ts == 0:
            here = tc in (None, 0, self.component_id)
            plant = tc in self.hil_components or (
                tc == 0 and msg.get_type() not in NOT_TO_PLANT and bool(self.hil_components))
            return here, links, plant
        if ts == self.system_id:
            if tc in (None, 0, self.component_id):
                plant = tc == 0 and msg.get_type() not in NOT_TO_PLANT and bool(
                    self.hil_components)
                return True, [], plant
            if tc in self.hil_components:
                return False, [], True
            self.unroutable += 1
            return False, [], False
        seen = [link for link in self.systems.get(ts, {}) if link != src.link]
        if not seen:
            self.unroutable += 1
        return False, seen, False

    def from_plant(self, msg):
        """(handle here?, [ground-station links to forward to])."""
        t = target_of(msg)
        if t is None or t[0] == 0:
            return False, self._all_links()
        ts, tc = t
        if ts == self.system_id and tc in (None, 0, self.component_id):
            return True, []
        seen = list(self.systems.get(ts, {}))
        if not seen:
            self.unroutable += 1
        return False, seen

    def _all_links(self):
        return list(self.link_indices)


class HilTap:
    """The MAVLink face's listener on the HIL link (:meth:`autopilot.app.Autopilot.add_hil_listener`).

    Per datagram from the plant it (1) drops datagrams that do not come from the
    plant's address before the autopilot sees them (:meth:`accepts`: anyone can send
    to the autopilot's HIL port; a stray HIL_SENSOR would otherwise step the
    controller), then, after the autopilot's own handler (so the control step is not
    delayed), (2) keeps the few values the face reports (last HIL_GPS,
    BATTERY_STATUS, ESC telemetry, the sensors updated) and hands every non-stream
    message to ``on_other`` (:meth:`on_hil`).  The per-frame cost is a loop over the
    frame's ~8 messages with a set lookup each (benchmarks/gcs_overhead.py).
    """

    def __init__(self, plant_addr, cache, on_other, components: set, clock=time.monotonic):
        self.components = components       # the plant's component ids, from its heartbeat
        self.cache = cache
        self.on_other = on_other
        self.clock = clock
        self.foreign = 0
        host, port = plant_addr
        try:
            host = socket.gethostbyname(host)
        except OSError:
            pass
        self.plant_addr = (host, port)

    def accepts(self, addr) -> bool:
        if addr != self.plant_addr:
            self.foreign += 1
            return False
        return True

    def on_hil(self, msgs) -> None:
        cache = self.cache
        for m in msgs:
            kind = m.get_type()
            if kind == "HIL_SENSOR":
                cache.sensor_bits |= m.fields_updated
            elif kind == "ESC_TELEMETRY_1_TO_4":
                cache.esc = m
            elif kind == "HIL_GPS":
                cache.gps = m
                cache.gps_wall_s = self.clock()
            elif kind == "BATTERY_STATUS":
                cache.battery = m
            elif kind == "HEARTBEAT":
                self.components.add(m.get_srcComponent())
            elif kind not in HIL_STREAM and kind in MESSAGE_CLASS:   # unknown ids: never routed
                self.on_other(m)
