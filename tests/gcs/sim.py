"""The ground-station tests' vehicle and a pymavlink ground station.

:class:`Sim` is the plugin's :class:`gcs_tools.testing.SitlVehicle` (``quadsitl up
--lockstep --estimator truth``) on a fixed instance (ports 4560+i, 14540+i,
14580+i, 18570+i), with its own state directory, so nothing touches a user's
``~/.local/state`` and modules cannot collide.  :class:`Gcs` is a pymavlink
``mavutil`` connection with the waits the tests need, the client a user's script is.
"""

from __future__ import annotations

import math
import os
import random
import socket
import struct
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")       # pymavlink's mavutil: MAVLink 2 ...
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

from gcs_tools.testing import SitlVehicle  # noqa: E402

mavutil.set_dialect("all")                     # ... with the dialect the autopilot uses

REPO = Path(__file__).resolve().parents[2]
M = mavlink


def env(state_dir: Path) -> dict:
    """The environment for a further ground tool run beside the vehicle."""
    return dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1",
                QUADSITL_STATE_DIR=str(state_dir))


class Sim:
    """``quadsitl up --lockstep --estimator truth`` as instance ``instance``, with
    ``autopilot_args`` passed to the autopilot and ``up_args`` to ``quadsitl up``
    (``lockstep=False``: real time)."""

    def __init__(self, run_dir: Path, instance: int, *autopilot_args: str,
                 state_dir: Path | None = None, up_args: tuple = (), estimator: str = "truth",
                 lockstep: bool = True, signing_key: bytes | None = None):
        self.run_dir = Path(run_dir)
        self.instance = instance
        self.vehicle = SitlVehicle(
            self.run_dir, estimator=estimator, instance=instance, state_dir=state_dir,
            lockstep=lockstep, signing_key=signing_key,
            up_args=(*up_args, *[f"--autopilot-arg={a}" for a in autopilot_args]))
        self.state_dir = self.vehicle.state_dir
        self.sysid = 1 + instance
        self.api_port = 14540 + instance       # where the autopilot sends (we listen)
        self.api_local = 14580 + instance      # where the autopilot listens
        self.gcs_local = 18570 + instance
        self.hil_port = 4560 + instance

    def __enter__(self) -> "Sim":
        try:
            self.vehicle.start()
        except Exception as exc:
            raise RuntimeError(f"quadsitl up did not come up: {exc}\n{self.logs()}") from exc
        return self

    def __exit__(self, *exc) -> None:
        self.vehicle.close()

    @property
    def proc(self):
        return self.vehicle.proc

    def alive(self) -> bool:
        return self.vehicle.proc is not None and self.vehicle.proc.poll() is None

    def logs(self) -> str:
        return self.vehicle.log_tail(25)

    def autopilot_hil_port(self) -> int | None:
        """The autopilot's HIL socket, as the plant logged it."""
        for line in (self.run_dir / "plant.log").read_text().splitlines():
            if "autopilot at" in line:
                return int(line.rsplit(":", 1)[1])
        return None

    def gcs(self, how: str = "udpin", source_system: int = 255, **kw) -> "Gcs":
        if how == "udpin":
            url = f"udpin:127.0.0.1:{self.api_port}"
        elif how == "udpout-gcs":
            url = f"udpout:127.0.0.1:{self.gcs_local}"
        else:
            url = how
        return Gcs(url, self.sysid, source_system, **kw)


