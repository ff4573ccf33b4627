"""State estimator of the flight controller: attitude, gyro bias, position, velocity.

The autopilot knows the vehicle at run time only through the sensor frames the
plant sends over MAVLink (HIL_SENSOR at 250 Hz with magnetometer and barometer
flagged at ~50 Hz, HIL_GPS at 10 Hz with ~100 ms latency).  This module turns
them into the state the controller feeds back on.  It is a pure part: no clock,
no global, no I/O; time is the simulated ``time_usec`` of the messages, given in
seconds as ``t_s`` by the caller.

Frames and units (docs/model.md §1)
------------------------------
NED world frame about the home position (flat earth), FRD body frame.
``q_ned_b`` is the unit quaternion (scalar first, Hamilton) that maps body
components to NED components, ``R_ned_b`` its matrix.  ``w_b`` is the body
angular rate (rad/s), ``p_ned`` (m) and ``v_ned`` (m/s) position and velocity,
``accel_ned`` the kinematic acceleration (m/s², gravity removed, 0 at rest).
The accelerometer reports specific force ``f_b`` = R_ned_bᵀ (a_ned − g e3),
(0, 0, −9.81) m/s² at rest.  SI units everywhere; a non-SI quantity says so in
its name (``lat_deg``).

API
---
``Estimator(params=EstimatorParams())``, then for every message in arrival order:

* ``update_imu(t_s, accel_b, gyro_b, mag_b=None, baro_alt_m=None)``: one
  HIL_SENSOR frame; pass ``mag_b`` (gauss) and ``baro_alt_m`` (pressure
  altitude, m) only when ``fields_updated`` flags them (bits 6-8, 11);
* ``update_gps(t_s, lat_deg, lon_deg, alt_m, vel_ned, fix_type, satellites,
  eph_m=None, epv_m=None)``: one HIL_GPS (degE7 · 1e-7, mm · 1e-3, cm/s · 1e-2);
* ``state()`` → :class:`EstimatorState` (q_ned_b, w_b, p_ned, v_ned,
  accel_ned, gyro_bias_b, home);
* ``health(t_s=None)`` → :class:`EstimatorHealth` (aligned, attitude_ok,
  velocity_ok, position_ok, gps_ok, home_set, converged, test ratios, sigmas,
  counters, reasons);
* ``set_home(lat_deg, lon_deg, alt_m)``, ``reset(keep_home=False)``;
* ``set_landed(landed)``: the land detector's word, for the zero-velocity update
  at rest without GPS (see ``autopilot.estimation.navigation``).

Wiring
------
::

     gyro_b ────────────────▶ ┌──────────────────────────┐ q_ned_b, biases
     accel_b ─┬─────────────▶ │ attitude: multiplicative │─────────────┬──▶ state()
     mag_b ───┼─────────────▶ │ EKF, 8 error states      │◀──┐ tilt    │
              │               └──────────────────────────┘   │ from    │
              │                         │ R_ned_b            │ GPS Δv  │
              ▼                         ▼                    │ window  │
       a_rot_ned = R_ned_b (f_b − b_a) + g e3 ───────────────┼────┐    │
              │                                              │    │    │
              ▼ ring buffer, gps_delay_s deep                │    ▼    │
     ┌───────────────────────────────┐     Φ(τ) δx     ┌───────────────┐
     │ delayed NED filter at t − L:  │───────────────▶ │ now predictor │──▶ state()
     │ linear KF per axis [p, v, b]  │                 │ p, v at t     │
     │ (+ baro offset on the D axis) │                 └───────────────┘
     └───────────────────────────────┘
        ▲ GPS p, v, fused at their measurement time t_s − L (+ GPS altitude error g on D)
        ▲ baro altitude, buffered with its IMU frame; v = 0 at rest without GPS


Sensor gaps
-----------
A step between IMU frames longer than ``imu_dt_max_s`` (or one the caller announces
with ``reset_after_gap``, having seen the frames stop) is a gap: nothing was measured
in it, and the vehicle may have done anything its motors allowed (in a lockstep gap
they hold the last command for 0.5 s, then stop).  As a flight EKF does over an
outage, the filter propagates honestly and lets the measurements re-initialise it:

* the attitude turns over the whole gap at the mean of the rates at its two ends, and
  each attitude error variance grows by (``gap_rate_sigma_rad_s`` · gap)², capped;
* position and velocity are predicted over it on the mean of the accelerations at its
  ends, and their variances grow by what an unobserved acceleration of
  ``gap_accel_sigma_m_s2`` could have done (v by a·gap, p by a·gap²/2);
* so the first barometer sample and GPS fixes after the gap pass their gates and
  re-initialise height, position and velocity with a gain near 1 (once the delayed
  horizon has crossed the gap, 0.1 s after it), with no reset and nothing gated out;
  fixes measured inside the gap are dropped (no state there); the baro offset, the GPS
  altitude error and the biases are kept (they do not change in seconds);
* the tilt is re-observed by the GPS tilt window, with a gain near 1 too, at the first
  window after the gap (0.6 s after it in a 1 s lockstep gap at 10 m: a 12.5° error
  went to 0.2°).  Until then the gravity direction waits (a vehicle catching itself
  after a gap is accelerating, and with the grown covariance the accelerometer would
  take its thrust for the vertical; it waits at most ``gps_timeout_s`` without GPS),
  and the tilt's excess variance counts as velocity noise on N and E, so the GPS
  velocity is not gated out while the tilt error drives the velocity off.

Re-levelling from the accelerometer alone, as at the alignment, is not done: right
after a gap the vehicle is falling or catching itself, and a multirotor's accelerometer
points along its thrust: hovering on a wrong tilt it reads level, so only the GPS
velocity change shows that error.


Parts (``autopilot/estimation/``)
---------------------------------
This module is the façade: it checks the inputs at the wire, keeps the clock
and the GPS bookkeeping, and composes the parts, which keep their own state:

* ``alignment``: :class:`AlignmentWindow`, the static window (initial attitude,
  gyro bias);
* ``attitude_filter``: :class:`AttitudeFilter`, the multiplicative EKF (gravity
  direction, magnetic heading, GPS tilt window) and its design notes;
* ``navigation``: :class:`NavFilter`, the delayed NED filter and its now-predictor
  (GPS, barometer, zero velocity, home) and its design notes;
* ``health``: :class:`HealthMonitor` (counters, test ratios) and ``assess``, the
  :class:`EstimatorHealth` report;
* ``params``, ``records``: :class:`EstimatorParams`, the outputs and the named
  records the parts pass each other (buffered IMU frame, GPS fix, tilt window).

Example
-------
>>> est = Estimator()
>>> for k in range(100):
...     est.update_imu(k * 0.004, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0),
...                    mag_b=(0.25, 0.0, 0.433), baro_alt_m=488.0)
>>> est.health().attitude_ok
True
"""

