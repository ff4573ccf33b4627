"""Flight modes on the wire: the standard modes protocol and the identity's custom modes.

https://mavlink.io/en/services/standard_modes.html:

- AVAILABLE_MODES, one per mode, on MAV_CMD_REQUEST_MESSAGE (param2 = 0:
  all, else the 1-based index); a mode the Commander cannot enter yet is
  listed with ``MAV_MODE_PROPERTY_NOT_USER_SELECTABLE``;
- CURRENT_MODE (streamed, 0.5 Hz), with the last commanded mode as
  ``intended_custom_mode``;
- AVAILABLE_MODES_MONITOR (streamed, 0.1 Hz), whose ``seq`` changes when the
  set of selectable modes changes;
- MAV_CMD_DO_SET_STANDARD_MODE (FAILED for a standard mode we do not have,
  as the spec asks), MAV_CMD_DO_SET_MODE and SET_MODE in the identity's
  ``custom_mode`` encoding.

A mode is entered through ``commander.set_mode(FlightMode)``, which handles
every mode (:class:`autopilot.vehicle_api.VehicleCommands`); the modes the
Commander can enter are its ``supported_modes``
(:class:`autopilot.vehicle_api.VehicleStatus`).
"""

from __future__ import annotations

import hashlib
import logging

from pymavlink.dialects.v20 import all as mavlink

from ..vehicle_api import CommanderApi, FlightMode, Outcome, Result
from .identity import MODE_FROM_STANDARD, MODE_NAME, MODE_ORDER, STANDARD_MODE, Identity

log = logging.getLogger(__name__)


class ModesService:
    def __init__(self, identity: Identity, commander: CommanderApi, out, mav):
        self.identity = identity
        self.commander = commander
        self.out = out
        self.mav = mav
        self.intended: FlightMode | None = None
        self._seq = 0
        self._signature = None

    # --- which modes ---------------------------------------------------------------------
    def selectable(self) -> list[FlightMode]:
        published = set(self.commander.supported_modes)
        return [m for m in MODE_ORDER if m in published]

    def _refresh_seq(self) -> int:
        sel = tuple(m.value for m in self.selectable())
        sig = hashlib.sha1(",".join(sel).encode()).digest()
        if self._signature is None:
            self._signature = sig
        elif sig != self._signature:
            self._signature = sig
            self._seq = (self._seq + 1) & 0xFF
        return self._seq

    # --- messages --------------------------------------------------------------------------
    def available_modes_msgs(self, index: int = 0) -> list:
        sel = set(self.selectable())
        n = len(MODE_ORDER)
        out = []
        for i, mode in enumerate(MODE_ORDER, start=1):
            if index and i != index:
                continue
            props = 0 if mode in sel else mavlink.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
            out.append(self.mav.available_modes_encode(
                n, i, STANDARD_MODE[mode], self.identity.custom_mode(mode), props,
                MODE_NAME[mode].encode()))
        return out

    def current_mode_msg(self):
        mode = self.commander.mode
        intended = self.intended or mode
        return self.mav.current_mode_encode(STANDARD_MODE[mode], self.identity.custom_mode(mode),
                                            self.identity.custom_mode(intended))

    def monitor_msg(self):
        return self.mav.available_modes_monitor_encode(self._refresh_seq())

    # --- switching -------------------------------------------------------------------------
    def enter(self, mode: FlightMode) -> Outcome:
        """Ask the Commander for ``mode``; the outcome it gives."""
        self.intended = mode
        return self.commander.set_mode(mode)

    def do_set_mode(self, cmd) -> Outcome:
        """MAV_CMD_DO_SET_MODE: param1 base mode, param2 custom (main) mode, param3 sub mode."""
        base = cmd.integer(1, 0, 255)
        main = cmd.integer(2, 0, 2 ** 32 - 1) if self.identity.name == "generic" \
            else cmd.integer(2, 0, 255)
        sub = 0 if self.identity.name == "generic" or cmd.optional(3) is None \
            else cmd.integer(3, 0, 255)
        mode = self.identity.mode_from_do_set_mode(base, main, sub)
        if mode is None:
            return Outcome(Result.UNSUPPORTED, f"no such mode ({base}, {main}, {sub})")
        return self.enter(mode)

    def do_set_standard_mode(self, cmd) -> Outcome:
        standard = cmd.integer(1, 0, 255)
        mode = MODE_FROM_STANDARD.get(standard)
        if mode is None:
            return Outcome(Result.FAILED, f"standard mode {standard} not supported")
        return self.enter(mode)

    def on_set_mode(self, msg) -> Outcome:
        """The deprecated SET_MODE message (no ACK: a refusal is a STATUSTEXT)."""
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(Result.UNSUPPORTED, "SET_MODE without a custom mode")
        mode = self.identity.mode_from_custom(msg.custom_mode)
        if mode is None:
            return Outcome(Result.UNSUPPORTED, f"SET_MODE: unknown mode {msg.custom_mode}")
        return self.enter(mode)
