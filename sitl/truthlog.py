"""The truth log: one ``.npy`` file of float64 columns, readable in one call.

Format (documented in the README)::

    log = numpy.load("RUN_DIR/truth.npy")     # structured array, one row per log sample
    log["t_s"], log["p_n_m"], log["omega1_rad_s"], ...

``truth.json`` beside it lists every column with its unit.  The file is a
standard NPY v1 file whose header is rewritten with the row count every
second of wall time and at close, so a run that is killed loses at most the
last second.  Rows hold only simulated-time data, so two lockstep runs with
the same seed write byte-identical files.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np

from .model import dynamics as dyn

# (column, unit) in row order.
COLUMNS = (
    [("t_s", "s")]
    + [(f"p_{a}_m", "m") for a in "ned"]
    + [(f"v_{a}_m_s", "m/s") for a in "ned"]
    + [(f"q{k}", "-") for k in range(4)]
    + [(f"w_{a}_rad_s", "rad/s") for a in "xyz"]
    + [(f"omega{j}_rad_s", "rad/s") for j in range(1, 5)]
    + [("soc", "-")]
    + [(f"u{j}_cmd_V", "V") for j in range(1, 5)]
    + [(f"u{j}_V", "V") for j in range(1, 5)]
    + [(f"i{j}_A", "A") for j in range(1, 5)]
    + [(f"thrust{j}_N", "N") for j in range(1, 5)]
    + [("p_bat_W", "W"), ("v_bus_V", "V")]
    + [(f"wind_{a}_m_s", "m/s") for a in "ned"]
    + [(f"accel_{a}_m_s2", "m/s^2") for a in "xyz"]
    + [(f"gyro_{a}_rad_s", "rad/s") for a in "xyz"]
    + [(f"mag_{a}_G", "G") for a in "xyz"]
    + [("baro_alt_m", "m"), ("gps_lat_deg", "deg"), ("gps_lon_deg", "deg"), ("gps_alt_m", "m")]
    + [(f"f_ground_{a}_N", "N") for a in "ned"]
    + [("gps_fix_type", "-")]
)
DTYPE = np.dtype([(name, "<f8") for name, _ in COLUMNS])
N_COLUMNS = len(COLUMNS)
HEADER_BYTES = 8192
_BLOCK_ROWS = 512


class TruthLog:
    """Append rows of plant truth to ``path`` (an NPY file)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = open(self.path, "wb")
        self.rows = 0
        self.buffer = np.zeros((_BLOCK_ROWS, N_COLUMNS))
        self.fill = 0
        self._last_fix = (0.0, 0.0, 0.0)      # lat deg, lon deg, alt m of the last GPS fix
        self._write_header()
        self.path.with_suffix(".json").write_text(json.dumps(
            {"format": "NPY v1 structured array, little-endian float64 columns",
             "columns": [{"name": n, "unit": u} for n, u in COLUMNS]}, indent=1))

    def _write_header(self) -> None:
        header = "{'descr': %r, 'fortran_order': False, 'shape': (%d,), }" % (
            DTYPE.descr, self.rows)
        room = HEADER_BYTES - 10
        if len(header) + 1 > room:
            raise RuntimeError("truth log header too large")
        text = header.ljust(room - 1) + "\n"
        self.file.seek(0)
        self.file.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", room) + text.encode("latin1"))
        self.file.seek(0, 2)

    def append(self, plant, u_cmd_V) -> None:
        """One row from the plant's current state, aux outputs and sensors."""
        row = self.buffer[self.fill]
        x = plant.x
        aux = plant.model.aux
        env = plant.env
        row[0] = plant.time_s
        row[1:19] = x
        row[19:23] = u_cmd_V
        row[23:27] = aux[dyn.AUX_VMOTOR:dyn.AUX_VMOTOR + 4]
        row[27:31] = aux[dyn.AUX_CURRENT:dyn.AUX_CURRENT + 4]
        row[31:35] = aux[dyn.AUX_THRUST:dyn.AUX_THRUST + 4]
        row[35] = aux[dyn.AUX_PBAT]
        row[36] = env[dyn.ENV_VBUS]
        row[37:40] = env[dyn.ENV_WIND:dyn.ENV_WIND + 3]
        imu = getattr(plant, "last_imu", None)
        if imu is not None:
            row[40:43] = imu.accel_b
            row[43:46] = imu.gyro_b
            row[46:49] = imu.mag_b_G
            row[49] = imu.pressure_alt_m
        gps = getattr(plant, "last_gps", None)
        if gps is not None:
            # a GPS without fix (failure "off") has NaN lat/lon/alt; the log never holds
            # NaN: it keeps the last fix and says so in gps_fix_type (0 none, 3 3D; 0
            # before the first sample)
            if gps.fix_type > 0 and math.isfinite(gps.lat_deg):
                self._last_fix = (gps.lat_deg, gps.lon_deg, gps.alt_m)
            row[50:53] = self._last_fix
            row[56] = gps.fix_type
        row[53:56] = aux[dyn.AUX_GROUND_FORCE:dyn.AUX_GROUND_FORCE + 3]
        self.fill += 1
        if self.fill == _BLOCK_ROWS:
            self.flush()

    def flush(self) -> None:
        if self.fill:
            self.file.write(self.buffer[:self.fill].tobytes())
            self.rows += self.fill
            self.fill = 0
            self._write_header()
            self.file.flush()

    def close(self) -> None:
        if not self.file.closed:
            self.flush()
            self.file.close()


def read_truth(path) -> np.ndarray:
    """Load a truth log (a run directory or the ``truth.npy`` file)."""
    path = Path(path)
    if path.is_dir():
        path = path / "truth.npy"
    return np.load(path)
