"""Gain schedule over working points, designed at start-up and cached on disk (docs/model.md §8).

At every working point (V along h, climb rate V_z) of the grid::

    trim_flight(V, V_z) ──▶ linearize ──▶ (A, B) ──▶ per mode: augment, Bryson, LQR ──▶ K

:meth:`Schedule.gains` interpolates K, x_0 (trim attitude, Ω, velocity) and
u_0 bilinearly in (V, V_z), clamped to the grid.  The interpolated law is a
continuous function of the working point, so an upper level that moves the
working point continuously (a speed ramp) gets no bump in the motor command;
at a grid node it is exactly that node's design.  (The paper switches K with
the flight phase; docs/model.md §8 names linear interpolation as the refinement.)

The design is cached in ``$QUADSITL_CACHE_DIR`` (default ``~/.cache/quadsitl``)
as ``.npz`` under a hash of the vehicle file's digest, the model variant, the
weights, the grid and the code version (the sources of this design layer and
of ``sitl.model``).  A cache file that cannot be read, or whose stored key
does not match, is ignored and the schedule redesigned.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import tempfile
import time
from bisect import bisect_right
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import version
from pathlib import Path

import numpy as np

import sitl.model as sitl_model
from sitl.model import VARIANTS, Vehicle, load_vehicle

from .control_state import N_CTRL
from .lqr import MODES, DesignWeights, bryson, layout, lqr_gain, mode_state, mode_system, summarize

log = logging.getLogger(__name__)

SPEEDS_M_S = (0.0, 1.0, 2.0, 3.0)       # V along h
CLIMBS_M_S = (-1.0, 0.0, 1.0)           # V_z, positive up; V_c/v_h ≥ −0.27, far from −2 (§3.4)
CACHE_FORMAT = 1
_DESIGN_SOURCES = ("control_state.py", "linearize.py", "lqr.py", "schedule.py")


@dataclass(frozen=True)
class ModeGains:
    """The control law of one mode at one (interpolated) working point.

    u = clip(u0 − K (x − x0), 0, V_bus), x the mode's feedback vector
    (:func:`autopilot.lqr.mode_state`, names in ``states``).  The position
    and integrator entries of x0 are zero: feed p^h − p^h_ref (hover),
    z − z_ref (operator) and the integrators there.
    """
    mode: str
    states: tuple[str, ...]
    K: np.ndarray           # (4, n), V per state unit
    x0: np.ndarray          # (n,)
    u0: np.ndarray          # (4,), V
    speed_m_s: float        # the working point used (after clamping to the grid)
    climb_m_s: float
    clamped: bool           # the requested point was outside the grid

    def command(self, x: np.ndarray, v_bus: float | None = None) -> np.ndarray:
        """u0 − K(x − x0), clipped to [0, v_bus] when ``v_bus`` is given."""
        u = self.u0 - self.K @ (np.asarray(x, float) - self.x0)
        return u if v_bus is None else np.clip(u, 0.0, v_bus)


def _interp_weights(grid, value: float) -> tuple[int, int, float, bool]:
    """Cell (i, i+1) and weight of grid[i+1] for linear interpolation, clamped.

    ``grid`` is ascending, a sequence of floats (the schedule passes a list: this runs
    every frame the working point moves, and plain floats are 5 times faster here)."""
    n = len(grid)
    lo, hi = grid[0], grid[-1]
    if n == 1:
        return 0, 0, 0.0, value != lo
    clamped = value < lo or value > hi
    v = min(max(value, lo), hi)
    i = min(max(bisect_right(grid, v) - 1, 0), n - 2)
    w = (v - grid[i]) / (grid[i + 1] - grid[i])
    return i, i + 1, float(w), clamped


class Schedule:
    """LQR designs of every mode at every working point of a (V, V_z) grid.

    Build with :func:`design_schedule`.  Arrays are indexed [i_V, i_Vz, ...].
    """

    def __init__(self, *, speeds, climbs, roll, pitch, omega, voltage, power, trim_residual,
                 A, B, x0, gains, poles, meta):
        self.speeds = np.asarray(speeds, float)
        self.climbs = np.asarray(climbs, float)
        self._grid = (self.speeds.tolist(), self.climbs.tolist())   # for gains(), per frame
        self.roll = roll                  # (nV, nZ), rad
        self.pitch = pitch                # (nV, nZ), rad
        self.omega = omega                # (nV, nZ, 4), rad/s
        self.voltage = voltage            # (nV, nZ, 4), V (= u0)
        self.power = power                # (nV, nZ), W electrical
        self.trim_residual = trim_residual
        self.A = A                        # (nV, nZ, 16, 16)
        self.B = B                        # (nV, nZ, 16, 4)
        self.x0 = x0                      # (nV, nZ, 16) controller-state working point
        self.K = gains                    # mode -> (nV, nZ, 4, n)
        self.poles = poles                # mode -> (nV, nZ, n) complex
        self.meta = meta                  # key, vehicle, variant, weights, v_bus, ...
        # per mode, K (row by row), x0 and the trim voltages of each point side by side:
        # gains() blends all three in one weighted sum
        self._packed = {mode: self._pack(mode) for mode in gains}
        self.from_cache = False
        self.cache_path: Path | None = None
        self.design_time_s = float(meta.get("design_time_s", math.nan))
        self.load_time_s: float | None = None       # set when read from the cache

    # --- lookup ------------------------------------------------------------------------
    def gains(self, mode: str, speed_m_s: float, climb_m_s: float = 0.0) -> ModeGains:
        """K, x0, u0 of ``mode`` interpolated bilinearly at (V, V_z), clamped to the grid."""
        lay = layout(mode)
        if not (math.isfinite(speed_m_s) and math.isfinite(climb_m_s)):
            raise ValueError(f"working point must be finite, got V = {speed_m_s!r}, "
                             f"Vz = {climb_m_s!r}")
        speeds, climbs = self._grid
        i0, i1, a, ca = _interp_weights(speeds, speed_m_s)
        j0, j1, b, cb = _interp_weights(climbs, climb_m_s)
        w00, w10, w01, w11 = (1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b
        packed = self._packed[mode]
        m = (w00 * packed[i0, j0] + w10 * packed[i1, j0] + w01 * packed[i0, j1]
             + w11 * packed[i1, j1])
        nk = 4 * lay.n
        K = m[:nk].reshape(4, lay.n)
        x16, u0 = m[nk:nk + N_CTRL], m[nk + N_CTRL:]
        V = (1 - a) * speeds[i0] + a * speeds[i1]
        Vz = (1 - b) * climbs[j0] + b * climbs[j1]
        return ModeGains(mode, lay.state_names, K, mode_state(mode, x16), u0,
                         float(V), float(Vz), bool(ca or cb))

    def _pack(self, mode: str) -> np.ndarray:
        """(nV, nZ, 4n + 16 + 4): K (row by row), x0 and the trim voltages at each point."""
        K = np.asarray(self.K[mode], float)
        nv, nz = K.shape[:2]
        return np.concatenate([K.reshape(nv, nz, -1), np.asarray(self.x0, float),
                               np.asarray(self.voltage, float)], axis=2)

    def summary(self, poles: bool = True, gains: bool = False) -> dict:
        """Everything ``quadsitl design`` prints, as plain JSON-able data."""
        points = []
        for i, V in enumerate(self.speeds):
            for j, Vz in enumerate(self.climbs):
                modes = {}
                for mode in MODES:
                    s = summarize(self.poles[mode][i, j], self.K[mode][i, j]).as_dict()
                    if not poles:
                        s.pop("poles")
                    if gains:
                        s["states"] = list(layout(mode).state_names)
                        s["K"] = self.K[mode][i, j].tolist()
                    modes[mode] = s
                points.append({
                    "speed_m_s": float(V), "climb_m_s": float(Vz),
                    "trim": {"roll_deg": math.degrees(self.roll[i, j]),
                             "pitch_deg": math.degrees(self.pitch[i, j]),
                             "omega_rad_s": self.omega[i, j].tolist(),
                             "omega_mean_rad_s": float(np.mean(self.omega[i, j])),
                             "voltage_V": self.voltage[i, j].tolist(),
                             "power_el_W": float(self.power[i, j]),
                             "residual": float(self.trim_residual[i, j])},
                    "modes": modes})
        meta = {k: v for k, v in self.meta.items() if k != "design_time_s"}
        return {**meta, "design_time_s": self.design_time_s, "from_cache": self.from_cache,
                "load_time_s": self.load_time_s,
                "cache_path": str(self.cache_path) if self.cache_path else None,
                "speeds_m_s": self.speeds.tolist(), "climbs_m_s": self.climbs.tolist(),
                "modes": {m: list(layout(m).state_names) for m in MODES},
                "working_points": points}

    # --- storage -----------------------------------------------------------------------
    def _arrays(self) -> dict:
        out = {"format": np.array(CACHE_FORMAT), "meta": np.array(json.dumps(self.meta)),
               "speeds": self.speeds, "climbs": self.climbs, "roll": self.roll,
               "pitch": self.pitch, "omega": self.omega, "voltage": self.voltage,
               "power": self.power, "trim_residual": self.trim_residual, "A": self.A,
               "B": self.B, "x0": self.x0}
        for mode in MODES:
            out[f"K_{mode}"] = self.K[mode]
            out[f"poles_{mode}"] = self.poles[mode]
        return out

    def save(self, path: Path) -> None:
        """Write atomically (temporary file, then rename) so a reader never sees half a file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **self._arrays())
            os.chmod(tmp, 0o644)          # mkstemp makes it 0600; a cache may be shared
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: Path, key: str | None = None) -> "Schedule":
        """Read a cached schedule; raises ValueError (or OSError) if it is not a valid one."""
        with np.load(path, allow_pickle=False) as z:
            if int(z["format"]) != CACHE_FORMAT:
                raise ValueError(f"cache format {int(z['format'])}, expected {CACHE_FORMAT}")
            meta = json.loads(str(z["meta"]))
            if key is not None and meta.get("key") != key:
                raise ValueError("cache key mismatch")
            nv, nz = len(z["speeds"]), len(z["climbs"])
            arrays = {name: np.array(z[name]) for name in
                      ("speeds", "climbs", "roll", "pitch", "omega", "voltage", "power",
                       "trim_residual", "A", "B", "x0")}
            gains = {m: np.array(z[f"K_{m}"]) for m in MODES}
            poles = {m: np.array(z[f"poles_{m}"]) for m in MODES}
        expect = {"roll": (nv, nz), "pitch": (nv, nz), "omega": (nv, nz, 4),
                  "voltage": (nv, nz, 4), "A": (nv, nz, N_CTRL, N_CTRL),
                  "B": (nv, nz, N_CTRL, 4), "x0": (nv, nz, N_CTRL)}
        for name, shape in expect.items():
            if arrays[name].shape != shape:
                raise ValueError(f"{name} has shape {arrays[name].shape}, expected {shape}")
        for m in MODES:
            n = layout(m).n
            if gains[m].shape != (nv, nz, 4, n) or poles[m].shape != (nv, nz, n):
                raise ValueError(f"gains of mode {m} have the wrong shape")
            if not np.all(np.isfinite(gains[m])):
                raise ValueError(f"gains of mode {m} are not finite")
        sched = cls(**arrays, gains=gains, poles=poles, meta=meta)
        sched.from_cache = True
        sched.cache_path = Path(path)
        return sched


