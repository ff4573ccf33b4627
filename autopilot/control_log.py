"""The autopilot's own log: estimate, references and commands per control frame.

``RUN_DIR/control.npy`` is an NPY structured array (float64 columns, like the
plant's truth log), written in blocks; ``numpy.load`` reads it in one call.
Columns: t_s, estimate (p_*, v_*, q0..q3, w_*), rotor speeds, references
(p_ref_*, v_ref_*, the reference frame heading and tilt, working point),
commanded voltages u1..u4, bus voltage, saturation flag, mode code.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np

MODE_CODES = {"hover": 0, "operator": 1, "automatic": 2, "hold": 3, "track": 4}
COLUMNS = (["t_s"] + [f"p_{a}_m" for a in "ned"] + [f"v_{a}_m_s" for a in "ned"]
           + [f"q{k}" for k in range(4)] + [f"w_{a}_rad_s" for a in "xyz"]
           + [f"omega{j}_rad_s" for j in range(1, 5)]
           + [f"p_ref_{a}_m" for a in "ned"] + [f"v_ref_{a}_m_s" for a in "ned"]
           + ["ref_heading_rad", "ref_roll_rad", "ref_pitch_rad", "wp_speed_m_s",
              "wp_climb_m_s"]
           + [f"u{j}_V" for j in range(1, 5)] + ["v_bus_V", "saturated", "mode", "armed"])
DTYPE = np.dtype([(c, "<f8") for c in COLUMNS])
_HEADER = 4096
_BLOCK = 512
_NAN17 = [np.nan] * 17          # no estimate yet: p, v, q, w, omega
_NAN11 = [np.nan] * 11          # no setpoint: references, heading, tilt, working point


class ControlLog:
    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = open(self.path, "wb")
        self.rows = 0
        self.buf = np.full((_BLOCK, len(COLUMNS)), np.nan)
        self.fill = 0
        self._header()

    def _header(self) -> None:
        text = "{'descr': %r, 'fortran_order': False, 'shape': (%d,), }" % (DTYPE.descr,
                                                                            self.rows)
        room = _HEADER - 10
        self.file.seek(0)
        self.file.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", room)
                        + (text.ljust(room - 1) + "\n").encode("latin1"))
        self.file.seek(0, 2)

    def append(self, t_s, state, setpoint, u, v_bus, saturated, armed) -> None:
        # one row as a list of floats, stored with one assignment: a slice assignment per
        # group, or numpy's scalar functions, cost about 1 µs each, and this runs every frame
        row = [t_s]
        if state is not None:
            row += [*np.asarray(state.p_ned, float).tolist(),
                    *np.asarray(state.v_ned, float).tolist(),
                    *np.asarray(state.q_ned_b, float).tolist(),
                    *np.asarray(state.w_b, float).tolist(),
                    *np.asarray(state.omega_rad_s, float).tolist()]
        else:
            row += _NAN17
        if setpoint is not None:
            (r00, _, _), (r10, _, _), (r20, r21, r22) = setpoint.R_ir.tolist()
            row += [*setpoint.p_ref_ned.tolist(), *setpoint.v_ref_ned.tolist(),
                    math.atan2(r10, r00),                    # heading_of_dcm
                    math.atan2(r21, r22),                    # r's tilt, 3-2-1 roll of r
                    -math.asin(min(max(r20, -1.0), 1.0)), setpoint.speed_m_s,
                    setpoint.climb_m_s]
            mode = MODE_CODES.get(setpoint.mode, -1)
        else:
            row += _NAN11
            mode = math.nan
        row += [*np.asarray(u, float).tolist(), v_bus, float(saturated), mode, float(armed)]
        self.buf[self.fill] = row
        self.fill += 1
        if self.fill == _BLOCK:
            self.flush()

    def flush(self) -> None:
        if self.fill:
            self.file.write(self.buf[:self.fill].tobytes())
            self.rows += self.fill
            self.fill = 0
            self._header()
            self.file.flush()

    def close(self) -> None:
        if not self.file.closed:
            self.flush()
            self.file.close()
