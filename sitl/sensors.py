"""The plant's sensors: truth in, HIL_SENSOR / HIL_GPS / rotor-speed readings out (docs/model.md §9).

One :class:`SensorSuite` per run.  Each sensor frame (250 Hz by default) the
plant calls::

    sample = suite.imu(t, f_b, w_b, q_ned_b, p_ned)   # -> ImuSample (HIL_SENSOR)
    suite.push_truth(t, p_ned, v_ned)                 # feeds the GPS latency buffer
    fix = suite.gps(t)                                # -> GpsSample (HIL_GPS) when due, else None
    rpm = suite.rotor_speed(omega_rad_s)              # -> (4,) rad/s, or None when not reported

and at run time (SIM_* parameters, failure injection)::

    suite.set_noise_scale("gyro", 0.0)    # noiseless gyro (quantization and range remain)
    suite.set_failure("gps", "off")       # receiver loses its fix
    suite.set_enabled("mag", False)       # magnetometer not reported at all

Sensor models (every figure a field of :class:`sitl.model.vehicle.Sensors`)
---------------------------------------------------------------------------
accel        f_b + b_a + n,   f_b = R_ibᵀ(v̇ − g e3) is passed in by the plant
             ((0, 0, −g) at rest), b_a a random walk from a uniform initial bias
gyro         w_b + b_g + n,   b_g likewise
mag          R_ibᵀ B_ned + n, B_ned = ‖B‖(cos inc cos dec, cos inc sin dec, sin inc)
baro         p_ISA(h) + drift + n, h = h_home − p_z; pressure altitude is the ISA
             inverse of the *measured* pressure; temperature is the ISA value at h
gps          truth delayed by ``latency_s``, plus white noise and a first-order
             Gauss–Markov wander on position, white noise on velocity; 3D fix
rotor_speed  Ω_j (1 + σ_f n_j), σ_f a fraction of Ω, never below 0

Noise discretisation (docs/model.md §9): a white-noise density N sampled every Δt
gives σ = N/√Δt; a random walk of density N_b takes a Gaussian step of
σ = N_b √Δt every Δt (accelerometer and gyro biases with Δt = ``frame_dt_s``,
the barometer drift with Δt = the time since its previous sample); the ± initial
biases are uniform in [−b, b] per axis, drawn once.  The GPS wander x (σ, τ per
axis: north and east share the horizontal σ) is discretised exactly over the
time Δt between GPS samples: x ← φ x + σ √(1 − φ²) w, φ = exp(−Δt/τ), starting
from its stationary distribution.  Every other figure is a 1σ Gaussian per
sample.  "Horizontal" GPS σ is per axis (north, east).

Order of operations per reading: truth + (scaled) bias/drift/wander + noise,
then quantization to the ``*_resolution`` step (round to nearest; 0 = none),
then clipping to ±``*_range`` (accel, gyro) or to p ≥ 0 (baro).

Rates: accel and gyro are fresh every :meth:`SensorSuite.imu` call; the
magnetometer and barometer at their ``rate_hz`` (the first call, then every
1/rate_hz, on the frame at or just after the due time; a rate above the frame
rate means every frame).  Between updates the sample carries the last values
with their ``fields_updated`` bits clear.  GPS likewise at ``gps.rate_hz``.

Noise scale, enable, failure (per sensor: ``accel``, ``gyro``, ``mag``,
``baro``, ``gps``, ``rotor_speed``)
---------------------------------------------------------------------------
``set_noise_scale(sensor, k)``  multiplies *all* the sensor's noise figures:
    white noise, initial bias, bias walk, baro drift, GPS wander (and the GPS
    eph/epv it reports).  The underlying unit-variance processes always run,
    so the scale applies to them exactly, at any time; k = 0 gives truth up to
    quantization.
``set_enabled(sensor, False)``  not reported: its ``fields_updated`` bits are
    cleared and its values read 0; :meth:`gps` and :meth:`rotor_speed` return
    ``None``.
``set_failure(sensor, mode)``, mode one of :data:`FAILURE_MODES` or ``None``:
    ``"stuck"``  the last reported value is repeated and still flagged fresh
                 (if the sensor had reported nothing yet, its first reading
                 after the failure is latched);
    ``"zero"``   every value of the sensor reads 0 (barometer: pressure,
                 pressure altitude and temperature; GPS: lat, lon, alt and
                 velocity, fix kept), still flagged fresh;
    ``"noise"``  the sensor's white noise is replaced by the huge 1σ of
                 :data:`FAILED_NOISE` (independent of the noise scale);
    ``"off"``    the device is dead: its bits are cleared and its values read 0;
                 the GPS keeps sending HIL_GPS at its rate with fix_type 0,
                 no satellites and unknown accuracies (lat/lon/alt 0 on the
                 wire, NaN in the SI fields); ``rotor_speed`` returns ``None``.
GPS position faults (independent of the failure mode, applied before it):
``set_gps_offset(north_deg, east_deg, up_m)``  a position jump: the reported
    latitude, longitude and altitude are shifted by these (ArduPilot's
    SIM_GPS_GLITCH_X/Y/Z); velocity is not (a multipath jump is not a motion);
``set_gps_drift(north_m_s, east_m_s, t)``  a slow drift: an offset that grows
    at this rate from ``t`` on (velocity again untouched); a new rate goes on
    from the offset reached, (0, 0) removes the drift's offset.
A stuck value and a loss of fix are the ``"stuck"`` and ``"off"`` failures.
Disabling or failing a sensor never changes the readings of the others, nor the
sensor's own readings after it recovers: every sensor draws from its own stream
and draws the same numbers whatever its state.

Randomness: every number comes from the ``numpy.random.Generator`` passed in
(seeded by the plant's ``--seed``).  The suite draws one seed per sensor
stream from it at construction; each stream pre-draws its normals in blocks of
:data:`BLOCK` samples.  Same seed and same calls give the same readings, bit for
bit.

Geodetic position: local tangent plane (flat Earth) around home, on a sphere
of radius :data:`EARTH_RADIUS_M` (6 371 000 m, the mean radius PX4 also uses):
lat = lat_home + deg(p_n / R), lon = lon_home + deg(p_e / (R cos lat_home)),
alt = alt_home − p_d.  Consistent with the flat-Earth dynamics (docs/model.md §1);
against a true ellipsoid the mapping is off by about d²/R (0.16 m at 1 km from
home, 16 m at 10 km) and it degrades toward the poles (|lat_home| < 89° is
required).  :func:`ned_from_geodetic` is its exact inverse.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .model.atmosphere import isa, pressure_altitude_m
from .model.frames import body_from_ned
from .model.vehicle import Sensors

log = logging.getLogger(__name__)

SENSOR_NAMES = ("accel", "gyro", "mag", "baro", "gps", "rotor_speed")
FAILURE_MODES = ("stuck", "zero", "noise", "off")

# 1σ white noise of a sensor in the "noise" failure mode (the GPS has two).
FAILED_NOISE = {
    "accel": 5.0,          # m/s^2
    "gyro": 1.0,           # rad/s
    "mag": 0.5,            # G
    "baro": 500.0,         # Pa (about 40 m)
    "gps": 50.0,           # m, each position axis
    "gps_velocity": 5.0,   # m/s, each axis
    "rotor_speed": 0.3,    # fraction of Omega
}

# HIL_SENSOR fields_updated bits.
ACCEL_BITS = 0x0007        # xacc, yacc, zacc
GYRO_BITS = 0x0038         # xgyro, ygyro, zgyro
MAG_BITS = 0x01C0          # xmag, ymag, zmag
ABS_PRESSURE_BIT = 0x0200
DIFF_PRESSURE_BIT = 0x0400  # never set: no airspeed sensor
PRESSURE_ALT_BIT = 0x0800
TEMPERATURE_BIT = 0x1000
BARO_BITS = ABS_PRESSURE_BIT | PRESSURE_ALT_BIT | TEMPERATURE_BIT

GPS_FIX_NONE = 0
GPS_FIX_3D = 3
UINT16_UNKNOWN = 65535     # HIL_GPS "unknown" for eph, epv, vel, cog

EARTH_RADIUS_M = 6371000.0
BLOCK = 128                # samples per pre-drawn block (a refill costs ~40 us for the IMU)

_EPS_S = 1e-6              # schedule tolerance, far below any frame period
_ZERO3 = (0.0, 0.0, 0.0)
_DEG = 180.0 / math.pi


# --------------------------------------------------------------------- samples

@dataclass(frozen=True, slots=True)
class ImuSample:
    """One HIL_SENSOR frame (SI, except the MAVLink units the message uses).

    ``accel_b`` (m/s², specific force), ``gyro_b`` (rad/s), ``mag_b_G`` (gauss)
    are body FRD.  ``abs_pressure_hPa`` is static pressure, ``pressure_alt_m``
    the ISA altitude MSL of that pressure, ``temperature_C`` the air
    temperature.  ``fields_updated`` is the HIL_SENSOR bitmask (bits 0-2 accel,
    3-5 gyro, 6-8 mag, 9 abs pressure, 11 pressure altitude, 12 temperature);
    a value whose bits are clear is stale (held) or not reported (0).  There is
    no differential pressure: send 0 with bit 10 clear.
    """
    time_s: float
    accel_b: np.ndarray
    gyro_b: np.ndarray
    mag_b_G: np.ndarray
    abs_pressure_hPa: float
    pressure_alt_m: float
    temperature_C: float
    fields_updated: int

    @property
    def time_usec(self) -> int:
        return int(round(self.time_s * 1e6))


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One HIL_GPS message: SI fields, then the message's own units.

    ``time_s`` is when the plant sends it; ``truth_time_s`` the time of the
    truth it was made from (``time_s`` − latency, to within one frame).
    ``lat_deg``, ``lon_deg``, ``alt_m`` (MSL), ``vel_ned_m_s`` are the
    measurement before encoding (NaN when there is no fix); ``eph_m`` and
    ``epv_m`` the 1σ horizontal (per axis) and vertical accuracy the receiver
    claims.  The integer fields are ready for ``hil_gps_send``: lat/lon in
    1e-7 deg, alt in mm, accuracies in cm, ground speed and NED velocity in
    cm/s, course over ground in cdeg (0..35999), 65535 where unknown.
    """
    time_s: float
    truth_time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_m_s: np.ndarray
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int
    lat_degE7: int
    lon_degE7: int
    alt_mm: int
    eph_cm: int
    epv_cm: int
    vel_cm_s: int
    vn_cm_s: int
    ve_cm_s: int
    vd_cm_s: int
    cog_cdeg: int

    @property
    def time_usec(self) -> int:
        return int(round(self.time_s * 1e6))