# --- cache key -------------------------------------------------------------------------
def code_sources() -> list[Path]:
    """The sources a design depends on: this design layer (linearization included) and
    every module of the plant model (kernels, trims, vehicle schema)."""
    here = Path(__file__).resolve().parent
    model_dir = Path(sitl_model.__file__).resolve().parent
    return [here / name for name in _DESIGN_SOURCES] + sorted(model_dir.glob("*.py"))


@lru_cache(maxsize=1)
def code_version() -> str:
    """Hash of :func:`code_sources` (names and bytes) and python-control's version."""
    h = hashlib.sha256(f"format {CACHE_FORMAT}; control {version('control')}".encode())
    for path in code_sources():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def vehicle_digest(vehicle: Vehicle) -> str:
    """The vehicle file's sha256; for a vehicle built in memory, a hash of its contents."""
    if vehicle.digest:
        return vehicle.digest
    anon = dataclasses.replace(vehicle, source="", digest="")
    return hashlib.sha256(repr(anon).encode()).hexdigest()


def cache_key(vehicle: Vehicle, variant: str, weights: DesignWeights, speeds, climbs) -> str:
    blob = json.dumps({"vehicle": vehicle_digest(vehicle), "variant": variant,
                       "weights": weights.as_dict(), "speeds": [float(v) for v in speeds],
                       "climbs": [float(v) for v in climbs], "code": code_version()},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def cache_dir() -> Path:
    """``$QUADSITL_CACHE_DIR``, else ``~/.cache/quadsitl``."""
    env = os.environ.get("QUADSITL_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "quadsitl"


# --- design ----------------------------------------------------------------------------
def _design(model, weights: DesignWeights, speeds, climbs, v_bus: float) -> dict:
    """Trim, linearize and design at every working point of ``model``
    (a :class:`sitl.model.Model`)."""
    # the model's kernels load only here: an autopilot whose design is cached runs without
    from .linearize import design_env, linearize
    nv, nz = len(speeds), len(climbs)
    env = design_env(v_bus)
    out = {"roll": np.zeros((nv, nz)), "pitch": np.zeros((nv, nz)),
           "omega": np.zeros((nv, nz, 4)), "voltage": np.zeros((nv, nz, 4)),
           "power": np.zeros((nv, nz)), "trim_residual": np.zeros((nv, nz)),
           "A": np.zeros((nv, nz, N_CTRL, N_CTRL)), "B": np.zeros((nv, nz, N_CTRL, 4)),
           "x0": np.zeros((nv, nz, N_CTRL))}
    gains = {m: np.zeros((nv, nz, 4, layout(m).n)) for m in MODES}
    poles = {m: np.zeros((nv, nz, layout(m).n), complex) for m in MODES}
    for i, V in enumerate(speeds):
        for j, Vz in enumerate(climbs):
            trim = model.trim_flight(float(V), float(Vz))
            lin = linearize(model, trim, env)
            out["roll"][i, j], out["pitch"][i, j] = trim.roll_rad, trim.pitch_rad
            out["omega"][i, j] = trim.omega_rad_s
            out["voltage"][i, j] = lin.u0
            out["power"][i, j] = trim.power_el_W
            out["trim_residual"][i, j] = trim.residual
            out["A"][i, j], out["B"][i, j], out["x0"][i, j] = lin.A, lin.B, lin.x0
            for mode in MODES:
                Am, Bm = mode_system(lin.A, lin.B, mode)
                Q, R = bryson(weights, mode)
                K, _, E = lqr_gain(Am, Bm, Q, R)
                gains[mode][i, j] = K
                poles[mode][i, j] = E
    return {**out, "gains": gains, "poles": poles}


def design_schedule(vehicle: Vehicle | str | os.PathLike | None = None,
                    weights: DesignWeights | None = None, cache: bool = True, *,
                    variant: str | None = None, speeds=SPEEDS_M_S, climbs=CLIMBS_M_S,
                    cache_directory: str | os.PathLike | None = None) -> Schedule:
    """Trim, linearize and design every mode at every working point, or load the cached result.

    Parameters
    ----------
    vehicle : Vehicle, path or None
        The design vehicle (``None``: the paper's).
    weights : DesignWeights, optional
        Bryson weights (default: docs/model.md §8).
    cache : bool
        Read and write the on-disk cache (see the module docstring).
    variant : str, optional
        Model variant to design on (default: the vehicle file's).
    speeds, climbs : sequences of float
        The grid, m/s; increasing.
    cache_directory : path, optional
        Overrides :func:`cache_dir`.

    Raises
    ------
    sitl.model.ConfigError, sitl.model.TrimError, DesignError, LinearizationError
    """
    if not isinstance(vehicle, Vehicle):
        vehicle = load_vehicle(vehicle)
    weights = weights or DesignWeights()
    speeds = tuple(float(v) for v in speeds)
    climbs = tuple(float(v) for v in climbs)
    for name, grid in (("speeds", speeds), ("climbs", climbs)):
        if not grid or any(b <= a for a, b in zip(grid, grid[1:])):
            raise ValueError(f"{name} must be a non-empty increasing sequence, got {grid}")
    variant = variant or vehicle.model.variant
    if variant not in VARIANTS:
        raise ValueError(f"unknown model variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    key = cache_key(vehicle, variant, weights, speeds, climbs)
    path = Path(cache_directory or cache_dir()) / f"design-{key[:32]}.npz"
    if cache and path.exists():
        t0 = time.perf_counter()
        try:
            sched = Schedule.load(path, key)
        except Exception as exc:      # a corrupt or foreign file is never fatal: redesign
            log.warning("ignoring unreadable design cache %s (%s); redesigning", path, exc)
        else:
            sched.load_time_s = time.perf_counter() - t0
            log.info("loaded the gain schedule from %s in %.3f s", path, sched.load_time_s)
            return sched
    t0 = time.perf_counter()
    model = sitl_model.Model(vehicle, variant=variant)
    v_bus = vehicle.battery.cells * vehicle.battery.cell_ocv_V[-1]     # full pack, battery off
    parts = _design(model, weights, speeds, climbs, v_bus)
    elapsed = time.perf_counter() - t0
    meta = {"key": key, "vehicle": vehicle.name, "vehicle_source": vehicle.source,
            "vehicle_digest": vehicle_digest(vehicle), "variant": model.variant,
            "weights": weights.as_dict(), "v_bus_V": float(v_bus),
            "design_time_s": elapsed}
    sched = Schedule(speeds=speeds, climbs=climbs, **parts, meta=meta)
    log.info("designed the gain schedule (%d working points, %d modes) in %.2f s",
             len(speeds) * len(climbs), len(MODES), elapsed)
    if cache:
        try:
            sched.save(path)
            sched.cache_path = path
        except OSError as exc:
            log.warning("cannot write the design cache %s: %s", path, exc)
    return sched