from __future__ import annotations

import logging
import math
from typing import Sequence

from .estimation.alignment import AlignmentWindow
from .estimation.attitude_filter import AttitudeFilter
from .estimation.health import HealthMonitor, assess
from .estimation.navigation import NavFilter
from .estimation.params import EstimatorParams
from .estimation.records import EstimatorHealth, EstimatorState, GpsFix
from .geo import EARTH_RADIUS_M

_LOG = logging.getLogger(__name__)

_DEG = math.pi / 180.0


class Estimator:
    """Attitude (MEKF) and delayed-horizon NED Kalman filter; see the module docstring.

    Parameters
    ----------
    params : EstimatorParams
        Gains, noises, gates and thresholds.

    Notes
    -----
    Call :meth:`update_imu` for every HIL_SENSOR frame (pass ``mag_b`` and
    ``baro_alt_m`` only when ``fields_updated`` flags them) and
    :meth:`update_gps` for every HIL_GPS, in the order they arrive.  Each update
    costs tens of microseconds (``benchmarks/estimator_update.py``).
    """

    def __init__(self, params: EstimatorParams = EstimatorParams()) -> None:
        if not isinstance(params, EstimatorParams):
            raise TypeError(f"params must be EstimatorParams, not {type(params).__name__}")
        self._prm = params
        self._rest_w2 = params.at_rest_gyro_max_rad_s ** 2
        self._start(home=None)

    # ------------------------------------------------------------------ lifecycle
    def _start(self, home: tuple[float, float, float, float] | None) -> None:
        p = self._prm
        self._t_imu: float | None = None
        self._gap_announced = False               # reset_after_gap: the next frame ends a gap
        self._aligned = False
        self._mon = HealthMonitor(p)
        self._align = AlignmentWindow()
        self._att = AttitudeFilter(p, self._mon)
        self._nav = NavFilter(p, self._mon, self._att, home)
        # GPS bookkeeping
        self._t_gps_rx: float | None = None       # arrival of the latest good fix
        self._gps_fix: tuple[int, int] | None = None    # (fix_type, satellites) of the latest

    def reset(self, keep_home: bool = False) -> None:
        """Forget everything (alignment, biases, position); optionally keep the home."""
        self._start(self._nav.home if keep_home else None)

    def reset_after_gap(self, gap_s: float) -> None:
        """The caller saw the sensor frames stop for ``gap_s`` seconds: the next IMU frame
        ends a gap even if its step is not longer than ``imu_dt_max_s`` (a longer step is
        one anyway).  See "Sensor gaps" in the module docstring for what a gap does."""
        if gap_s > 0.0:
            self._gap_announced = True

    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Set the NED origin (lat, lon in degrees, alt m MSL); shifts an estimate already made."""
        vals = (float(lat_deg), float(lon_deg), float(alt_m))
        if not all(math.isfinite(v) for v in vals) or abs(vals[0]) > 89.0 or abs(vals[1]) > 180.0:
            raise ValueError(f"home {vals} is not a valid (lat_deg, lon_deg, alt_m)")
        self._nav.move_home((vals[0], vals[1], vals[2], math.cos(vals[0] * _DEG)))

    def set_landed(self, landed: bool) -> None:
        """The land detector's word: on the ground (True) or not known to be (False).

        Only the zero-velocity update uses it: landed, a still IMU is enough; otherwise
        the estimated speed must also be below ``at_rest_speed_max_m_s``.
        """
        self._nav.landed = bool(landed)

    # ------------------------------------------------------------------ inputs
    def update_imu(self, t_s: float, accel_b: Sequence[float], gyro_b: Sequence[float],
                   mag_b: Sequence[float] | None = None, baro_alt_m: float | None = None) -> None:
        """Process one IMU frame.

        Parameters
        ----------
        t_s : float
            Simulated time of the frame, s (HIL_SENSOR ``time_usec`` · 1e-6).
        accel_b : 3 floats
            Specific force, body FRD, m/s² ((0, 0, −9.81) at rest).
        gyro_b : 3 floats
            Angular rate, body FRD, rad/s.
        mag_b : 3 floats or None
            Magnetic field, body FRD, gauss; only when this frame updated it.
        baro_alt_m : float or None
            Pressure altitude, m; only when this frame updated it.

        A frame with a non-finite or out-of-range accel/gyro/time is dropped and
        counted; a bad mag or baro value drops only that part.
        """
        p = self._prm
        isf = math.isfinite
        try:
            t = float(t_s)
            fx, fy, fz = float(accel_b[0]), float(accel_b[1]), float(accel_b[2])
            wx, wy, wz = float(gyro_b[0]), float(gyro_b[1]), float(gyro_b[2])
        except (TypeError, ValueError, IndexError):
            self._mon.count("imu_malformed")
            return
        if not isf(t + fx + fy + fz + wx + wy + wz):
            self._mon.count("imu_nonfinite")
            return
        f2 = fx * fx + fy * fy + fz * fz
        if f2 > p.accel_max_m_s2 ** 2 or wx * wx + wy * wy + wz * wz > p.gyro_max_rad_s ** 2:
            self._mon.count("imu_range")
            return
        t_prev = self._t_imu
        gap = False
        if t_prev is None:
            dt = 0.0
        else:
            dt = t - t_prev
            if dt <= 0.0:
                self._mon.count("imu_time")
                return
            if dt > p.imu_dt_max_s or self._gap_announced:
                self._mon.count("imu_gap")
                gap = True
        self._gap_announced = False
        self._t_imu = t
        mag = None
        if mag_b is not None:
            try:
                mx, my, mz = float(mag_b[0]), float(mag_b[1]), float(mag_b[2])
                m2 = mx * mx + my * my + mz * mz
                if isf(m2) and 1e-8 < m2 < p.mag_max_gauss ** 2:
                    mag = (mx, my, mz)
                else:
                    self._mon.count("mag_invalid")
            except (TypeError, ValueError, IndexError):
                self._mon.count("mag_invalid")
        baro = None
        if baro_alt_m is not None:
            try:
                b = float(baro_alt_m)
                if isf(b) and p.baro_alt_min_m <= b <= p.baro_alt_max_m:
                    baro = b
                else:
                    self._mon.count("baro_invalid")
            except (TypeError, ValueError):
                self._mon.count("baro_invalid")

        if not self._aligned:
            done = self._align.step(p, self._mon, t, fx, fy, fz, wx, wy, wz, mag)
            if done is not None:
                self._finish_alignment(t, with_mag=done)
            return
        att = self._att
        nav = self._nav
        ba = att.ba
        fx -= ba[0]
        fy -= ba[1]
        f2 = fx * fx + fy * fy + fz * fz

        # ---- attitude: prediction, then the measurements (accumulated, injected once) ----
        if gap:
            R = att.predict_across_gap(wx, wy, wz, dt, t)
            _LOG.info("t=%.3f s: IMU gap of %.3f s: attitude, velocity and position "
                      "uncertainties grown, re-initialised from the next measurements", t, dt)
        else:
            R = att.predict(wx, wy, wz, dt)
        dxa = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        fused = False
        fn = math.sqrt(f2)
        dev = abs(fn - p.gravity_m_s2)
        # after a sensor gap the tilt waits for the GPS tilt window, and so does the
        # heading: the magnetic heading is read through the tilt (an error ε of it reads
        # as about ε·tan(inclination), 2ε at 65°), so fused on the gap's tilt it pulled
        # the yaw 30° off, which the gate then held against the right heading for 5 s
        # while the vehicle flew away (measured, 1 s gap in a 10 m hover)
        tilt_waits = att.gap_end_s is not None and att.gravity_waits(t, nav.gps_vel_recent(t))
        if dev < p.accel_norm_max_error_m_s2 and fn > 0.0 and not tilt_waits:
            a_man = nav.manoeuvre_accel(R, att.w_b, t)
            fused |= att.fuse_gravity(dxa, R, fx, fy, fz, fn, dev, a_man, t)
        if mag is not None:
            if tilt_waits:
                self._mon.gate_count("mag_waits_tilt")
            else:
                fused |= att.fuse_mag(dxa, R, mag, t)
        if fused:
            R = att.inject(dxa)
        # at rest: the IMU still on every frame (checked now, used at the horizon)
        ox, oy, oz = att.w_b
        if (dev < p.at_rest_accel_max_m_s2 and ox * ox + oy * oy + oz * oz < self._rest_w2
                and not gap):
            if nav.still_since is None:
                nav.still_since = t
        else:
            nav.still_since = None

        # ---- navigation: rotate the specific force, predict now, buffer, run the horizon ---
        nav.advance(t, dt, R, fx, fy, fz, baro, gap)

    def update_gps(self, t_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                   vel_ned: Sequence[float], fix_type: int, satellites: int,
                   eph_m: float | None = None, epv_m: float | None = None) -> None:
        """Queue one GPS fix for fusion at its measurement time ``t_s − gps_delay_s``.

        Parameters
        ----------
        t_s : float
            Simulated time of the HIL_GPS message, s.
        lat_deg, lon_deg : float
            WGS-84 latitude and longitude, degrees (from degE7 · 1e-7).
        alt_m : float
            Altitude MSL, m (from mm · 1e-3).
        vel_ned : 3 floats
            Ground velocity NED, m/s (from cm/s · 1e-2).
        fix_type, satellites : int
            Used only when ≥ ``gps_min_fix_type`` and ≥ ``gps_min_satellites``.
        eph_m, epv_m : float or None
            Receiver's 1σ accuracy estimates, m; the filter uses the larger of
            these and its own noise parameters (655.35 m, MAVLink's UINT16_MAX
            cm, means unknown and is ignored).
        """
        p = self._prm
        try:
            t = float(t_s)
            lat, lon, alt = float(lat_deg), float(lon_deg), float(alt_m)
            vn, ve, vd = float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2])
            fix, sats = int(fix_type), int(satellites)
        except (TypeError, ValueError, IndexError, OverflowError):
            self._mon.count("gps_malformed")
            return
        if not math.isfinite(t + lat + lon + alt + vn + ve + vd) or abs(lat) > 89.0 \
                or abs(lon) > 180.0 or vn * vn + ve * ve + vd * vd > 1e4:
            self._mon.count("gps_invalid")
            return
        self._gps_fix = (fix, sats)
        if fix < p.gps_min_fix_type or sats < p.gps_min_satellites:
            self._mon.count("gps_poor_fix")
            return
        sh, sv = p.gps_pos_noise_ne_m, p.gps_pos_noise_d_m
        for val, name in ((eph_m, "h"), (epv_m, "v")):
            if val is None:
                continue
            try:
                v = float(val)
            except (TypeError, ValueError):
                v = math.nan
            if not (math.isfinite(v) and v >= 0.0):
                self._mon.count("gps_accuracy_invalid")     # ignore the hint, keep the fix
            elif v >= 655.0:
                pass                                    # UINT16_MAX cm: "unknown" in MAVLink
            elif name == "h":
                sh = max(sh, v)
            else:
                # epv covers white noise and the slow error; the latter is the state g
                sv = max(sv, math.sqrt(max(v * v - p.gps_alt_wander_m ** 2, 0.0)))
        nav = self._nav
        if nav.home is None:
            nav.home = (lat, lon, alt, math.cos(lat * _DEG))
            _LOG.info("home set from GPS: %.7f %.7f %.2f m", lat, lon, alt)
        self._t_gps_rx = t
        nav.gps_pending.append(GpsFix(t - p.gps_delay_s, t, lat, lon, alt, vn, ve, vd, sh, sv))


    # ------------------------------------------------------------------ outputs
    def reset_counts(self) -> tuple[int, int]:
        """(horizontal, vertical) position resets to the GPS after long rejection, so far.

        Added for the flight logic, which moves its setpoints with a reset (as PX4's
        xy/z_reset_counter); it reads the counters the gate already keeps."""
        gated = self._mon.gated
        return gated.get("gps_reset_h", 0), gated.get("gps_reset_d", 0)

    def state(self) -> EstimatorState:
        """The current estimate (see :class:`EstimatorState`)."""
        att = self._att
        nav = self._nav
        q0, q1, q2, q3 = att.q
        if q0 < 0.0:
            q0, q1, q2, q3 = -q0, -q1, -q2, -q3
        xn = nav.xn
        a = nav.a_rot
        bg = att.bg
        home = None if nav.home is None else nav.home[:3]
        return EstimatorState(
            t_s=self._t_imu if self._t_imu is not None else 0.0,
            q_ned_b=(q0, q1, q2, q3), w_b=att.w_b,
            p_ned=(xn[0][0], xn[1][0], xn[2][0]), v_ned=(xn[0][1], xn[1][1], xn[2][1]),
            accel_ned=(a[0] - xn[0][2], a[1] - xn[1][2], a[2] - xn[2][2]),
            gyro_bias_b=(bg[0], bg[1], bg[2]), home=home)

    def health(self, t_s: float | None = None) -> EstimatorHealth:
        """Health flags, sigmas, test ratios, counters and failing checks.

        ``t_s`` (s) evaluates the GPS age at that time; default: the latest IMU frame.
        """
        t = self._t_imu if t_s is None else float(t_s)
        return assess(self._prm, t, self._aligned, self._att, self._nav, self._mon,
                      self._t_gps_rx, self._gps_fix)

    # ------------------------------------------------------------------ alignment
    def _finish_alignment(self, t: float, with_mag: bool) -> None:
        """Start both filters from the alignment window that closed at ``t``."""
        p = self._prm
        al = self._align
        q, roll, pitch, yaw = al.attitude(p, with_mag)
        bg, sb = al.gyro_bias(p, self._mon, t)
        self._att.start(q, with_mag, bg, sb)
        self._nav.start()
        self._aligned = True
        _LOG.info("aligned at t=%.3f s: roll %.2f° pitch %.2f° yaw %.2f°%s", t, roll / _DEG,
                  pitch / _DEG, yaw / _DEG, "" if with_mag else " (no magnetometer)")


__all__ = ["Estimator", "EstimatorParams", "EstimatorState", "EstimatorHealth", "EARTH_RADIUS_M"]