# ------------------------------------------------------------------ geodesy

def geodetic_from_ned(p_ned, home_lat_deg: float, home_lon_deg: float,
                      home_alt_m: float) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m MSL) of a NED position relative to home (flat Earth).

    See the module docstring for the approximation and its error.
    """
    pn, pe, pd = float(p_ned[0]), float(p_ned[1]), float(p_ned[2])
    # The same operations as SensorSuite.gps, so that noiseless readings match bit for bit.
    lat = home_lat_deg + pn * (_DEG / EARTH_RADIUS_M)
    lon = home_lon_deg + pe * (_DEG / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, _wrap_lon(lon), home_alt_m - pd


def ned_from_geodetic(lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float,
                      home_lon_deg: float, home_alt_m: float) -> np.ndarray:
    """Inverse of :func:`geodetic_from_ned`: NED position (m) relative to home."""
    dlon = _wrap_lon(lon_deg - home_lon_deg)
    return np.array([math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M,
                     math.radians(dlon) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg)),
                     home_alt_m - alt_m])


def _wrap_lon(lon: float) -> float:
    if -180.0 <= lon < 180.0:
        return lon
    return (lon + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------ internals

class _Normals:
    """Rows of ``m`` standard normals from one generator, drawn ``BLOCK`` rows at a time.

    Rows are Python lists of floats (cheap to unpack), or ndarray rows when
    ``as_array``.
    """
    __slots__ = ("_rng", "_m", "_as_array", "_rows", "_i")

    def __init__(self, rng: np.random.Generator, m: int, as_array: bool = False):
        self._rng = rng
        self._m = m
        self._as_array = as_array
        self._rows = ()
        self._i = 0

    def row(self):
        i = self._i
        rows = self._rows
        if i >= len(rows):
            block = self._rng.standard_normal((BLOCK, self._m))
            rows = self._rows = block if self._as_array else block.tolist()
            i = 0
        self._i = i + 1
        return rows[i]


class _Channel:
    """Run-time state of one sensor: enabled, failure mode, noise scale, last value."""
    __slots__ = ("enabled", "failure", "scale", "last", "latched")

    def __init__(self):
        self.enabled = True
        self.failure = None
        self.scale = 1.0
        self.last = None      # last reported value
        self.latched = None   # value repeated while "stuck"


def _report(ch: _Channel, value, bits: int, zero):
    """Apply the channel's failure and enable state to a fresh reading.

    Returns (value to report, fields_updated bits).
    """
    f = ch.failure
    if f is None or f == "noise":
        out = value
    elif f == "stuck":
        if ch.latched is None:
            ch.latched = value
        out = ch.latched
    elif f == "zero":
        out = zero
    else:                      # "off"
        return zero, 0
    if not ch.enabled:
        return zero, 0
    ch.last = out
    return out, bits


def _quant_clip(x: float, res: float, inv_res: float, lim: float) -> float:
    if inv_res:
        x = res * math.floor(x * inv_res + 0.5)
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


def _quant(x: float, res: float, inv_res: float) -> float:
    if inv_res:
        return res * math.floor(x * inv_res + 0.5)
    return x


def _floats(x):
    return x.tolist() if isinstance(x, np.ndarray) else x


def _int_clip(x: float, lo: int, hi: int) -> int:
    i = int(math.floor(x + 0.5))
    return lo if i < lo else hi if i > hi else i


# ------------------------------------------------------------------- suite

class SensorSuite:
    """Sensor readings from truth for one run (see the module docstring).

    Parameters
    ----------
    cfg : Sensors
        The vehicle file's ``sensors`` section.
    rng : numpy.random.Generator
        The run's generator (seeded by the plant's ``--seed``); the only source
        of randomness.
    home_lat_deg, home_lon_deg, home_alt_m : float
        Home (the NED origin): latitude and longitude in degrees, altitude MSL in m.
    frame_dt_s : float
        Sensor frame period: :meth:`imu` is called once per frame.
    n_rotors : int
        Length of the rotor-speed vector.
    """

    def __init__(self, cfg: Sensors, rng: np.random.Generator, home_lat_deg: float,
                 home_lon_deg: float, home_alt_m: float, frame_dt_s: float,
                 n_rotors: int = 4):
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not (frame_dt_s > 0.0 and math.isfinite(frame_dt_s)):
            raise ValueError(f"frame_dt_s must be finite and > 0, got {frame_dt_s!r}")
        if not (abs(home_lat_deg) < 89.0):
            raise ValueError(f"home_lat_deg must be within (-89, 89) deg for the flat-Earth "
                             f"position mapping, got {home_lat_deg!r}")
        if not (-180.0 <= home_lon_deg <= 180.0):
            raise ValueError(f"home_lon_deg must be within [-180, 180] deg, got {home_lon_deg!r}")
        if not math.isfinite(home_alt_m):
            raise ValueError(f"home_alt_m must be finite, got {home_alt_m!r}")
        if n_rotors < 1:
            raise ValueError(f"n_rotors must be >= 1, got {n_rotors!r}")
        self.cfg = cfg
        self.frame_dt_s = float(frame_dt_s)
        self.home_lat_deg = float(home_lat_deg)
        self.home_lon_deg = float(_wrap_lon(home_lon_deg))
        self.home_alt_m = float(home_alt_m)
        self.n_rotors = int(n_rotors)

        # One independent stream per sensor, all seeded from the run's generator.
        seeds = rng.integers(0, 2**63 - 1, size=5)
        g_imu, g_mag, g_baro, g_gps, g_rotor = (np.random.default_rng(int(s)) for s in seeds)
        self._ch = {name: _Channel() for name in SENSOR_NAMES}
        self._ch_accel = self._ch["accel"]
        self._ch_gyro = self._ch["gyro"]
        self._ch_mag = self._ch["mag"]
        self._ch_baro = self._ch["baro"]
        self._ch_gps = self._ch["gps"]
        self._ch_rotor = self._ch["rotor_speed"]

        # Accelerometer and gyro: per frame 3 white + 3 walk normals each.
        imu = cfg.imu
        dt = self.frame_dt_s
        self._acc_sigma = imu.accel_noise_density / math.sqrt(dt)
        self._acc_walk = imu.accel_bias_walk * math.sqrt(dt)
        self._acc_res = imu.accel_resolution
        self._acc_inv = 1.0 / imu.accel_resolution if imu.accel_resolution > 0.0 else 0.0
        self._acc_lim = imu.accel_range
        self._gyr_sigma = imu.gyro_noise_density / math.sqrt(dt)
        self._gyr_walk = imu.gyro_bias_walk * math.sqrt(dt)
        self._gyr_res = imu.gyro_resolution
        self._gyr_inv = 1.0 / imu.gyro_resolution if imu.gyro_resolution > 0.0 else 0.0
        self._gyr_lim = imu.gyro_range
        # Unscaled biases (the noise scale multiplies them at the output).
        self._acc_bias = (imu.accel_initial_bias * g_imu.uniform(-1.0, 1.0, 3)).tolist()
        self._gyr_bias = (imu.gyro_initial_bias * g_imu.uniform(-1.0, 1.0, 3)).tolist()
        self._imu_normals = _Normals(g_imu, 12)

        # Magnetometer.
        m = cfg.magnetometer
        inc, dec = math.radians(m.inclination_deg), math.radians(m.declination_deg)
        self.mag_ned_G = (m.field_G * math.cos(inc) * math.cos(dec),
                          m.field_G * math.cos(inc) * math.sin(dec),
                          m.field_G * math.sin(inc))
        self._mag_period = 1.0 / m.rate_hz
        self._mag_next = -math.inf
        self._mag_res = m.resolution_G
        self._mag_inv = 1.0 / m.resolution_G if m.resolution_G > 0.0 else 0.0
        self._mag_held = _ZERO3
        self._mag_normals = _Normals(g_mag, 3)

        # Barometer: noise, drift step.
        b = cfg.barometer
        self._baro_period = 1.0 / b.rate_hz
        self._baro_next = -math.inf
        self._baro_t_last = None
        self._baro_drift = 0.0          # unscaled, Pa
        self._baro_res = b.resolution_Pa
        self._baro_inv = 1.0 / b.resolution_Pa if b.resolution_Pa > 0.0 else 0.0
        self._baro_held = _ZERO3        # (hPa, m, degC)
        self._baro_normals = _Normals(g_baro, 2)

        # GPS: latency buffer, schedule, unit-variance wander from its stationary law.
        gps = cfg.gps
        self._gps_period = 1.0 / gps.rate_hz
        self._gps_next = -math.inf
        self._gps_t_last = None
        self._wander = g_gps.standard_normal(3).tolist()
        self._gps_normals = _Normals(g_gps, 9)
        self._truth = deque(maxlen=int(math.ceil(gps.latency_s / dt)) + 4)
        self._warned_buffer = False
        self._lat_per_m = _DEG / EARTH_RADIUS_M
        self._gps_offset = (0.0, 0.0, 0.0)       # jump: lat deg, lon deg, alt m
        self._gps_drift = (0.0, 0.0)             # m/s north, east
        self._gps_drift_base = (0.0, 0.0)        # drift offset (m) reached at _gps_drift_t0
        self._gps_drift_t0 = 0.0
        self._lon_per_m = _DEG / (EARTH_RADIUS_M * math.cos(math.radians(self.home_lat_deg)))

        # Rotor speed.
        self._rotor_normals = _Normals(g_rotor, self.n_rotors, as_array=True)

    # ------------------------------------------------------------ controls

    def _channel(self, sensor: str) -> _Channel:
        try:
            return self._ch[sensor]
        except KeyError:
            raise ValueError(f"unknown sensor {sensor!r}; sensors are "
                             f"{', '.join(SENSOR_NAMES)}") from None

    def set_noise_scale(self, sensor: str, k: float) -> None:
        """Multiply every noise figure of ``sensor`` by ``k`` >= 0 (0: noiseless)."""
        if not (k >= 0.0 and math.isfinite(k)):
            raise ValueError(f"noise scale of {sensor!r} must be finite and >= 0, got {k!r}")
        self._channel(sensor).scale = float(k)

    def set_failure(self, sensor: str, mode: str | None) -> None:
        """Fail ``sensor`` with one of :data:`FAILURE_MODES`, or clear it with ``None``."""
        ch = self._channel(sensor)
        if mode is not None and mode not in FAILURE_MODES:
            raise ValueError(f"unknown failure mode {mode!r} for {sensor!r}; modes are "
                             f"{', '.join(FAILURE_MODES)} or None")
        if mode == "stuck" and ch.failure != "stuck":
            ch.latched = ch.last.copy() if isinstance(ch.last, np.ndarray) else ch.last
        ch.failure = mode
        log.info("sensor %s failure set to %s", sensor, mode)

    def set_gps_offset(self, north_deg: float, east_deg: float, up_m: float) -> None:
        """A GPS position jump: add these to latitude, longitude (deg) and altitude (m)."""
        vals = (north_deg, east_deg, up_m)
        if not all(math.isfinite(v) for v in vals) or abs(north_deg) > 1.0 \
                or abs(east_deg) > 1.0:
            raise ValueError(f"GPS offset {vals!r}: must be finite, |lat|, |lon| <= 1 deg")
        self._gps_offset = tuple(float(v) for v in vals)
        log.info("GPS offset %.7f deg N, %.7f deg E, %.2f m up", *vals)

    def set_gps_drift(self, north_m_s: float, east_m_s: float, t_s: float) -> None:
        """A GPS drift: the position offset grows at (north, east) m/s from ``t_s`` on;
        (0, 0) removes it."""
        if not all(math.isfinite(v) and abs(v) <= 100.0 for v in (north_m_s, east_m_s)):
            raise ValueError(f"GPS drift ({north_m_s!r}, {east_m_s!r}) m/s: must be finite, "
                             f"|rate| <= 100 m/s")
        if north_m_s == 0.0 and east_m_s == 0.0:
            self._gps_drift_base = (0.0, 0.0)
        else:
            self._gps_drift_base = self.gps_drift_m(t_s)
        self._gps_drift = (float(north_m_s), float(east_m_s))
        self._gps_drift_t0 = float(t_s)

    @property
    def gps_offset(self) -> tuple[float, float, float]:
        """The GPS jump in force: (lat deg, lon deg, alt m)."""
        return self._gps_offset

    def gps_drift_m(self, t_s: float) -> tuple[float, float]:
        """The drift's offset (north, east) m at ``t_s``."""
        dt = t_s - self._gps_drift_t0
        return (self._gps_drift_base[0] + self._gps_drift[0] * dt,
                self._gps_drift_base[1] + self._gps_drift[1] * dt)

    def set_enabled(self, sensor: str, enabled: bool) -> None:
        """Report ``sensor`` (True) or leave it out of the messages (False)."""
        self._channel(sensor).enabled = bool(enabled)

    def noise_scale(self, sensor: str) -> float:
        return self._channel(sensor).scale

    def failure(self, sensor: str) -> str | None:
        return self._channel(sensor).failure

    def enabled(self, sensor: str) -> bool:
        return self._channel(sensor).enabled

    @property
    def accel_bias_b(self) -> np.ndarray:
        """Current accelerometer bias (scaled, m/s², body), for truth logs and tests."""
        return self._ch_accel.scale * np.array(self._acc_bias)

    @property
    def gyro_bias_b(self) -> np.ndarray:
        """Current gyro bias (scaled, rad/s, body)."""
        return self._ch_gyro.scale * np.array(self._gyr_bias)

    # ------------------------------------------------------------- frames

    def imu(self, t: float, specific_force_b, w_b, q_ned_b, p_ned) -> ImuSample:
        """The HIL_SENSOR frame at sim time ``t`` (s), once per frame.

        Parameters
        ----------
        t : float
            Sim time, s.
        specific_force_b : (3,) array_like
            True specific force R_ibᵀ(v̇ − g e3), m/s², body.
        w_b : (3,) array_like
            True body rate ω_{b/i}, rad/s, body.
        q_ned_b : (4,) array_like
            Unit attitude quaternion, scalar first.
        p_ned : (3,) array_like
            Position relative to home, m, NED (only the down component is used).
        """
        fx, fy, fz = _floats(specific_force_b)
        wx, wy, wz = _floats(w_b)
        n = self._imu_normals.row()
        fields = 0

        # Accelerometer: truth + bias + white noise; then the bias walks one frame.
        ch = self._ch_accel
        k = ch.scale
        s = FAILED_NOISE["accel"] if ch.failure == "noise" else k * self._acc_sigma
        bx, by, bz = self._acc_bias
        res, inv, lim = self._acc_res, self._acc_inv, self._acc_lim
        value = (_quant_clip(fx + k * bx + s * n[0], res, inv, lim),
                 _quant_clip(fy + k * by + s * n[1], res, inv, lim),
                 _quant_clip(fz + k * bz + s * n[2], res, inv, lim))
        w = self._acc_walk
        self._acc_bias = [bx + w * n[3], by + w * n[4], bz + w * n[5]]
        accel, bits = _report(ch, value, ACCEL_BITS, _ZERO3)
        fields |= bits

        # Gyroscope.
        ch = self._ch_gyro
        k = ch.scale
        s = FAILED_NOISE["gyro"] if ch.failure == "noise" else k * self._gyr_sigma
        bx, by, bz = self._gyr_bias
        res, inv, lim = self._gyr_res, self._gyr_inv, self._gyr_lim
        value = (_quant_clip(wx + k * bx + s * n[6], res, inv, lim),
                 _quant_clip(wy + k * by + s * n[7], res, inv, lim),
                 _quant_clip(wz + k * bz + s * n[8], res, inv, lim))
        w = self._gyr_walk
        self._gyr_bias = [bx + w * n[9], by + w * n[10], bz + w * n[11]]
        gyro, bits = _report(ch, value, GYRO_BITS, _ZERO3)
        fields |= bits

        # Magnetometer at its own rate: R_ibᵀ B_ned + noise.
        if t >= self._mag_next - _EPS_S:
            self._mag_next += self._mag_period
            if self._mag_next <= t + _EPS_S:
                self._mag_next = t + self._mag_period
            mx, my, mz = body_from_ned(*_floats(q_ned_b), *self.mag_ned_G)
            ch = self._ch_mag
            s = (FAILED_NOISE["mag"] if ch.failure == "noise"
                 else ch.scale * self.cfg.magnetometer.noise_G)
            nm = self._mag_normals.row()
            res, inv = self._mag_res, self._mag_inv
            value = (_quant(mx + s * nm[0], res, inv), _quant(my + s * nm[1], res, inv),
                     _quant(mz + s * nm[2], res, inv))
            self._mag_held, bits = _report(ch, value, MAG_BITS, _ZERO3)
            fields |= bits

        # Barometer at its own rate: ISA pressure at the true altitude + drift + noise.
        if t >= self._baro_next - _EPS_S:
            self._baro_next += self._baro_period
            if self._baro_next <= t + _EPS_S:
                self._baro_next = t + self._baro_period
            nb = self._baro_normals.row()
            cfg_b = self.cfg.barometer
            if self._baro_t_last is not None:
                elapsed = t - self._baro_t_last
                if elapsed > 0.0:
                    self._baro_drift += cfg_b.drift_walk_Pa * math.sqrt(elapsed) * nb[1]
            self._baro_t_last = t
            T, p, _ = isa(self.home_alt_m - float(p_ned[2]))
            ch = self._ch_baro
            k = ch.scale
            s = FAILED_NOISE["baro"] if ch.failure == "noise" else k * cfg_b.noise_Pa
            pm = _quant(p + k * self._baro_drift + s * nb[0], self._baro_res, self._baro_inv)
            if pm < 0.0:
                pm = 0.0
            value = (pm * 0.01, pressure_altitude_m(pm), T - 273.15)
            self._baro_held, bits = _report(ch, value, BARO_BITS, _ZERO3)
            fields |= bits

        baro = self._baro_held
        return ImuSample(t, np.array(accel), np.array(gyro), np.array(self._mag_held),
                         baro[0], baro[1], baro[2], fields)

    def push_truth(self, t: float, p_ned, v_ned) -> None:
        """Record the true position (m) and velocity (m/s), NED, at ``t``.

        Call once per frame (the buffer holds latency_s / frame_dt_s + 4 entries).
        """
        pn, pe, pd = _floats(p_ned)
        vn, ve, vd = _floats(v_ned)
        self._truth.append((t, pn, pe, pd, vn, ve, vd))

    def gps(self, t: float) -> GpsSample | None:
        """The HIL_GPS message due at ``t``, or ``None`` (not due, disabled, no truth yet).

        The measurement uses the newest pushed truth not later than
        ``t − latency_s`` (the oldest one kept during the first frames).
        """
        if not self._truth or t < self._gps_next - _EPS_S:
            return None
        self._gps_next += self._gps_period
        if self._gps_next <= t + _EPS_S:
            self._gps_next = t + self._gps_period
        cfg = self.cfg.gps

        target = t - cfg.latency_s + _EPS_S
        truth = None
        for entry in reversed(self._truth):
            if entry[0] <= target:
                truth = entry
                break
        if truth is None:
            truth = self._truth[0]
            if len(self._truth) == self._truth.maxlen and not self._warned_buffer:
                self._warned_buffer = True
                log.warning("GPS latency buffer shorter than latency_s = %g s: push_truth() "
                            "must be called once per frame of %g s", cfg.latency_s,
                            self.frame_dt_s)
        t_truth, pn, pe, pd, vn, ve, vd = truth

        n = self._gps_normals.row()
        # Gauss–Markov wander (unit variance), exact over the time since the last sample.
        if self._gps_t_last is not None:
            phi = math.exp(-(t - self._gps_t_last) / cfg.wander_time_s)
            c = math.sqrt(max(0.0, 1.0 - phi * phi))
            w = self._wander
            self._wander = [phi * w[0] + c * n[6], phi * w[1] + c * n[7], phi * w[2] + c * n[8]]
        self._gps_t_last = t
        wn, we, wd = self._wander

        ch = self._ch_gps
        k = ch.scale
        if ch.failure == "noise":
            s_h = s_v = FAILED_NOISE["gps"]
            s_vel = FAILED_NOISE["gps_velocity"]
        else:
            s_h, s_v, s_vel = (k * cfg.horizontal_noise_m, k * cfg.vertical_noise_m,
                               k * cfg.velocity_noise_m_s)
        kh, kv = k * cfg.horizontal_wander_m, k * cfg.vertical_wander_m
        north = pn + kh * wn + s_h * n[0]
        east = pe + kh * we + s_h * n[1]
        down = pd + kv * wd + s_v * n[2]
        if self._gps_drift != (0.0, 0.0) or self._gps_drift_base != (0.0, 0.0):
            dn, de = self.gps_drift_m(t)
            north += dn
            east += de
        off_lat, off_lon, off_up = self._gps_offset
        value = (self.home_lat_deg + north * self._lat_per_m + off_lat,
                 _wrap_lon(self.home_lon_deg + east * self._lon_per_m + off_lon),
                 self.home_alt_m - down + off_up,
                 vn + s_vel * n[3], ve + s_vel * n[4], vd + s_vel * n[5])

        f = ch.failure
        if not ch.enabled:
            return None
        if f == "off":
            return self._gps_sample(t, t_truth, None, k)
        if f == "stuck":
            if ch.latched is None:
                ch.latched = value
            value = ch.latched
        elif f == "zero":
            value = (0.0,) * 6
        ch.last = value
        return self._gps_sample(t, t_truth, value, k)

    def _gps_sample(self, t: float, t_truth: float, value, k: float) -> GpsSample:
        cfg = self.cfg.gps
        if value is None:           # no fix
            nan = math.nan
            return GpsSample(t, t_truth, nan, nan, nan, np.full(3, nan), nan, nan,
                             GPS_FIX_NONE, 0, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN,
                             UINT16_UNKNOWN, 0, 0, 0, UINT16_UNKNOWN)
        lat, lon, alt, vn, ve, vd = value
        eph = k * math.hypot(cfg.horizontal_noise_m, cfg.horizontal_wander_m)
        epv = k * math.hypot(cfg.vertical_noise_m, cfg.vertical_wander_m)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        return GpsSample(
            t, t_truth, lat, lon, alt, np.array((vn, ve, vd)), eph, epv,
            GPS_FIX_3D, cfg.satellites,
            _int_clip(lat * 1e7, -900000000, 900000000),
            _int_clip(lon * 1e7, -1800000000, 1800000000),
            _int_clip(alt * 1e3, -2**31, 2**31 - 1),
            _int_clip(eph * 100.0, 1, UINT16_UNKNOWN - 1),
            _int_clip(epv * 100.0, 1, UINT16_UNKNOWN - 1),
            _int_clip(math.hypot(vn, ve) * 100.0, 0, UINT16_UNKNOWN - 1),
            _int_clip(vn * 100.0, -32767, 32767),
            _int_clip(ve * 100.0, -32767, 32767),
            _int_clip(vd * 100.0, -32767, 32767),
            _int_clip(cog * 100.0, 0, 36000) % 36000)

    def rotor_speed(self, omega_rad_s) -> np.ndarray | None:
        """Measured rotor speeds Ω_j (rad/s) from the true ones, or ``None`` if not reported."""
        omega = np.asarray(omega_rad_s, dtype=float)
        if omega.shape != (self.n_rotors,):
            raise ValueError(f"rotor_speed: expected {self.n_rotors} speeds, got shape "
                             f"{omega.shape}")
        n = self._rotor_normals.row()
        ch = self._ch_rotor
        s = (FAILED_NOISE["rotor_speed"] if ch.failure == "noise"
             else ch.scale * self.cfg.rotor_speed.noise_fraction)
        value = omega * (1.0 + s * n)
        np.maximum(value, 0.0, out=value)
        f = ch.failure
        if not ch.enabled or f == "off":
            return None
        if f == "stuck":
            if ch.latched is None:
                ch.latched = value
            value = ch.latched.copy()
        elif f == "zero":
            value = np.zeros(self.n_rotors)
        ch.last = value
        return value
