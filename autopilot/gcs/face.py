"""The autopilot's MAVLink face: links, router and services wired to one Autopilot.

::

    QGC, MAVProxy   -- udp --> GcsLink "gcs" --+
    MAVSDK, scripts -- udp --> GcsLink "api" --+-- signing, tlog, per datagram
                                               v
                                             Router --> CommandService --+
                                               |    --> ParamService     |
                 plant <-- HIL socket <--------+    --> MissionService   +--> Commander
                 plant --> Autopilot.hil_datagram   --> ModesService     |   (vehicle_api
                              `-> HilTap --> Router --> GuidedService ---+    .CommanderApi)
                                               |    --> LinkMonitor, TIMESYNC
                                               v
                                     ground stations (forwarded)

    on_idle: TelemetryService (HEARTBEAT, SYS_STATUS, ... per link), STATUSTEXT of
             the Commander's announcements, CURRENT_MODE on a mode change, protocol
             time-outs, PARAM list pacing, signing timestamps, tlog flush

Hooked into :meth:`autopilot.app.Autopilot.run` through its ``extra_sockets``
(the two ground-station links, each with its handler) and ``on_idle``; the
HIL link is tapped by a listener on the Autopilot's list
(:meth:`~autopilot.app.Autopilot.add_hil_listener`, :class:`.router.HilTap`).
Nothing here runs per control frame except that tap.

Its size (about 650 lines) is the wiring above plus one small handler per MAVLink
command the face serves (arm, takeoff, modes, home, fence, termination, ...), each
decoding its parameters and mapping an :class:`Outcome` to MAV_RESULT; the
protocols themselves (commands, parameters, missions, modes, guided, telemetry,
heartbeat, signing) live in their own modules of this package.

The face asks the vehicle only what :mod:`autopilot.vehicle_api`'s Protocols
name: the Autopilot as a :class:`~autopilot.vehicle_api.VehicleHost`, its
Commander as a :class:`~autopilot.vehicle_api.CommanderApi`, both given to the
constructor; every service gets what it uses as constructor arguments.
"""

from __future__ import annotations

import hashlib
import logging
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

from ..mavlink_io import DatagramTransport
from ..vehicle_api import CommanderApi, FlightMode, Outcome, Result, VehicleHost
from .clock import WallClock
from .commands import BadParam, CommandService, PlantCommand
from .guided import GuidedService
from .heartbeat import LinkMonitor, timesync_reply
from .identity import Identity
from .links import GcsLink, new_mav
from .missions import MissionService
from .modes import ModesService
from .outbox import Source
from .params import INT32, ParamRegistry, ParamService, ParamSpec, params_path
from .router import HilTap, Router
from .signing import SigningVerifier
from .telemetry import HilCache, TelemetryService, VehicleView, msg_id
from .tlog import Tlog

log = logging.getLogger(__name__)

M = mavlink
COMPONENT_ID = M.MAV_COMP_ID_AUTOPILOT1
FORCE_MAGIC = 21196                  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
STATUSTEXT_LEN = 50
SLOW_PERIOD_S = 0.02                 # protocol time-outs, link monitor, flushes
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7


@dataclass(frozen=True)
class GcsConfig:
    instance: int = 0
    identity: str = "px4"
    bind_host: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    signing_key: bytes | None = None
    run_dir: Path | None = None
    state_dir: str | None = None
    gcs_remote_port: int = 14550
    gcs_local_port: int | None = None        # default 18570 + instance
    api_remote_port: int | None = None       # default 14540 + instance
    api_local_port: int | None = None        # default 14580 + instance
    persist_params: bool = True


def software_version() -> tuple[str, int]:
    """(text, AUTOPILOT_VERSION encoding major<<24|minor<<16|patch<<8|type)."""
    try:
        from importlib.metadata import version
        text = version("quadsitl")
    except Exception:                                    # noqa: BLE001
        text = "0.0.0"
    return text, _encode_version(text)


def _encode_version(text: str) -> int:
    parts = []
    for piece in text.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    parts += [0] * (3 - len(parts))
    release = all(p.isdigit() for p in text.split(".")[:3]) and text.count(".") == 2
    kind = M.FIRMWARE_VERSION_TYPE_OFFICIAL if release else M.FIRMWARE_VERSION_TYPE_DEV
    major, minor, patch = (min(p, 255) for p in parts[:3])
    return (major << 24) | (minor << 16) | (patch << 8) | kind


