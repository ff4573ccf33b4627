"""Guided inputs from the ground: sticks, offboard setpoints, reposition.

MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT
and SET_ATTITUDE_TARGET are decoded here at the wire (frames, type masks,
finiteness) and handed to the Commander
(:class:`autopilot.vehicle_api.GuidedInputs`, and ``reposition`` of
:class:`autopilot.vehicle_api.VehicleCommands`):

- ``manual_control(x, y, z, r)``: MAVLink's axes as sent (x, y, r in
  [-1000, 1000], z 0..1000);
- ``set_position_target(p_ned, v_ned, yaw, yaw_rate)``: NED from home, m,
  m/s, rad, rad/s; None for what the type mask ignores (a vector with any
  ignored axis is None as a whole).  Offset and body frames
  (LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, BODY_FRD) are turned into
  absolute NED here;
- ``set_global_position_target(lat_deg, lon_deg, alt_m, v_ned, yaw, yaw_rate,
  relative_alt)``;
- ``set_attitude_target(q, body_rates, thrust)``;
- ``reposition(lat_deg, lon_deg, alt_m, yaw, relative_alt)`` for
  MAV_CMD_DO_REPOSITION (NaN keeps the current coordinate).

These messages have no acknowledgement: one the Commander refuses, or with
a non-finite value in a field its type mask uses, is dropped and counted.

Freshness: the Commander times the loss of sticks and setpoints
(COM_RC_LOSS_T, COM_OF_LOSS_T) on the plant's clock, which in lockstep may
run many times faster than the sender's wall-clock rate.  So while the last
input is younger than its time-out *on the wall clock*, :meth:`refresh`
hands it to the Commander again (every loop turn of the face's slow tick);
once it is older, the Commander's own time-out fires as it would in real
time.
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import CommanderApi, Outcome, VehicleHost

log = logging.getLogger(__name__)

M = mavlink
INT16_MAX = 32767

_LOCAL_FRAMES = {M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                 M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD}
_OFFSET_FRAMES = _LOCAL_FRAMES - {M.MAV_FRAME_LOCAL_NED}
_ROTATED_FRAMES = {M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD}
_GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
_RELATIVE = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


def _vector(values, mask: int, bits):
    """The 3-vector, or None when the mask ignores any axis; ValueError if not finite."""
    if any(mask & b for b in bits):
        return None
    vec = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in vec):
        raise ValueError("non-finite setpoint")
    return vec


def _scalar(value, ignored: bool):
    if ignored:
        return None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError("non-finite setpoint")
    return value


class GuidedService:
    def __init__(self, commander: CommanderApi, ap: VehicleHost, monitor):
        self.commander = commander
        self.ap = ap                     # its estimate: offset and body frames
        self.monitor = monitor
        self.accepted = 0
        self.dropped = 0
        self._last = {}                  # kind -> (Commander method, args) of the last accepted

    def _call(self, kind: str, fn, *args) -> bool:
        out = fn(*args)
        if isinstance(out, Outcome) and not out.ok:
            self.dropped += 1
            return False
        self.accepted += 1
        self._last[kind] = (fn, args)
        return True

    def refresh(self) -> None:
        """Re-send the last sticks and setpoint while they are fresh on the wall clock."""
        for kind, (fn, args) in list(self._last.items()):
            monitor_kind = "manual_control" if kind == "sticks" else "offboard"
            age = self.monitor.seconds_since(monitor_kind)
            if age is None or age > self.monitor.timeout(monitor_kind):
                del self._last[kind]
                continue
            fn(*args)

    # --- sticks ----------------------------------------------------------------------------
    def manual_control(self, msg) -> None:
        axes = (msg.x, msg.y, msg.z, msg.r)
        if any(a == INT16_MAX or not -1000 <= a <= 1000 for a in axes):
            self.dropped += 1          # INT16_MAX: axis invalid/unused (spec)
            return
        if self._call("sticks", self.commander.manual_control, *axes):
            self.monitor.on_manual_control()

    # --- offboard setpoints ----------------------------------------------------------------
    def position_target_local(self, msg) -> None:
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame not in _LOCAL_FRAMES:
            self.dropped += 1
            return
        try:
            p = _vector((msg.x, msg.y, msg.z), mask, (1, 2, 4))
            v = _vector((msg.vx, msg.vy, msg.vz), mask, (8, 16, 32))
            yaw = _scalar(msg.yaw, bool(mask & 1024))
            yaw_rate = _scalar(msg.yaw_rate, bool(mask & 2048))
        except ValueError:
            self.dropped += 1
            return
        if frame in _OFFSET_FRAMES:
            st = self.ap.state
            if st is None:
                self.dropped += 1
                return
            if frame in _ROTATED_FRAMES:            # rotate by the heading only
                q0, q1, q2, q3 = (float(x) for x in st.q_ned_b)
                psi = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
                c, s = math.cos(psi), math.sin(psi)
                if p is not None:
                    p = (c * p[0] - s * p[1], s * p[0] + c * p[1], p[2])
                if v is not None:
                    v = (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
            if p is not None:
                p = tuple(float(st.p_ned[k]) + p[k] for k in range(3))
        if self._call("offboard", self.commander.set_position_target, p, v, yaw, yaw_rate):
            self.monitor.on_offboard()

    def position_target_global(self, msg) -> None:
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame not in _GLOBAL_FRAMES:
            self.dropped += 1
            return
        try:
            p = _vector((msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt), mask, (1, 2, 4))
            v = _vector((msg.vx, msg.vy, msg.vz), mask, (8, 16, 32))
            yaw = _scalar(msg.yaw, bool(mask & 1024))
            yaw_rate = _scalar(msg.yaw_rate, bool(mask & 2048))
        except ValueError:
            self.dropped += 1
            return
        if p is None:
            ok = self._call("offboard", self.commander.set_position_target, None, v, yaw,
                            yaw_rate)
        else:
            if not (-90.0 <= p[0] <= 90.0 and -180.0 <= p[1] <= 180.0):
                self.dropped += 1
                return
            ok = self._call("offboard", self.commander.set_global_position_target, p[0], p[1],
                            p[2], v, yaw, yaw_rate, frame in _RELATIVE)
        if ok:
            self.monitor.on_offboard()

    def attitude_target(self, msg) -> None:
        mask = msg.type_mask
        try:
            q = None if mask & 128 else tuple(float(x) for x in msg.q)
            if q is not None and not all(math.isfinite(x) for x in q):
                raise ValueError("non-finite quaternion")
            rates = _vector((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), mask,
                            (1, 2, 4))
            thrust = _scalar(msg.thrust, bool(mask & 64))
        except ValueError:
            self.dropped += 1
            return
        if q is None or (thrust is not None and not 0.0 <= thrust <= 1.0):
            self.dropped += 1           # the flight logic flies attitudes, not rates alone
            return
        if self._call("offboard", self.commander.set_attitude_target, q, rates,
                      0.5 if thrust is None else thrust):
            self.monitor.on_offboard()

    # --- MAV_CMD_DO_REPOSITION -------------------------------------------------------------
    def reposition(self, cmd) -> Outcome:
        yaw = cmd.optional(4, -4 * math.pi, 4 * math.pi)
        lat, lon, alt = cmd.position()
        relative = cmd.is_int and cmd.frame in _RELATIVE
        nan = math.nan
        return self.commander.reposition(nan if lat is None else lat,
                                         nan if lon is None else lon,
                                         nan if alt is None else alt, yaw, relative)