class Gcs:
    """A pymavlink ground station with the waits the tests need (wall-clock time-outs)."""

    def __init__(self, url: str, target_system: int, source_system: int = 255,
                 source_component: int = 190):
        self.m = mavutil.mavlink_connection(url, source_system=source_system,
                                            source_component=source_component, dialect="all")
        self.target = target_system
        self.mav = self.m.mav
        self._beat_at = -1e9
        self.beat()

    def beat(self) -> None:
        """A ground station's 1 Hz heartbeat (without it the vehicle's datalink-loss failsafe
        would fire, as it should), sent from the receive loop when due."""
        now = time.monotonic()
        if now - self._beat_at >= 1.0:
            self._beat_at = now
            self.heartbeat()

    def close(self) -> None:
        self.m.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, types=None, timeout: float = 5.0, cond=None, comp: int | None = 1):
        """The next message of ``types`` from the vehicle (component ``comp``), or None."""
        deadline = time.monotonic() + timeout
        while True:
            self.beat()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.m.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if m is None or m.get_srcSystem() != self.target:
                continue
            if comp is not None and m.get_srcComponent() != comp:
                continue
            if cond is None or cond(m):
                return m

    def drain(self, seconds: float = 0.2) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.beat()
            self.m.recv_match(blocking=True, timeout=0.05)

    def command(self, command: int, *params, comp: int = 1, confirmation: int = 0,
                timeout: float = 3.0, retries: int = 3):
        """COMMAND_LONG with the spec's retransmission; the final COMMAND_ACK or None."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            self.mav.command_long_send(self.target, comp, command, confirmation + attempt, *p)
            ack = self.recv("COMMAND_ACK", timeout, lambda a: a.command == command and
                            a.result != M.MAV_RESULT_IN_PROGRESS, comp=comp)
            if ack is not None:
                return ack
        return None

    def wait(self, predicate, timeout: float = 30.0, types=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(types, timeout=0.5)
            if m is not None and predicate(m):
                return m
        return None

    def mode(self, timeout: float = 3.0) -> str | None:
        hb = self.recv("HEARTBEAT", timeout)
        return mavutil.mode_string_v10(hb) if hb else None

    # --- mission client (the spec's GCS side, with its own retransmissions) -----------------
    def upload(self, items, kind: int = 0, timeout: float = 60.0, item_timeout: float = 0.25):
        """Upload MISSION_ITEM_INT messages; the final MISSION_ACK type (or None)."""
        deadline = time.monotonic() + timeout
        self.mav.mission_count_send(self.target, 1, len(items), kind)
        sent_at, last = time.monotonic(), None
        while time.monotonic() < deadline:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 0.05)
            now = time.monotonic()
            if m is None:
                if now - sent_at > (item_timeout if last is not None else 1.5):
                    if last is None:
                        self.mav.mission_count_send(self.target, 1, len(items), kind)
                    else:
                        self.mav.send(last)
                    sent_at = now
                continue
            if m.mission_type != kind:
                continue
            if m.get_type() == "MISSION_ACK":
                return m.type
            last = items[m.seq]
            self.mav.send(last)
            sent_at = now
        return None

    def download(self, kind: int = 0, timeout: float = 60.0, item_timeout: float = 0.25):
        deadline = time.monotonic() + timeout
        count = None
        while count is None and time.monotonic() < deadline:
            self.mav.mission_request_list_send(self.target, 1, kind)
            m = self.recv("MISSION_COUNT", 1.5, lambda c: c.mission_type == kind)
            count = m.count if m else None
        got = []
        while count is not None and len(got) < count and time.monotonic() < deadline:
            self.mav.mission_request_int_send(self.target, 1, len(got), kind)
            m = self.recv("MISSION_ITEM_INT", item_timeout,
                          lambda i: i.seq == len(got) and i.mission_type == kind)
            if m is not None:
                got.append(m)
        if count is None or len(got) < count:
            return None
        self.mav.mission_ack_send(self.target, 1, M.MAV_MISSION_ACCEPTED, kind)
        return got

    def params(self, timeout: float = 20.0, comp: int = 1) -> dict:
        """The full parameter list (re-requesting missing indexes)."""
        got, count = {}, None
        self.mav.param_request_list_send(self.target, comp)
        deadline = time.monotonic() + timeout
        quiet_since = time.monotonic()
        while time.monotonic() < deadline and (count is None or len(got) < count):
            m = self.recv("PARAM_VALUE", 0.3, comp=comp)
            if m is None:
                if count is not None and time.monotonic() - quiet_since > 1.0:
                    for idx in set(range(count)) - {v.param_index for v in got.values()}:
                        self.mav.param_request_read_send(self.target, comp, b"", idx)
                    quiet_since = time.monotonic()
                continue
            quiet_since = time.monotonic()
            count = m.param_count
            got[m.param_id] = m
        return got


def mission_items(mav, target, n: int, lat0=50.2885, lon0=18.6773, kind: int = 0):
    """``n`` MISSION_ITEM_INT around home: a takeoff, waypoints, a landing (varied params)."""
    items = []
    for seq in range(n):
        if kind == 2:
            cmd, frame = M.MAV_CMD_NAV_RALLY_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        elif seq == 0:
            cmd, frame = M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        elif seq == n - 1:
            cmd, frame = M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        elif seq % 5 == 3:
            cmd, frame = M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION
        else:
            cmd, frame = M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        ang = 2 * math.pi * seq / max(n, 1)
        x = int(round((lat0 + 2e-4 * math.cos(ang)) * 1e7)) if frame != M.MAV_FRAME_MISSION else 0
        y = int(round((lon0 + 3e-4 * math.sin(ang)) * 1e7)) if frame != M.MAV_FRAME_MISSION else 0
        p = (0.0, 1.5 + 0.1 * seq, 0.0, math.nan) if cmd != M.MAV_CMD_DO_CHANGE_SPEED else \
            (1.0, 2.0, -1.0, 0.0)
        items.append(mav.mission_item_int_encode(target, 1, seq, frame, cmd, 0, 1, *p, x, y,
                                                 5.0 + 0.25 * seq, kind))
    return items


def same_item(a, b) -> bool:
    fields = ("seq", "frame", "command", "autocontinue", "x", "y", "mission_type")
    floats = ("param1", "param2", "param3", "param4", "z")

    def eq(u, v):          # as float32, the wire's type
        f32 = struct.Struct("<f")
        return (math.isnan(u) and math.isnan(v)) or f32.pack(u) == f32.pack(v)
    return all(getattr(a, f) == getattr(b, f) for f in fields) and \
        all(eq(getattr(a, f), getattr(b, f)) for f in floats)


class LossyProxy:
    """A UDP relay that drops a fraction of the datagrams in each direction (seeded)."""

    def __init__(self, target, loss: float = 0.3, seed: int = 1):
        self.target = target
        self.loss = loss
        self.rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.client = None
        self.passed = [0, 0]
        self.dropped = [0, 0]
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import select
        while self.running:
            r, _, _ = select.select([self.front, self.back], [], [], 0.1)
            for s in r:
                data, addr = s.recvfrom(65535)
                up = s is self.front
                if up:
                    self.client = addr
                k = 0 if up else 1
                if self.rng.random() < self.loss:
                    self.dropped[k] += 1
                    continue
                self.passed[k] += 1
                if up:
                    self.back.sendto(data, self.target)
                elif self.client is not None:
                    self.front.sendto(data, self.client)

    def close(self) -> None:
        self.running = False
        self.thread.join(2)
        self.front.close()
        self.back.close()