class GcsFace:
    """Everything the autopilot says to and hears from ground stations."""

    def __init__(self, ap: VehicleHost, cfg: GcsConfig = GcsConfig(), clock=None,
                 transports: Mapping[str, DatagramTransport] | None = None):
        """``transports``: the wire of the "gcs" and "api" links (default UDP sockets on
        the configured ports; the in-process loop passes memory ones)."""
        self.ap = ap
        self.cfg = cfg
        self.clock = clock or WallClock()
        self.commander: CommanderApi = ap.commander
        cm = self.commander
        self.system_id = ap.system_id
        self.identity = Identity(cfg.identity)
        self.mav = new_mav(self.system_id, COMPONENT_ID)      # encoder for every service
        i = cfg.instance
        self.verifier = SigningVerifier(cfg.signing_key) if cfg.signing_key else None
        self.tlog = Tlog(Path(cfg.run_dir) / "gcs.tlog") if cfg.run_dir else None
        self.links = []
        ports = {"gcs": (18570 + i if cfg.gcs_local_port is None else cfg.gcs_local_port,
                         cfg.gcs_remote_port),
                 "api": (14580 + i if cfg.api_local_port is None else cfg.api_local_port,
                         14540 + i if cfg.api_remote_port is None else cfg.api_remote_port)}
        try:
            for index, kind in enumerate(("gcs", "api")):
                local, remote = ports[kind]
                self.links.append(GcsLink(index, kind, cfg.bind_host, local,
                                          (cfg.remote_host, remote), self.system_id,
                                          COMPONENT_ID, self.clock, self.verifier, self.tlog,
                                          transport=(transports or {}).get(kind)))
        except OSError:
            for link in self.links:
                link.close()
            if self.tlog:
                self.tlog.close()
            raise
        self.router = Router(self.system_id, COMPONENT_ID,
                             tuple(link.index for link in self.links))
        self.stats = {"handler_errors": 0, "from_self": 0, "ignored": 0, "signing_setup": 0}

        # Parameters: the registry the Commander and the flight logic read.
        path = params_path(i, cfg.state_dir) if cfg.persist_params else None
        counters = {
            "QS_RX_BAD": (ParamSpec("QS_RX_BAD", INT32, 0, 0, 2 ** 31 - 1, "",
                                    "Ground links: garbage, bad-CRC and unknown-id frames",
                                    readonly=True),
                          lambda: sum(l.counters.bad_frames + l.counters.unknown_ids
                                      for l in self.links)),
            "QS_RX_SIGREJ": (ParamSpec("QS_RX_SIGREJ", INT32, 0, 0, 2 ** 31 - 1, "",
                                       "Ground links: frames refused by signing", readonly=True),
                             lambda: sum(l.counters.signing_rejected for l in self.links)),
            "QS_RX_DROP": (ParamSpec("QS_RX_DROP", INT32, 0, 0, 2 ** 31 - 1, "",
                                     "Ground links: valid messages dropped (not for us, "
                                     "unroutable, unusable)", readonly=True),
                           lambda: self.dropped_messages()),
        }
        self.params = ParamRegistry(None, path, counters)
        # A damaged parameter file: said to every ground station (at start and to each one
        # first heard later) and to the user of `quadsitl up` (the ready file).
        self._notices = [f"Params: {text}" for text in self.params.problems]
        self._notices_due = bool(self._notices)
        ap.notices.extend(self._notices)
        cm.use_parameters(self.params)
        self._sync_params()
        self.params.on_change(lambda name, value: self._sync_params())

        # Services.
        self.commands = CommandService(self.clock, self, self.mav)
        self.param_service = ParamService(self.params, self, self.identity.param_bytewise, self.mav)
        self.missions = MissionService(cm.missions, self.clock, self, self.mav,
                                       mission_state=cm.mission_state)
        self.modes = ModesService(self.identity, cm, self, self.mav)
        self.monitor = LinkMonitor(self.clock, self.params, cm)
        self.guided = GuidedService(cm, ap, self.monitor)
        self.hil_cache = HilCache()
        self.view = VehicleView(ap, cm, self.identity, self.mav, self.hil_cache, self.clock,
                                self.params, modes=self.modes, missions=self.missions,
                                version=self.autopilot_version, comm_errors=self._comm_errors)
        self.telemetry = TelemetryService(self.clock, self, self.view,
                                          {link.index: link.kind for link in self.links})
        self.tap = HilTap(ap.plant_addr, self.hil_cache, self._from_plant,
                          self.router.hil_components, self.clock)
        ap.add_hil_listener(self.tap)
        self._plant_commands: dict[int, PlantCommand] = {}
        self._next_slow = -math.inf
        self._statustext_id = 0
        self._mode_sent = cm.mode
        self._armed_sent = cm.armed
        self._landed_sent = cm.landed_state
        self._gaps_sent = 0
        self._register_commands()
        self._dispatch = {
            "HEARTBEAT": self.monitor.on_heartbeat,
            "COMMAND_LONG": self.commands.handle, "COMMAND_INT": self.commands.handle,
            "PARAM_REQUEST_LIST": self.param_service.handle,
            "PARAM_REQUEST_READ": self.param_service.handle,
            "PARAM_SET": self.param_service.handle,
            "TIMESYNC": self._on_timesync, "SET_MODE": self._on_set_mode,
            "MANUAL_CONTROL": lambda m, s: self.guided.manual_control(m),
            "SET_POSITION_TARGET_LOCAL_NED": lambda m, s: self.guided.position_target_local(m),
            "SET_POSITION_TARGET_GLOBAL_INT": lambda m, s: self.guided.position_target_global(m),
            "SET_ATTITUDE_TARGET": lambda m, s: self.guided.attitude_target(m),
            "SETUP_SIGNING": self._on_setup_signing,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        for kind in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                     "MISSION_SET_CURRENT"):
            self._dispatch[kind] = self.missions.handle
        log.info("MAVLink face: identity %s; %s; %d parameters (%s); signing %s; tlog %s",
                 self.identity.name,
                 ", ".join(f"{l.kind} link {l.address[0]}:{l.address[1]} -> "
                           f"{l.remote[0]}:{l.remote[1]}" for l in self.links),
                 len(self.params), path if path else "not persisted",
                 "on" if self.verifier else "off", self.tlog.path if self.tlog else "off")

    # --- the Autopilot.run() hooks ------------------------------------------------------------
    def extra_sockets(self) -> list:
        return [(link, self._handler(link)) for link in self.links]

    def _handler(self, link):
        def handle(msgs, addr):
            self.handle_gcs(link.index, msgs, addr)
        return handle

    def on_idle(self) -> None:
        """Called once per loop turn: everything the face does on its own."""
        if self._notices_due:
            self._notices_due = False
            for text in self._notices:
                self.statustext(M.MAV_SEVERITY_CRITICAL, text)
        if self.param_service._streams:
            self.param_service.tick()
        if self.commander.announcements:
            self._drain_announcements()
        cm = self.commander
        # At once on a change, besides their 1 Hz wall-clock streams, which miss a short
        # state, the more so in a lockstep run 15 times faster than real time: HEARTBEAT
        # (mode and arming, as ground stations read them) with CURRENT_MODE, and
        # EXTENDED_SYS_STATE (landed state: MAVSDK's in_air).
        if cm.mode is not self._mode_sent or cm.armed != self._armed_sent:
            if cm.mode is not self._mode_sent:
                self.broadcast(self.modes.current_mode_msg())
            self._mode_sent, self._armed_sent = cm.mode, cm.armed
            self.broadcast(self.view.heartbeat())
        if self.ap.sensor_gaps != self._gaps_sent:   # a sensor gap: its SYS_STATUS now
            self._gaps_sent = self.ap.sensor_gaps
            self.broadcast(self.view.sys_status())
        if cm.landed_state != self._landed_sent:
            self._landed_sent = cm.landed_state
            self.broadcast(self.view.extended_sys_state())
        # HOME_POSITION at once when home moves (arming, DO_SET_HOME), as PX4 does: before
        # any GLOBAL_POSITION_INT whose relative_alt already counts from the new home
        home = cm.home
        if home != self._home_sent:
            self._home_sent = home
            msg = self.view.home_position()
            if msg is not None:
                self.broadcast(msg)
        now = self.clock()
        if now >= self._next_slow:
            self._next_slow = now + SLOW_PERIOD_S
            self.commands.tick()
            self.missions.tick()
            self.monitor.tick()
            self._send_readiness_change()
            self.guided.refresh()
            for link in self.links:
                link.refresh_signing()
            if self.tlog is not None:
                self.tlog.flush()
        self.telemetry.tick()

    _readiness_sent = None
    _home_sent = None

    def _send_readiness_change(self) -> None:
        """SYS_STATUS and HOME_POSITION at once when the readiness changes (estimate
        usable, arming would pass): see VehicleView.readiness.  The heartbeat keeps its
        1 Hz (its system_status follows within a period)."""
        now = self.view.readiness()
        if now == self._readiness_sent:
            return
        self._readiness_sent = now
        for msg in (self.view.sys_status(), self.view.home_position()):
            if msg is not None:
                self.broadcast(msg)

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self.tlog is not None:
            self.tlog.close()
        log.info("MAVLink face: %s", self.summary())

    def summary(self) -> str:
        c = [l.counters for l in self.links]
        return (f"{sum(x.datagrams for x in c)} datagrams in, {sum(x.messages for x in c)} "
                f"messages accepted, {sum(x.bad_frames for x in c)} bad frames, "
                f"{sum(x.unknown_ids for x in c)} unknown ids, "
                f"{sum(x.signing_rejected for x in c)} refused by signing, "
                f"{self.dropped_messages()} dropped, {self.tap.foreign} foreign HIL datagrams, "
                f"{sum(x.sent for x in c)} datagrams out")

    def dropped_messages(self) -> int:
        return (self.router.unroutable + self.stats["from_self"] + self.stats["handler_errors"]
                + self.guided.dropped + self.stats["signing_setup"])

    # --- outbox -----------------------------------------------------------------------------
    def reply(self, src, msg) -> None:
        self.links[src.link].send(msg, src.addr)

    def link_broadcast(self, link, msg) -> None:
        self.links[link].send(msg)

    def broadcast(self, msg) -> None:
        for link in self.links:
            link.send(msg)

    def statustext(self, severity: int, text: str) -> None:
        data = text.encode("utf-8", "replace")
        if len(data) <= STATUSTEXT_LEN:
            self.broadcast(self.mav.statustext_encode(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[k:k + STATUSTEXT_LEN] for k in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")          # the terminating empty chunk of an exact multiple
        for seq, chunk in enumerate(chunks[:256]):
            self.broadcast(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq))

    def to_plant(self, msg) -> None:
        self.ap.hil.send(msg, self.ap.plant_addr)

    def _drain_announcements(self) -> None:
        queue = self.commander.announcements
        while queue:
            severity, text = queue.popleft()
            self.statustext(severity, text)

    # --- incoming from the ground -------------------------------------------------------------
    def handle_gcs(self, link: int, msgs, addr) -> None:
        now = self.clock()
        for m in msgs:
            src = Source(link, addr, m.get_srcSystem(), m.get_srcComponent())
            if src.sysid == self.system_id and src.compid == COMPONENT_ID:
                self.stats["from_self"] += 1          # our own frames echoed back
                continue
            if self._notices and src.sysid not in self.router.systems:
                self._notices_due = True      # a ground station we had not heard yet
            self.router.learn(src, now)
            here, links, plant = self.router.from_gcs(m, src)
            for other in links:
                self.links[other].forward(m)
            if plant and here and m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and \
                    m.command == M.MAV_CMD_INJECT_FAILURE:
                plant = False                  # we carry it out through the plant ourselves
            if plant and not here and m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and \
                    m.command == M.MAV_CMD_INJECT_FAILURE and not self._failure_enabled():
                plant = False                  # to the plant's component, but switched off
                self._deny_as(m.target_component, m, src)
            if plant:
                self.router.to_plant += 1
                self.ap.hil.sendto(bytes(m.get_msgbuf()), self.ap.plant_addr)
            if here:
                handler = self._dispatch.get(m.get_type())
                if handler is None:
                    self.stats["ignored"] += 1
                    continue
                try:
                    handler(m, src)
                except Exception:                     # noqa: BLE001 - never die on a peer's input
                    self.stats["handler_errors"] += 1
                    log.exception("dropped %s from %s", m.get_type(), addr)

    def _from_plant(self, m) -> None:
        here, links = self.router.from_plant(m)
        if here:
            if m.get_type() == "COMMAND_ACK":
                pending = self._plant_commands.pop(m.command, None)
                if pending is not None:
                    pending.on_ack(m.result)
            return
        for link in links:
            self.router.to_gcs += 1
            self.links[link].forward(m)

    def _on_timesync(self, msg, src) -> None:
        reply = timesync_reply(self.mav, msg, max(self.ap.last_frame_us, 0) * 1000)
        if reply is not None:
            self.reply(src, reply)

    def _on_set_mode(self, msg, src) -> None:
        if msg.target_system != self.system_id:
            return
        self._report(self.modes.on_set_mode(msg))

    def _on_setup_signing(self, msg, src) -> None:
        # Keys are set with --signing-key on the vehicle, never over the link.
        self.stats["signing_setup"] += 1
        self.statustext(M.MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: key is set at start-up")

    def _on_ftp(self, msg, src) -> None:
        """No MAVLink FTP here (the capability bit says so): NAK every request at once, so
        MAVProxy and QGroundControl fall back to the parameter protocol without waiting for
        their FTP time-outs."""
        if msg.target_system != self.system_id or msg.target_component not in (0, COMPONENT_ID):
            return
        req = bytes(msg.payload)
        if len(req) < 12 or req[3] == FTP_NAK:
            return
        seq = (int.from_bytes(req[0:2], "little") + 1) & 0xFFFF
        # seq, session, opcode NAK, size 1, req_opcode, burst_complete, padding, offset, data
        payload = (seq.to_bytes(2, "little") + bytes([req[2], FTP_NAK, 1, req[3], 0, 0])
                   + bytes(4) + bytes([FTP_ERR_UNKNOWN_COMMAND]))
        self.reply(src, self.mav.file_transfer_protocol_encode(
            0, src.sysid, src.compid, list(payload.ljust(251, b"\0"))))

    def _report(self, outcome: Outcome) -> Outcome:
        """STATUSTEXT for a refusal the Commander did not announce itself."""
        if outcome is None:
            return Outcome(Result.FAILED, "no outcome")
        if not outcome.ok and outcome.reason and not any(
                text == outcome.reason for _, text in self.commander.announcements):
            self.statustext(M.MAV_SEVERITY_WARNING, outcome.reason)
        return outcome

    # --- parameters in the Commander ------------------------------------------------------------
    def _sync_params(self) -> None:
        self.commander.battery_min_v = float(self.params.get("QS_ARM_VBAT_MIN"))

    def _comm_errors(self):
        c = [l.counters for l in self.links]
        datagrams = sum(x.datagrams for x in c)
        bad = sum(x.bad_frames + x.unknown_ids + x.signing_rejected for x in c)
        return (10000 * bad // datagrams if datagrams else 0), bad

    # --- AUTOPILOT_VERSION -------------------------------------------------------------------
    def capabilities(self) -> int:
        # offboard setpoints are part of the vehicle's contract (vehicle_api.GuidedInputs)
        return (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | self.identity.param_capability
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)

    def uid(self) -> tuple[int, list]:
        digest = hashlib.sha256(f"quadsitl instance {self.cfg.instance}".encode()).digest()
        return int.from_bytes(digest[:8], "little"), list(digest[8:26])

    def autopilot_version(self):
        _, flight = software_version()
        py = sys.version_info
        os_version = (py.major << 24) | (py.minor << 16) | (py.micro << 8) | \
            M.FIRMWARE_VERSION_TYPE_OFFICIAL
        uid, uid2 = self.uid()
        return self.mav.autopilot_version_encode(
            self.capabilities(), flight, 0, os_version, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            uid, uid2)

    # --- commands ------------------------------------------------------------------------------
    def _register_commands(self) -> None:
        reg = self.commands.register
        cm = self.commander
        reg(M.MAV_CMD_COMPONENT_ARM_DISARM, self._cmd_arm)
        reg(M.MAV_CMD_NAV_TAKEOFF, self._cmd_takeoff)
        reg(M.MAV_CMD_NAV_LAND, lambda c: self._report(cm.land()))
        reg(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, lambda c: self._report(cm.return_to_launch()))
        reg(M.MAV_CMD_DO_SET_MODE, lambda c: self._report(self.modes.do_set_mode(c)))
        reg(M.MAV_CMD_DO_SET_STANDARD_MODE,
            lambda c: self._report(self.modes.do_set_standard_mode(c)))
        reg(M.MAV_CMD_MISSION_START, self._cmd_mission_start)
        reg(M.MAV_CMD_DO_PAUSE_CONTINUE, self._cmd_pause_continue)
        reg(M.MAV_CMD_DO_SET_MISSION_CURRENT, self._cmd_set_mission_current)
        reg(M.MAV_CMD_DO_REPOSITION, lambda c: self._report(self.guided.reposition(c)
                                                            or cmds_outcome_none()))
        reg(M.MAV_CMD_DO_CHANGE_SPEED, self._cmd_change_speed)
        reg(M.MAV_CMD_DO_SET_HOME, self._cmd_set_home)
        reg(M.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_interval)
        reg(M.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_interval)
        reg(M.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message)
        reg(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._cmd_request_capabilities)
        reg(M.MAV_CMD_PREFLIGHT_STORAGE, self._cmd_storage)
        reg(M.MAV_CMD_RUN_PREARM_CHECKS, self._cmd_prearm)
        reg(M.MAV_CMD_DO_FLIGHTTERMINATION, self._cmd_terminate)
        reg(M.MAV_CMD_INJECT_FAILURE, self._cmd_inject_failure)
        reg(M.MAV_CMD_GET_HOME_POSITION, self._cmd_get_home)
        reg(M.MAV_CMD_DO_FENCE_ENABLE, self._cmd_fence_enable)

    def _cmd_arm(self, c):
        arm = c.integer(1, 0, 1)
        force = c.optional(2) == FORCE_MAGIC
        cm = self.commander
        return self._report(cm.arm(force=force) if arm else cm.disarm(force=force))

    def _cmd_takeoff(self, c):
        cm = self.commander
        alt_amsl = c.optional(7, -1000.0, 100000.0)
        if alt_amsl is None:
            alt_rel = float(self.params.get("MIS_TAKEOFF_ALT"))
        else:
            home = cm.home
            if home is None:
                return self._report(Outcome(Result.TEMPORARILY_REJECTED,
                                            "Takeoff denied: home not known yet"))
            relative = c.is_int and c.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            alt_rel = alt_amsl if relative else alt_amsl - home[2]
            if not 0.5 <= alt_rel <= 500.0:
                return self._report(Outcome(Result.DENIED, (
                    f"Takeoff denied: {alt_amsl:.1f} m is {alt_rel:.1f} m above home "
                    f"(param7 is AMSL; NaN: MIS_TAKEOFF_ALT)")))
        return self._report(cm.takeoff(alt_rel))

    def _cmd_mission_start(self, c):
        n = len(self.commander.missions.mission)
        if n == 0:
            return self._report(Outcome(Result.DENIED, "Mission start denied: no mission"))
        first = c.p(1)
        if math.isfinite(first) and first > 0:
            ok, reason = self.missions.set_current(c.integer(1, 0, n - 1))
            if not ok:
                return self._report(Outcome(Result.DENIED, reason))
        return self._report(self.commander.start_mission())

    def _cmd_pause_continue(self, c):
        if c.integer(1, 0, 1) == 0:
            return self._report(self.commander.hold())
        return self._report(self.modes.enter(FlightMode.MISSION))

    def _cmd_set_mission_current(self, c):
        ok, reason = self.missions.set_current(c.integer(1, 0, 65535))
        return Outcome(Result.ACCEPTED) if ok else self._report(Outcome(Result.DENIED, reason))

    def _cmd_change_speed(self, c):
        speed = c.finite(2, -2.0, 100.0)
        return self._report(self.commander.change_speed(None if speed < 0 else speed)
                            or cmds_outcome_none())

    def _cmd_set_home(self, c):
        use_current = c.integer(1, 0, 1) == 1
        lat, lon, alt = (None, None, None) if use_current else c.position()
        if not use_current and None in (lat, lon, alt):
            raise BadParam("set home needs latitude, longitude and altitude")
        return self._report(self.commander.set_home(lat, lon, alt) or cmds_outcome_none())

    def _cmd_set_interval(self, c):
        mid = c.integer(1, 0, 2 ** 24 - 1)
        interval = c.finite(2, -1.0, 1e9)
        if interval < 0 and interval != -1:
            raise BadParam(f"interval {interval} us: -1, 0 or positive")
        ok, reason = self.telemetry.set_interval(c.src.link, mid, interval)
        if ok:
            return Outcome(Result.ACCEPTED)
        return Outcome(Result.UNSUPPORTED if reason == "unsupported" else Result.DENIED, reason)

    def _cmd_get_interval(self, c):
        mid = c.integer(1, 0, 2 ** 24 - 1)
        if not self.telemetry.supports(mid):
            return Outcome(Result.UNSUPPORTED, "unsupported")
        iv = self.telemetry.interval_s(c.src.link, mid)
        value = -1 if iv is None else int(round(iv * 1e6))
        return Outcome(Result.ACCEPTED), lambda: self.reply(
            c.src, self.mav.message_interval_encode(mid, value))

    def _cmd_request_message(self, c):
        mid = c.integer(1, 0, 2 ** 24 - 1)
        if mid == msg_id("AVAILABLE_MODES"):
            index = c.optional(2)
            index = 0 if index is None else c.integer(2, 0, 255)
            msgs = self.modes.available_modes_msgs(index)
            if not msgs:
                raise BadParam(f"no mode with index {index}")
            return Outcome(Result.ACCEPTED), lambda: [self.reply(c.src, m) for m in msgs]
        if mid == msg_id("PARAM_VALUE"):
            return Outcome(Result.UNSUPPORTED, "use PARAM_REQUEST_READ")
        if not self.telemetry.supports(mid):
            return Outcome(Result.UNSUPPORTED, "unsupported")
        msg = self.telemetry.build(mid)
        if msg is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "not available yet")
        return Outcome(Result.ACCEPTED), lambda: self.reply(c.src, msg)

    def _cmd_request_capabilities(self, c):
        if c.integer(1, 0, 1) != 1:
            return Outcome(Result.ACCEPTED)
        return Outcome(Result.ACCEPTED), lambda: self.reply(c.src, self.autopilot_version())

    def _cmd_storage(self, c):
        action = c.integer(1, 0, 3)
        if self.commander.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "armed")
        if action == 0:
            self.params.load()
        elif action == 1:
            self.params.save()
        elif action == 2:
            self.params.reset_defaults()
        else:
            return Outcome(Result.UNSUPPORTED, "erase all not supported")
        self._sync_params()
        return Outcome(Result.ACCEPTED)

    def _cmd_prearm(self, c):
        if self.commander.armed:
            return Outcome(Result.TEMPORARILY_REJECTED, "armed")
        failures = self.commander.prearm_failures()
        for reason in failures:
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {reason}")
        if not failures:
            self.statustext(M.MAV_SEVERITY_INFO, "Pre-arm checks passed")
        return Outcome(Result.ACCEPTED)

    def _cmd_terminate(self, c):
        if c.finite(1) <= 0.5:
            return Outcome(Result.ACCEPTED)
        out = self.commander.disarm(force=True)
        self.statustext(M.MAV_SEVERITY_EMERGENCY, "Flight termination: motors off")
        return self._report(out)

    def _cmd_get_home(self, c):
        msg = self.view.home_position()
        if msg is None:
            return Outcome(Result.TEMPORARILY_REJECTED, "home not known yet")
        return Outcome(Result.ACCEPTED), lambda: self.reply(c.src, msg)

    def _cmd_fence_enable(self, c):
        action = c.integer(1, 0, 2)
        if action == 2:
            return Outcome(Result.UNSUPPORTED, "disable floor only: not supported")
        return self._report(self.commander.fence_enable(bool(action)))

    def _deny_as(self, component: int, m, src) -> None:
        """COMMAND_ACK DENIED in the name of the plant's ``component`` (we route for it)."""
        mav = new_mav(self.system_id, component)
        ack = mav.command_ack_encode(m.command, M.MAV_RESULT_DENIED, 0, 0, src.sysid, src.compid)
        ack.pack(mav)
        self.links[src.link].forward(ack, src.addr)

    def _failure_enabled(self) -> bool:
        return self.params.get("SYS_FAILURE_EN") == 1

    def _cmd_inject_failure(self, c):
        for i in (1, 2, 3):
            c.finite(i)
        if not self._failure_enabled():
            return self._report(Outcome(Result.DENIED,
                                        "Failure injection disabled (SYS_FAILURE_EN = 0)"))
        if not self.router.hil_components:
            return Outcome(Result.TEMPORARILY_REJECTED, "plant not connected")
        target = min(self.router.hil_components)
        msg = self.mav.command_long_encode(self.system_id, target, c.command, 0, *c.params)
        pending = PlantCommand(msg, self.to_plant, self.clock)
        self._plant_commands[c.command] = pending
        return pending


def cmds_outcome_none() -> Outcome:
    return Outcome(Result.FAILED, "no outcome")
