"""The mission protocol for missions, geofences and rally points.

https://mavlink.io/en/services/mission.html, as a state machine on an
injected clock (wall seconds):

- **upload** (MISSION_COUNT, then we request every item with
  MISSION_REQUEST_INT; MISSION_ITEM_INT and the deprecated MISSION_ITEM are
  both taken): items must come in order (an out-of-sequence item is dropped
  and the expected one requested again); each item is checked (mission type,
  frame, command, finite parameters, latitude/longitude range) and the first
  bad one ends the transfer with the matching MAV_MISSION_RESULT.  The new
  list is installed with :meth:`MissionStore.replace` only when the last
  item has arrived, so a failed, timed-out or cancelled upload leaves the
  previous list intact.  A request unanswered for :data:`ITEM_TIMEOUT_S` is
  sent again, at most :data:`RETRIES` times, then the upload is cancelled:
  PX4's rule (a retry every 250 ms, the transfer given up after 5 s without
  an item).  The spec's 5 retries are the sender's budget; a vehicle that
  gave up after 1.5 s cancelled uploads a lossy link would have carried (at
  30 % loss each way a request and its answer fail together about half the
  time, so 6 in a row in one of 25 items about 1 time in 4).  If our final
  MISSION_ACK is lost the sender repeats its last item; it gets the ACK again.
- **download** (MISSION_REQUEST_LIST, MISSION_COUNT, then the client
  requests each item; MISSION_REQUEST is answered with MISSION_ITEM_INT as
  the spec asks): served from a snapshot taken at MISSION_REQUEST_LIST, so a
  concurrent upload by another ground station cannot mix two lists.
- **clear** (MISSION_CLEAR_ALL, also ``MAV_MISSION_TYPE_ALL``), **set current**
  (MISSION_SET_CURRENT; MAV_CMD_DO_SET_MISSION_CURRENT goes through
  :meth:`MissionService.set_current`), **progress**: MISSION_CURRENT on every
  change of the current item and streamed, MISSION_ITEM_REACHED whenever the
  flight logic reports an item reached through ``MissionStore.reached``.

Only one upload runs at a time; another sender's MISSION_COUNT meanwhile is
answered MAV_MISSION_DENIED.  Counts above :data:`MAX_ITEMS` get
MAV_MISSION_NO_SPACE.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import MissionItem, MissionStore, MissionType

log = logging.getLogger(__name__)

M = mavlink
ITEM_TIMEOUT_S = 0.25
RETRIES = 20                    # 5 s of silence (PX4: protocol timeout 5 s)
DOWNLOAD_IDLE_S = 5.0
REACK_WINDOW_S = 5.0
MAX_ITEMS = {MissionType.MISSION: 1000, MissionType.FENCE: 256, MissionType.RALLY: 64}
TYPE_ALL = M.MAV_MISSION_TYPE_ALL

GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
SUPPORTED_FRAMES = GLOBAL_FRAMES | {M.MAV_FRAME_MISSION}
# A MISSION_ITEM (float) in a non-INT global frame is stored in the INT variant.
_INT_FRAME = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
              M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}

# Mission items the flight logic flies (autopilot.mission), accepted in an upload.
DEFAULT_MISSION_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS,
    M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_CONDITION_DELAY,
    M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_SET_ROI_NONE,
})
FENCE_COMMANDS = frozenset({
    M.MAV_CMD_NAV_FENCE_RETURN_POINT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({M.MAV_CMD_NAV_RALLY_POINT})
_POLYGON = {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
_CIRCLE = {M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}


@dataclass
class _Upload:
    src: object
    kind: MissionType
    count: int
    items: list = field(default_factory=list)
    requested_s: float = 0.0
    retries: int = 0


@dataclass
class _Download:
    items: list
    active_s: float


class MissionService:
    def __init__(self, store: MissionStore, clock, out, mav, commands=None,
                 mission_state: Callable[[], tuple[int, int]] | None = None):
        """``commands``: the mission items accepted (default :data:`DEFAULT_MISSION_COMMANDS`);
        ``mission_state``: () -> (MISSION_STATE, mission mode) for MISSION_CURRENT (the
        vehicle's :meth:`~autopilot.vehicle_api.MissionHost.mission_state`; None: no
        mission or not started, as the list alone tells)."""
        self.store = store
        self.clock = clock
        self.out = out
        self.mav = mav
        self.mission_commands = frozenset(commands or DEFAULT_MISSION_COMMANDS)
        self.upload: _Upload | None = None
        self._last_upload = None             # (src, kind, count, result, t_s): re-ACK
        self._downloads: dict[tuple, _Download] = {}
        self.mission_state_fn = mission_state
        self.rejected_uploads = 0
        self.timeouts = 0
        store.on_current.append(self._on_current)
        store.on_reached.append(self._on_reached)

    # --- helpers -------------------------------------------------------------------------
    def _ack(self, src, kind, result: int) -> None:
        self.out.reply(src, self.mav.mission_ack_encode(src.sysid, src.compid, result, int(kind)))

    def _request(self, up: _Upload) -> None:
        up.requested_s = self.clock()
        self.out.reply(up.src, self.mav.mission_request_int_encode(
            up.src.sysid, up.src.compid, len(up.items), int(up.kind)))

    @staticmethod
    def _kind(value):
        try:
            return MissionType(value)
        except ValueError:
            return None

    # --- incoming ------------------------------------------------------------------------
    def handle(self, msg, src) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            self._on_count(msg, src)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, src)
        elif kind == "MISSION_REQUEST_LIST":
            self._on_request_list(msg, src)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(msg, src)
        elif kind == "MISSION_ACK":
            self._downloads.pop((src.sysid, src.compid, msg.mission_type), None)
        elif kind == "MISSION_CLEAR_ALL":
            self._on_clear(msg, src)
        elif kind == "MISSION_SET_CURRENT":
            ok, reason = self.set_current(msg.seq)
            if not ok:
                self.out.statustext(M.MAV_SEVERITY_WARNING, reason)

    def _on_count(self, msg, src) -> None:
        kind = self._kind(msg.mission_type)
        if kind is None:
            self._ack(src, msg.mission_type, M.MAV_MISSION_UNSUPPORTED)
            return
        up = self.upload
        if up is not None and (up.src.sysid, up.src.compid) != (src.sysid, src.compid):
            self._ack(src, kind, M.MAV_MISSION_DENIED)          # busy with another sender
            return
        if msg.count > MAX_ITEMS[kind]:
            self.rejected_uploads += 1
            self.out.statustext(M.MAV_SEVERITY_WARNING,
                                f"Upload refused: {msg.count} items, at most {MAX_ITEMS[kind]}")
            self._ack(src, kind, M.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:                                    # the same as clearing
            self.upload = None
            self._install(kind, [])
            self._finish(src, kind, 0, M.MAV_MISSION_ACCEPTED)
            return
        self.upload = _Upload(src, kind, msg.count)
        self._request(self.upload)

    def _on_item(self, msg, src) -> None:
        up = self.upload
        if up is None or (up.src.sysid, up.src.compid) != (src.sysid, src.compid):
            last = self._last_upload
            if (last is not None and (last[0].sysid, last[0].compid) == (src.sysid, src.compid)
                    and msg.seq == last[2] - 1 and last[1] == msg.mission_type
                    and self.clock() - last[4] < REACK_WINDOW_S):
                self._ack(src, last[1], last[3])                # our final ACK was lost
            return
        if msg.mission_type != up.kind:
            self._fail(up, M.MAV_MISSION_INVALID)
            return
        if msg.seq != len(up.items):
            self._request(up)                                   # out of sequence: ask again
            return
        item, error = self._validate(msg, up.kind)
        if error:
            self._fail(up, error)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up)
            return
        self.upload = None
        self._install(up.kind, up.items)
        self._finish(src, up.kind, up.count, M.MAV_MISSION_ACCEPTED)

    def _fail(self, up: _Upload, result: int) -> None:
        self.rejected_uploads += 1
        self.upload = None
        self.out.statustext(M.MAV_SEVERITY_WARNING,
                            f"Upload refused at item {len(up.items)}: result {result}")
        self._finish(up.src, up.kind, up.count, result)

    def _finish(self, src, kind, count, result) -> None:
        self._last_upload = (src, int(kind), count, result, self.clock())
        self._ack(src, kind, result)

    def _install(self, kind: MissionType, items: list) -> None:
        self.store.replace(kind, items)
        if kind is not MissionType.MISSION:
            self._on_current(self.store.current)   # replace() only announces for missions
        log.info("%s: %d items installed", kind.name.lower(), len(items))

    def _validate(self, msg, kind: MissionType):
        """(MissionItem, 0) or (None, MAV_MISSION_RESULT error)."""
        frame = msg.frame
        is_float = msg.get_type() == "MISSION_ITEM"
        if frame not in SUPPORTED_FRAMES:
            return None, M.MAV_MISSION_UNSUPPORTED_FRAME
        allowed = {MissionType.MISSION: self.mission_commands, MissionType.FENCE: FENCE_COMMANDS,
                   MissionType.RALLY: RALLY_COMMANDS}[kind]
        if msg.command not in allowed:
            return None, M.MAV_MISSION_UNSUPPORTED
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        for i, v in enumerate(params):
            if math.isinf(v):                       # NaN means "unchanged/default" in MAVLink
                return None, M.MAV_MISSION_INVALID_PARAM1 + i
        if msg.command in _POLYGON and not (math.isfinite(msg.param1) and msg.param1 >= 3
                                            and msg.param1 == int(msg.param1)):
            return None, M.MAV_MISSION_INVALID_PARAM1         # vertex count of the polygon
        if msg.command in _CIRCLE and not (math.isfinite(msg.param1) and msg.param1 > 0):
            return None, M.MAV_MISSION_INVALID_PARAM1         # circle radius
        if msg.autocontinue not in (0, 1):
            return None, M.MAV_MISSION_INVALID
        x, y, z = msg.x, msg.y, msg.z
        if is_float:
            if frame in GLOBAL_FRAMES:
                if not (math.isfinite(x) and math.isfinite(y)):
                    return None, (M.MAV_MISSION_INVALID_PARAM5_X if not math.isfinite(x)
                                  else M.MAV_MISSION_INVALID_PARAM6_Y)
                x, y = int(round(x * 1e7)), int(round(y * 1e7))
                frame = _INT_FRAME.get(frame, frame)
            else:
                if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > 2 ** 31:
                    return None, M.MAV_MISSION_INVALID_PARAM5_X
                x, y = int(x), int(y)
        if frame in GLOBAL_FRAMES:
            if not -900000000 <= x <= 900000000:
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            if not -1800000000 <= y <= 1800000000:
                return None, M.MAV_MISSION_INVALID_PARAM6_Y
            if not math.isfinite(z):
                return None, M.MAV_MISSION_INVALID_PARAM7
        elif math.isinf(z):
            return None, M.MAV_MISSION_INVALID_PARAM7
        return MissionItem(seq=msg.seq, frame=frame, command=msg.command, param1=msg.param1,
                           param2=msg.param2, param3=msg.param3, param4=msg.param4, x=int(x),
                           y=int(y), z=z, autocontinue=msg.autocontinue,
                           mission_type=int(kind)), 0

    def _on_request_list(self, msg, src) -> None:
        kind = self._kind(msg.mission_type)
        if kind is None:
            self._ack(src, msg.mission_type, M.MAV_MISSION_UNSUPPORTED)
            return
        items = list(self.store.items(kind))
        key = (src.sysid, src.compid, int(kind))
        if items:
            self._downloads[key] = _Download(items, self.clock())
        else:
            self._downloads.pop(key, None)
        self.out.reply(src, self.mav.mission_count_encode(src.sysid, src.compid, len(items),
                                                          int(kind)))

    def _on_request(self, msg, src) -> None:
        kind = self._kind(msg.mission_type)
        if kind is None:
            self._ack(src, msg.mission_type, M.MAV_MISSION_UNSUPPORTED)
            return
        dl = self._downloads.get((src.sysid, src.compid, int(kind)))
        if dl is not None:
            dl.active_s = self.clock()
            items = dl.items
        else:
            items = self.store.items(kind)
        if not 0 <= msg.seq < len(items):
            self._ack(src, kind, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        current = int(kind is MissionType.MISSION and msg.seq == self.store.current)
        self.out.reply(src, self.mav.mission_item_int_encode(
            src.sysid, src.compid, msg.seq, it.frame, it.command, current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, int(kind)))

    def _on_clear(self, msg, src) -> None:
        if msg.mission_type == TYPE_ALL:
            kinds = list(MissionType)
        else:
            kind = self._kind(msg.mission_type)
            if kind is None:
                self._ack(src, msg.mission_type, M.MAV_MISSION_UNSUPPORTED)
                return
            kinds = [kind]
        if self.upload is not None and self.upload.kind in kinds:
            self.upload = None
        for kind in kinds:
            self._install(kind, [])
        self._ack(src, msg.mission_type, M.MAV_MISSION_ACCEPTED)

    # --- current item and progress --------------------------------------------------------
    def set_current(self, seq) -> tuple[bool, str]:
        n = len(self.store.mission)
        if not (isinstance(seq, int) and 0 <= seq < n):
            return False, f"Set current item {seq} refused: mission has {n} items"
        self.store.set_current(seq)
        return True, ""

    def current_msg(self):
        store = self.store
        n = len(store.mission)
        state, mode = (None, None)
        if self.mission_state_fn is not None:
            state, mode = self.mission_state_fn()
        if state is None:
            state = M.MISSION_STATE_NO_MISSION if n == 0 else M.MISSION_STATE_NOT_STARTED
        return self.mav.mission_current_encode(min(store.current, 65535), n if n else 65535,
                                               state, mode or 0)

    def _on_current(self, _seq) -> None:
        self.out.broadcast(self.current_msg())

    def _on_reached(self, seq) -> None:
        self.out.broadcast(self.mav.mission_item_reached_encode(int(seq)))

    def tick(self) -> None:
        now = self.clock()
        up = self.upload
        if up is not None and now - up.requested_s >= ITEM_TIMEOUT_S:
            if up.retries >= RETRIES:
                self.timeouts += 1
                self.upload = None
                log.warning("mission upload timed out at item %d of %d", len(up.items), up.count)
                self._finish(up.src, up.kind, up.count, M.MAV_MISSION_OPERATION_CANCELLED)
            else:
                up.retries += 1
                self._request(up)
        if self._downloads:
            for key in [k for k, d in self._downloads.items()
                        if now - d.active_s > DOWNLOAD_IDLE_S]:
                del self._downloads[key]
