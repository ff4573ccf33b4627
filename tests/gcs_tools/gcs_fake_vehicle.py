"""A small fake vehicle over real UDP, for unit tests of the ground tools' clients only.

It speaks the vehicle side of the mission protocol (mission, fence, rally),
the parameter protocol (typed, PX4's bytewise encoding) and answers
REQUEST_MESSAGE(HOME_POSITION); it heartbeats as a PX4 quadrotor.  It can drop
chosen messages to exercise the clients' retries.  The end-to-end tests fly
the real `quadsitl up --lockstep` instead.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import threading
import time
from collections import Counter

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

HOME = (50.2885, 18.6773, 250.0)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _bytewise(value, ptype):
    fmt = {mavlink.MAV_PARAM_TYPE_INT32: "<i", mavlink.MAV_PARAM_TYPE_UINT8: "<B",
           mavlink.MAV_PARAM_TYPE_INT8: "<b", mavlink.MAV_PARAM_TYPE_UINT16: "<H",
           mavlink.MAV_PARAM_TYPE_INT16: "<h", mavlink.MAV_PARAM_TYPE_UINT32: "<I"}.get(ptype)
    if fmt is None:
        return float(value)
    raw = struct.pack(fmt, int(value))
    return struct.unpack("<f", raw + bytes(4 - len(raw)))[0]


def _unbytewise(fvalue, ptype):
    fmt = {mavlink.MAV_PARAM_TYPE_INT32: "<i", mavlink.MAV_PARAM_TYPE_UINT8: "<B",
           mavlink.MAV_PARAM_TYPE_INT8: "<b", mavlink.MAV_PARAM_TYPE_UINT16: "<H",
           mavlink.MAV_PARAM_TYPE_INT16: "<h", mavlink.MAV_PARAM_TYPE_UINT32: "<I"}.get(ptype)
    if fmt is None:
        return struct.unpack("<f", struct.pack("<f", fvalue))[0]
    raw = struct.pack("<f", fvalue)
    return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]


DEFAULT_PARAMS = {
    "MPC_XY_VEL_MAX": (12.0, mavlink.MAV_PARAM_TYPE_REAL32),
    "MIS_TAKEOFF_ALT": (2.5, mavlink.MAV_PARAM_TYPE_REAL32),
    "BAT_LOW_THR": (0.15, mavlink.MAV_PARAM_TYPE_REAL32),
    "COM_RC_LOSS_T": (0.5, mavlink.MAV_PARAM_TYPE_REAL32),
    "SYS_AUTOSTART": (4001, mavlink.MAV_PARAM_TYPE_INT32),
    "NAV_DLL_ACT": (-3, mavlink.MAV_PARAM_TYPE_INT32),
    "SIM_TINY": (1e-7, mavlink.MAV_PARAM_TYPE_REAL32),
    "SYS_HAS_GPS": (1, mavlink.MAV_PARAM_TYPE_UINT8),
}


class FakeVehicle:
    """Run with ``with FakeVehicle(gcs_port) as v:``; the GCS listens on gcs_port."""

    def __init__(self, gcs_port: int, system_id: int = 1, component_id: int = 1,
                 drop: dict | None = None, params: dict | None = None,
                 read_only: tuple = (), fence_supported: bool = True,
                 reject_count: int | None = None):
        self.gcs = ("127.0.0.1", gcs_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.system_id = system_id
        self.component_id = component_id
        self.lists = {0: [], 1: [], 2: []}
        self.upload = None            # (mission_type, count, items so far)
        self.received = Counter()     # message type -> count (what the GCS sent us)
        self.arrivals = []            # (monotonic time, message type), in order
        self.sent = Counter()
        self.drop = Counter(drop or {})   # message type -> how many of ours to drop
        self.params = dict(DEFAULT_PARAMS if params is None else params)
        self.read_only = set(read_only)
        self.fence_supported = fence_supported
        self.reject_count = reject_count   # MAV_MISSION_RESULT for any MISSION_COUNT
        self.manual_control = []
        self.running = False
        self.thread = None

    # --- lifetime ---------------------------------------------------------------------
    def __enter__(self):
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.running = False
        self.thread.join(2)
        self.sock.close()

    # --- sending ----------------------------------------------------------------------
    def send(self, msg) -> None:
        kind = msg.get_type()
        if self.drop[kind] > 0:
            self.drop[kind] -= 1
            return
        self.sent[kind] += 1
        self.sock.sendto(msg.pack(self.mav), self.gcs)

    def _heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24,
            mavlink.MAV_STATE_STANDBY, 3))

    def _run(self) -> None:
        next_hb = 0.0
        while self.running:
            now = time.monotonic()
            if now >= next_hb:
                self._heartbeat()
                next_hb = now + 0.2
            r, _, _ = select.select([self.sock], [], [], 0.02)
            if not r:
                continue
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                self.received[m.get_type()] += 1
                self.arrivals.append((time.monotonic(), m.get_type()))
                self._handle(m)

    # --- services ---------------------------------------------------------------------
    def _ack(self, mtype, result) -> None:
        self.send(mavlink.MAVLink_mission_ack_message(255, 190, result, mtype))

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind == "MISSION_COUNT":
            if self.reject_count is not None:
                self._ack(m.mission_type, self.reject_count)
                return
            if m.mission_type == 1 and not self.fence_supported:
                self._ack(1, mavlink.MAV_MISSION_UNSUPPORTED)
                return
            self.upload = (m.mission_type, m.count, [])
            if m.count == 0:
                self.lists[m.mission_type] = []
                self.upload = None
                self._ack(m.mission_type, mavlink.MAV_MISSION_ACCEPTED)
            else:
                self.send(mavlink.MAVLink_mission_request_int_message(255, 190, 0,
                                                                      m.mission_type))
        elif kind == "MISSION_ITEM_INT" and self.upload is None:
            # the last item again after our ACK got lost: acknowledge again (as PX4 does)
            done = self.lists.get(m.mission_type) or []
            if done and m.seq == len(done) - 1:
                self._ack(m.mission_type, mavlink.MAV_MISSION_ACCEPTED)
        elif kind == "MISSION_ITEM_INT" and self.upload is not None:
            mtype, count, items = self.upload
            if m.mission_type != mtype:
                return
            if m.seq != len(items):
                self.send(mavlink.MAVLink_mission_request_int_message(255, 190, len(items),
                                                                      mtype))
                return
            items.append(m)
            if len(items) == count:
                self.lists[mtype] = items
                self.upload = None
                self._ack(mtype, mavlink.MAV_MISSION_ACCEPTED)
            else:
                self.send(mavlink.MAVLink_mission_request_int_message(255, 190, len(items),
                                                                      mtype))
        elif kind == "MISSION_REQUEST_LIST":
            if m.mission_type == 1 and not self.fence_supported:
                self._ack(1, mavlink.MAV_MISSION_UNSUPPORTED)
                return
            self.send(mavlink.MAVLink_mission_count_message(255, 190,
                                                            len(self.lists[m.mission_type]),
                                                            m.mission_type))
        elif kind == "MISSION_REQUEST_INT":
            items = self.lists[m.mission_type]
            if 0 <= m.seq < len(items):
                it = items[m.seq]
                self.send(mavlink.MAVLink_mission_item_int_message(
                    255, 190, m.seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                    it.param2, it.param3, it.param4, it.x, it.y, it.z, m.mission_type))
        elif kind == "MISSION_CLEAR_ALL":
            types = [0, 1, 2] if m.mission_type == 255 else [m.mission_type]
            for t in types:
                self.lists[t] = []
            self._ack(m.mission_type, mavlink.MAV_MISSION_ACCEPTED)
        elif kind == "COMMAND_LONG":
            if (m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                    and int(m.param1) == mavlink.MAVLINK_MSG_ID_HOME_POSITION):
                self.send(mavlink.MAVLink_command_ack_message(m.command, 0))
                lat, lon, alt = HOME
                self.send(mavlink.MAVLink_home_position_message(
                    int(round(lat * 1e7)), int(round(lon * 1e7)), int(alt * 1000), 0, 0, 0,
                    [1, 0, 0, 0], 0, 0, 0))
            elif (m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                    and int(m.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
                self.send(mavlink.MAVLink_command_ack_message(m.command, 0))
                self.send(mavlink.MAVLink_autopilot_version_message(
                    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                    0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0))
            else:
                self.send(mavlink.MAVLink_command_ack_message(m.command, 0))
        elif kind == "PARAM_REQUEST_LIST":
            names = sorted(self.params)
            for k, name in enumerate(names):
                self._param_value(name, k)
        elif kind == "PARAM_REQUEST_READ":
            names = sorted(self.params)
            name = m.param_id if m.param_index < 0 else (
                names[m.param_index] if m.param_index < len(names) else None)
            if isinstance(name, bytes):
                name = name.decode().rstrip("\0")
            if name in self.params:
                self._param_value(name, names.index(name))
        elif kind == "PARAM_SET":
            name = m.param_id.decode().rstrip("\0") if isinstance(m.param_id, bytes) \
                else m.param_id
            if name not in self.params:
                return
            _old, ptype = self.params[name]
            if name not in self.read_only:
                self.params[name] = (_unbytewise(m.param_value, ptype), ptype)
            self._param_value(name, sorted(self.params).index(name))
        elif kind == "MANUAL_CONTROL":
            self.manual_control.append((time.monotonic(), m.x, m.y, m.z, m.r))

    def _param_value(self, name: str, index: int) -> None:
        value, ptype = self.params[name]
        self.send(mavlink.MAVLink_param_value_message(name.encode(), _bytewise(value, ptype),
                                                      ptype, len(self.params), index))
