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
  at rest without GPS (see ``_zero_velocity``).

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

Attitude: multiplicative EKF
----------------------------
Error state δx = [δθ_ned (3), δb_g (3), δb_a (2)]: the attitude error in NED,
``R_true = (I + [δθ×]) R_est``, the gyro bias and the accelerometer bias on
body x and y.  In NED the error dynamics do not depend on the body rate:
δθ' = −R_ned_b (δb_g + n_g), biases random walks, so the 8×8 covariance
propagation is a few dozen float operations.  The measurements are all scalar
with sparse H rows, fused sequentially in plain Python floats:

* accelerometer as gravity direction (every IMU frame): the NED tilt error is
  ``y = unit(R (f_b − b_a)) × (−e3)`` ≈ δθ⊥ + (R δb_a / g) × (−e3).  Its noise
  is a floor for accelerometer noise and unmodelled hover accelerations,
  **de-weighted** by |‖f‖ − g| and by a manoeuvre acceleration (the larger of
  the centripetal ‖w_b × v_b‖ and, while GPS aids the navigation filter, the
  low-passed kinematic acceleration a_rot − b of that filter, which has no GPS
  lag and is not fooled by a tilt error because b absorbs tilt × g), and
  skipped when ‖f‖ is far from g.  ‖f‖ alone cannot see a coordinated turn or
  a gentle acceleration (1 m/s² changes ‖f‖ by 0.5 %).
* magnetometer, heading only: the field is rotated to NED with the current
  attitude and its horizontal part gives a heading; H = e_z, so the
  inclination (the vertical part) is projected out and a magnetic disturbance
  cannot tilt the attitude.  The tilt uncertainty leaking through the
  inclination (tan(inc) × tilt error) is added to the measurement noise.
* GPS velocity-change window (every ``gps_tilt_window_s``, at the delayed
  horizon): over a window between two GPS fixes the integral of R_est f_b must
  equal Δv_gps − g e3 T.  This is exact kinematics, valid during any manoeuvre
  where the gravity assumption fails, and it keeps the tilt right while the
  gravity measurement is de-weighted.

The accelerometer bias states exist because, without them, a horizontal
accelerometer bias b is seen as a body-fixed tilt offset ε = b/g, and under a
sustained yaw rate ω the filter can only explain that offset as a gyro bias
error ε × ω (3.5 mrad/s for 0.05 m/s² at 0.5 rad/s).  With them, rotation makes
b observable.  At a fixed heading it is not: the tilt then carries the bias
as ‖b‖/g (0.3° per 0.05 m/s²), which the covariance reports honestly.

Why an MEKF rather than a Mahony complementary filter: the pre-arm checks want
an honest convergence signal, and the EKF gives one (the covariance, and
innovation test ratios normalised by it).  It also weights the three tilt
sources correctly against each other as the de-weighting changes, converges
fast from the alignment and slowly afterwards without a hand-made gain
schedule, and carries the accelerometer bias, which a fixed-gain filter cannot
separate from gyro bias under rotation.  Written in NED error form with scalar
updates it costs about 40 µs a frame in CPython (the whole update_imu, GPS
fusion included, averages under 50 µs: ``benchmarks/estimator_update.py``).

Position and velocity: delayed linear Kalman filter
---------------------------------------------------
The accelerometer rotated to NED plus gravity, ``a_rot_ned``, drives
p' = v, v' = a_rot − b, where b is a slowly wandering acceleration error (on N
and E it absorbs the tilt error × g and the accelerometer bias, on D the
accelerometer z bias).  The three axes are independent linear filters; N and E
see identical measurements and noise, so they share one 3×3 covariance.

Height.  The D axis has two more states: the barometer offset ``o``
(baro_alt = −p_d + o), a random walk at the baro's drift rate, and the GPS
altitude's slow error ``g`` (gps_d = p_d + g + white noise), a first-order
Gauss–Markov process (``gps_alt_wander_m``, ``gps_alt_wander_tau_s``).  A
receiver's altitude error is mostly that slow wander (docs/model.md §9: 1 m over
60 s, beside 0.5 m white); fused as white noise it moved the height by the
wander itself (0.5–2.6 m RMS over a 6-min replay, −2.3 m to +1.8 m after landing).
With ``g`` the GPS altitude only corrects the baro offset over times longer than
its correlation time, so the height is the barometer's: its error is the baro
drift since the start (0.0087 m/√s), ≈ 0.1–0.2 m over minutes.  The height is
referenced to where the vehicle aligned (p_d = 0 there, held by the baro); the
first GPS fix only names that point's altitude (home), so the reported height
above home reads 0 on the ground whatever the fix's error.  In that frame g is
the error relative to the home fix, w(t) − w(t₀) − n₀: it starts at the white
variance and its stationary variance is 2σ².  The GPS vertical velocity is
white and is fused as is; it observes the accelerometer z bias.

At rest without aiding (no GPS velocity fused for ``gps_timeout_s``), the
filter fuses v_ned = 0 at 10 Hz, as EKF2's zero-velocity update: the IMU is
still on every frame for ``at_rest_min_s`` (‖gyro − bias‖ and |‖f‖ − g| below
thresholds set by the sensor noise) and either the land detector says landed
(:meth:`Estimator.set_landed`) or the estimated speed is below
``at_rest_speed_max_m_s`` (a constant-velocity cruise is IMU-still too).

Latency (delayed-state approach, as PX4's EKF2 fusion horizon): every IMU frame
is pushed into a ring buffer ``gps_delay_s`` deep; the filter runs at the
delayed horizon t − L on the buffered frames, so a GPS fix measured at
t_s − gps_delay_s is fused at exactly its own time (within one IMU period), and
the baro sample, buffered with its frame, is fused in time order.  A separate
predictor carries p, v to the current time with the newest frames.  Because
the model is linear, a correction δx at the horizon propagates to now as
Φ(τ) δx (τ = t − t_horizon): δp_now = δp + τ δv − τ²/2 δb, δv_now = δv − τ δb.
So the current estimate equals re-running the buffer from the corrected
delayed state, at O(1) cost.

Home is set at the first good GPS fix (fix_type ≥ ``gps_min_fix_type``,
satellites ≥ ``gps_min_satellites``) or by :meth:`Estimator.set_home`; positions
are NED relative to home, dN = Δlat·π/180·R, dE = Δlon·π/180·R·cos(lat_home),
R = 6371 km (as the plant); vertically the GPS reads dD = −(alt − alt_home) + g.

Health
------
:meth:`Estimator.health` is honest by construction: ``attitude_ok`` needs the
alignment and small tilt and heading covariances; ``position_ok`` needs a home,
a GPS fix fused within ``gps_timeout_s`` and a small position covariance;
``converged`` additionally needs the gyro-bias covariance down and every
innovation test ratio, seen for at least ``converged_min_history_s`` and averaged
(a running mean, then low-passed over ``test_ratio_filter_tau_s``), below
``converged_test_ratio``.  The gyro bias starts from the mean gyro of the static
alignment window when that window was still (1σ = noise density / √T), so the
bias covariance is down at once on a vehicle at rest; it is not waited for.
``reasons`` lists, in words short enough for a STATUSTEXT, every check that
fails.  A non-finite or out-of-range input is dropped and counted in
``rejected_inputs``; it never reaches the state.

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
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Sequence

from .attitude import dcm_from_quat as _dcm

_LOG = logging.getLogger(__name__)

EARTH_RADIUS_M = 6371000.0    # as the plant's GPS model and PX4
_DEG = math.pi / 180.0


def _param(default: Any, unit: str, lo: float, hi: float, doc: str):
    """A parameter field: default, unit, allowed range [lo, hi] and description."""
    return field(default=default, metadata={"unit": unit, "min": lo, "max": hi, "doc": doc})


@dataclass(frozen=True)
class EstimatorParams:
    """Every gain, noise figure, gate and threshold of the estimator.

    Each field carries its unit, range and meaning in ``dataclasses.fields(...)
    [i].metadata`` (the same record can drive YAML loading and the MAVLink
    parameter service).  Out-of-range or non-finite values raise ``ValueError``
    naming the field.  Defaults are the docs/model.md §9 sensor figures, inflated
    where the filter must also cover what it does not model (GPS wander, baro
    drift, vibration, tilt errors seen as acceleration errors).
    """

    gravity_m_s2: float = _param(9.81, "m/s^2", 9.7, 9.9, "gravity, as in the plant")

    # --- alignment -----------------------------------------------------------
    align_time_s: float = _param(0.2, "s", 0.0, 10.0,
                                 "static window averaged for the initial alignment")
    align_accel_tolerance_m_s2: float = _param(
        1.0, "m/s^2", 0.01, 5.0, "|‖f‖ − g| above which a frame is not static (window restarts)")
    align_gyro_max_rad_s: float = _param(
        0.2, "rad/s", 0.001, 5.0, "‖gyro‖ above which a frame is not static (window restarts)")
    align_mag_timeout_s: float = _param(
        2.0, "s", 0.0, 60.0, "align without heading if no magnetometer sample by then")
    align_gyro_still_factor: float = _param(
        2.0, "-", 1.0, 100.0,
        "the window's gyro mean is the initial bias only if each axis spreads less than this "
        "× the gyro noise per sample (gyro_noise_rad_s_rthz, itself ×2 the sensor's)")
    init_tilt_sigma_rad: float = _param(0.03, "rad", 1e-4, 1.0, "1σ tilt after alignment")
    init_heading_sigma_rad: float = _param(0.1, "rad", 1e-4, 4.0, "1σ heading after alignment")
    init_gyro_bias_sigma_rad_s: float = _param(
        0.005, "rad/s", 1e-5, 0.5, "1σ gyro bias prior (when the alignment window was not still)")
    init_accel_bias_sigma_m_s2: float = _param(
        0.05, "m/s^2", 1e-5, 5.0, "1σ initial accelerometer bias, body x and y (MODEL §9: ±0.05)")

    # --- attitude process noise -----------------------------------------------
    gyro_noise_rad_s_rthz: float = _param(
        2.0e-4, "rad/s/√Hz", 1e-6, 0.1, "gyro white noise density (MODEL §9: 1e-4, ×2)")
    gyro_bias_walk_rad_s2_rthz: float = _param(
        8.0e-5, "rad/s²/√Hz", 1e-8, 0.01, "gyro bias random walk (MODEL §9: 4e-5, ×2)")
    accel_bias_walk_m_s3_rthz: float = _param(
        3.0e-3, "m/s³/√Hz", 1e-8, 1.0, "accel bias random walk, body x, y (MODEL §9: 3e-3)")

    # --- accelerometer as gravity direction --------------------------------------
    accel_tilt_noise_m_s2: float = _param(
        0.2, "m/s^2", 1e-3, 10.0,
        "1σ per frame of the gravity measurement: accel noise plus unmodelled hover accelerations")
    accel_norm_deweight: float = _param(
        5.0, "-", 0.0, 1e3,
        "adds this × |‖f‖ − g| in quadrature to the gravity measurement 1σ (m/s²)")
    accel_manoeuvre_deweight: float = _param(
        10.0, "-", 0.0, 1e3,
        "adds this × (manoeuvre acceleration − deadband) in quadrature to that 1σ (m/s²)")
    accel_manoeuvre_deadband_m_s2: float = _param(
        0.1, "m/s^2", 0.0, 10.0, "manoeuvre acceleration treated as hover noise")
    accel_manoeuvre_filter_tau_s: float = _param(
        0.1, "s", 0.0, 10.0, "low-pass time constant of the manoeuvre acceleration")
    accel_norm_max_error_m_s2: float = _param(
        2.0, "m/s^2", 0.01, 50.0, "no gravity fusion when |‖f‖ − g| exceeds this")
    gate_accel_sigma: float = _param(5.0, "σ", 1.0, 100.0, "innovation gate, gravity direction")
    accel_force_after_s: float = _param(
        1.0, "s", 0.0, 60.0, "fuse the gravity direction anyway after rejections this long")

    # --- magnetometer, heading only ----------------------------------------------
    mag_noise_gauss: float = _param(0.01, "G", 1e-5, 1.0, "1σ per axis (MODEL §9: 0.005, ×2)")
    mag_heading_noise_floor_rad: float = _param(
        0.01, "rad", 0.0, 1.0, "1σ heading floor (field distortion)")
    mag_declination_rad: float = _param(0.0, "rad", -math.pi, math.pi,
                                        "magnetic declination at home, east positive")
    mag_min_horizontal_gauss: float = _param(
        0.05, "G", 1e-4, 1.0, "no heading fusion when the horizontal field is weaker")
    gate_mag_sigma: float = _param(3.0, "σ", 1.0, 100.0, "innovation gate, magnetic heading")
    mag_force_after_s: float = _param(
        5.0, "s", 0.0, 600.0, "fuse the heading anyway after rejections this long")

    # --- tilt from GPS velocity change ----------------------------------------------
    gps_tilt_window_s: float = _param(
        0.5, "s", 0.1, 10.0, "window of the Δv_gps vs ∫R f tilt measurement (0.1 s steps)")
    gps_tilt_noise_floor_rad: float = _param(0.002, "rad", 0.0, 1.0, "1σ floor of that measurement")
    gate_gps_tilt_sigma: float = _param(5.0, "σ", 1.0, 100.0, "innovation gate, GPS tilt")

    # --- navigation filter process noise -----------------------------------------------
    nav_accel_noise_m_s2_rthz: float = _param(
        0.05, "m/s²/√Hz", 1e-5, 10.0,
        "white acceleration error density in NED (accel noise, vibration, attitude noise × g)")
    nav_accel_bias_walk_ne_m_s3_rthz: float = _param(
        0.01, "m/s³/√Hz", 1e-6, 10.0, "random walk of the N, E acceleration error (tilt × g)")
    nav_accel_bias_walk_d_m_s3_rthz: float = _param(
        0.003, "m/s³/√Hz", 1e-6, 10.0, "random walk of the D acceleration error (MODEL §9)")
    nav_init_accel_bias_sigma_m_s2: float = _param(0.2, "m/s^2", 1e-4, 10.0,
                                                   "1σ initial acceleration error")
    baro_drift_m_rts: float = _param(0.01, "m/√s", 1e-6, 10.0, "baro offset random walk")

    # --- GPS ------------------------------------------------------------------------------
    gps_delay_s: float = _param(
        0.1, "s", 0.0, 0.5, "age of a GPS fix at its t_s (latency); also the fusion horizon")
    gps_pos_noise_ne_m: float = _param(0.5, "m", 0.01, 100.0,
                                       "1σ horizontal position (MODEL §9: 0.3 white + wander)")
    gps_pos_noise_d_m: float = _param(
        0.5, "m", 0.01, 100.0, "1σ vertical position, white part (docs/model.md §9: 0.5)")
    gps_alt_wander_m: float = _param(
        1.0, "m", 0.0, 100.0,
        "1σ of the slow GPS altitude error, Gauss-Markov (docs/model.md §9: 1.0), a state")
    gps_alt_wander_tau_s: float = _param(
        60.0, "s", 1.0, 1e5, "correlation time of that error (docs/model.md §9: 60)")
    gps_vel_noise_ne_m_s: float = _param(0.1, "m/s", 0.001, 10.0, "1σ horizontal velocity")
    gps_vel_noise_d_m_s: float = _param(0.15, "m/s", 0.001, 10.0, "1σ vertical velocity")
    gps_min_fix_type: int = _param(3, "-", 2, 6, "lowest fix_type used (3 = 3D)")
    gps_min_satellites: int = _param(6, "-", 4, 30, "fewest satellites used")
    gps_timeout_s: float = _param(1.0, "s", 0.1, 60.0, "GPS is lost after this long without a fix")
    gps_stale_s: float = _param(
        0.2, "s", 0.01, 10.0, "fixes measured this long before the fusion horizon are dropped")
    gps_reset_after_s: float = _param(
        5.0, "s", 0.5, 600.0, "reset position/velocity to GPS after rejections this long")
    gate_gps_pos_sigma: float = _param(5.0, "σ", 1.0, 100.0, "innovation gate, GPS position")
    gate_gps_vel_sigma: float = _param(5.0, "σ", 1.0, 100.0, "innovation gate, GPS velocity")

    # --- at rest without aiding: zero-velocity fusion ----------------------------------------
    at_rest_gyro_max_rad_s: float = _param(
        0.0125, "rad/s", 1e-4, 1.0,
        "at rest: ‖gyro − bias‖ below this on every frame (4 × the filter's per-frame gyro "
        "noise; a hover shows ~0.02 rad/s per axis)")
    at_rest_accel_max_m_s2: float = _param(
        0.2, "m/s^2", 1e-3, 5.0, "at rest: |‖f‖ − g| below this on every frame (6σ of the "
                                  "accel noise per frame)")
    at_rest_min_s: float = _param(1.0, "s", 0.0, 60.0, "at rest after this long still")
    at_rest_speed_max_m_s: float = _param(
        1.0, "m/s", 0.0, 100.0,
        "unless told landed (set_landed), zero velocity only below this estimated speed: a "
        "cruise at constant velocity is IMU-still too")
    zero_velocity_noise_m_s: float = _param(
        0.05, "m/s", 1e-3, 10.0, "1σ of the zero-velocity measurement at rest (no GPS)")
    zero_velocity_interval_s: float = _param(
        0.1, "s", 0.004, 10.0, "zero velocity is fused this often while at rest without GPS")

    # --- barometer --------------------------------------------------------------------------
    baro_noise_m: float = _param(0.2, "m", 0.001, 100.0, "1σ pressure altitude (MODEL §9: 0.12)")
    gate_baro_sigma: float = _param(5.0, "σ", 1.0, 100.0, "innovation gate, barometer")

    # --- health ----------------------------------------------------------------------------------
    attitude_ok_tilt_sigma_rad: float = _param(0.035, "rad", 1e-4, 1.0,
                                               "attitude_ok: 1σ tilt below")
    attitude_ok_heading_sigma_rad: float = _param(0.09, "rad", 1e-4, 4.0,
                                                  "attitude_ok: 1σ heading below")
    position_ok_sigma_m: float = _param(3.0, "m", 0.01, 1e4,
                                        "position_ok: 1σ horizontal and vertical below")
    velocity_ok_sigma_m_s: float = _param(0.5, "m/s", 0.001, 100.0, "velocity_ok: 1σ below")
    velocity_dead_reckoning_s: float = _param(
        5.0, "s", 0.0, 600.0, "velocity_ok lasts this long without GPS")
    converged_tilt_sigma_rad: float = _param(
        0.0175, "rad", 1e-5, 1.0,
        "converged: 1σ tilt below (includes the accel-bias-equivalent tilt, unobservable at rest)")
    converged_heading_sigma_rad: float = _param(0.035, "rad", 1e-5, 4.0,
                                                "converged: 1σ heading below")
    converged_gyro_bias_sigma_rad_s: float = _param(
        1e-3, "rad/s", 1e-7, 1.0, "converged: 1σ gyro bias below (every axis)")
    converged_pos_sigma_m: float = _param(1.0, "m", 0.01, 1e3, "converged: 1σ position below")
    converged_vel_sigma_m_s: float = _param(0.2, "m/s", 0.001, 10.0, "converged: 1σ velocity below")
    converged_test_ratio: float = _param(
        0.3, "-", 0.01, 1.0, "converged: every low-passed innovation test ratio below")
    test_ratio_filter_tau_s: float = _param(
        2.0, "s", 0.01, 600.0,
        "time constant of the low-passed test ratios (a running mean over a shorter history)")
    converged_min_history_s: float = _param(
        1.0, "s", 0.0, 600.0,
        "converged: each checked measurement has test ratios over at least this long")

    # --- input sanity (checked at the wire) ----------------------------------------------
    imu_dt_max_s: float = _param(0.05, "s", 1e-3, 1.0, "longer IMU gaps propagate at most this")
    accel_max_m_s2: float = _param(160.0, "m/s^2", 10.0, 2000.0, "‖f‖ above is rejected (16 g)")
    gyro_max_rad_s: float = _param(35.0, "rad/s", 1.0, 200.0, "‖w‖ above is rejected (2000 °/s)")
    mag_max_gauss: float = _param(4.0, "G", 0.1, 100.0, "‖m‖ above is rejected")
    baro_alt_min_m: float = _param(-1000.0, "m", -1e4, 0.0, "pressure altitude below is rejected")
    baro_alt_max_m: float = _param(20000.0, "m", 0.0, 1e5, "pressure altitude above is rejected")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = f.metadata["min"], f.metadata["max"]
            if isinstance(f.default, int) and not isinstance(f.default, bool):
                if not isinstance(v, int) or isinstance(v, bool):
                    raise ValueError(f"EstimatorParams.{f.name}: {v!r} is not an integer")
            elif not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"EstimatorParams.{f.name}: {v!r} is not a finite number")
            if not lo <= v <= hi:
                raise ValueError(f"EstimatorParams.{f.name} = {v!r} {f.metadata['unit']} "
                                 f"is outside [{lo}, {hi}]")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any],
                     source: str = "<mapping>") -> "EstimatorParams":
        """Build from a mapping (e.g. parsed YAML); an unknown key is an error naming it."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"{source}: unknown estimator parameter(s) {unknown}")
        return cls(**dict(values))


@dataclass(frozen=True)
class EstimatorState:
    """Estimated state at ``t_s`` (the time of the latest accepted IMU frame).

    ``q_ned_b`` unit quaternion, scalar first, q0 ≥ 0; ``w_b`` gyro minus the
    estimated bias (rad/s); ``p_ned`` m relative to home; ``v_ned`` m/s;
    ``accel_ned`` kinematic acceleration (m/s², 0 at rest); ``gyro_bias_b``
    rad/s; ``home`` = (lat_deg, lon_deg, alt_m MSL) or None.
    """

    t_s: float
    q_ned_b: tuple[float, float, float, float]
    w_b: tuple[float, float, float]
    p_ned: tuple[float, float, float]
    v_ned: tuple[float, float, float]
    accel_ned: tuple[float, float, float]
    gyro_bias_b: tuple[float, float, float]
    home: tuple[float, float, float] | None


@dataclass(frozen=True)
class EstimatorHealth:
    """What the pre-arm checks and failsafes may rely on.

    Test ratios are innovation² / (gate² · innovation variance): above 1 the
    measurement was rejected.  ``test_ratios`` holds the latest value per
    measurement, ``test_ratios_filtered`` the averaged one (1 before any).
    Sigmas are 1σ from the covariances.  ``reasons`` names each failing check.
    """

    aligned: bool
    attitude_ok: bool
    velocity_ok: bool
    position_ok: bool
    gps_ok: bool
    home_set: bool
    converged: bool
    test_ratios: dict[str, float]
    test_ratios_filtered: dict[str, float]
    tilt_sigma_rad: float
    heading_sigma_rad: float
    gyro_bias_sigma_rad_s: float
    pos_sigma_ne_m: float
    pos_sigma_d_m: float
    vel_sigma_m_s: float
    gps_age_s: float | None
    rejected_inputs: dict[str, int]
    innovation_rejections: dict[str, int]
    reasons: list[str]
    at_rest: bool = False               # the IMU has been still for at_rest_min_s
    zero_velocity_fusions: int = 0      # zero-velocity updates made (at rest, no GPS)


_RATIO_KEYS = ("accel", "mag", "gps_tilt", "gps_pos_ne", "gps_pos_d", "gps_vel_ne", "gps_vel_d",
               "baro")


def _kf_scalar(P: list[list[float]], h: Sequence[float], y: float, r: float, gate: float,
               force: bool = False):
    """Scalar Kalman update of the small symmetric covariance P (in place).

    Returns (K, test_ratio, accepted).  When the test ratio y²/(gate² s) exceeds
    1 the update is skipped unless ``force``.
    """
    n = len(P)
    Ph = [sum(P[i][k] * h[k] for k in range(n) if h[k] != 0.0) for i in range(n)]
    s = r + sum(h[i] * Ph[i] for i in range(n) if h[i] != 0.0)
    if not s > 0.0:
        return None, math.inf, False
    ratio = y * y / (gate * gate * s)
    if ratio > 1.0 and not force:
        return None, ratio, False
    K = [v / s for v in Ph]
    for i in range(n):
        Ki = K[i]
        row = P[i]
        for j in range(i, n):
            row[j] -= Ki * Ph[j]
    for i in range(n):
        for j in range(i + 1, n):
            P[j][i] = P[i][j]
    return K, ratio, True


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
        # process noise densities of the navigation filter (per second), and 1/τ of g
        self._nav_q = (params.nav_accel_noise_m_s2_rthz ** 2,
                       params.nav_accel_bias_walk_ne_m_s3_rthz ** 2,
                       params.nav_accel_bias_walk_d_m_s3_rthz ** 2, params.baro_drift_m_rts ** 2,
                       2.0 * params.gps_alt_wander_m ** 2 * 2.0 / params.gps_alt_wander_tau_s,
                       1.0 / params.gps_alt_wander_tau_s)
        self._home: tuple[float, float, float, float] | None = None
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self, keep_home: bool = False) -> None:
        """Forget everything (alignment, biases, position); optionally keep the home."""
        if not keep_home:
            self._home = None
        self._t_imu: float | None = None
        self._aligned = False
        # alignment sums: n_f, Σf (3), n_m, Σm (3), t0, Σw (3), Σw² (3)
        self._al = [0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._heading_known = False
        # attitude: nominal state, error covariance [δθ_ned, δb_g, δb_a(x, y)]
        self._q = [1.0, 0.0, 0.0, 0.0]
        self._bg = [0.0, 0.0, 0.0]
        self._ba = [0.0, 0.0]             # accelerometer bias, body x and y, m/s²
        self._Pa = [[0.0] * 8 for _ in range(8)]
        self._w_b = (0.0, 0.0, 0.0)
        self._corr = [0.0, 0.0, 0.0]      # Σ attitude corrections injected (NED rotation vector)
        self._a_rot = (0.0, 0.0, 0.0)     # R f + g e3 of the latest frame
        # navigation: delayed (horizon) and now states per axis [p, v, b]; D axis adds o
        self._xd = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self._xn = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self._Ph = [[0.0] * 3 for _ in range(3)]     # shared by N and E
        self._Pv = [[0.0] * 5 for _ in range(5)]     # D axis: p, v, b, o (baro), g (GPS alt)
        self._h_init = False          # horizontal p, v taken from GPS
        self._d_gps_init = False      # vertical p, v taken from GPS
        self._baro_init = False
        self._buf: deque = deque()
        self._gps_pending: deque = deque(maxlen=16)
        # GPS bookkeeping
        self._t_gps_rx: float | None = None       # arrival of the latest good fix
        self._t_gps_fused: float | None = None    # arrival time of the latest fix whose
        self._t_gps_vel_fused: float | None = None  # horizontal position / velocity was fused
        self._gps_fix: tuple[int, int] | None = None
        self._win: list | None = None             # GPS tilt window
        self._a_kin_lp = [0.0, 0.0, 0.0]   # low-passed a_rot − b, manoeuvre indicator
        self._still_since: float | None = None    # IMU still on every frame since then
        self._t_zero_vel: float = -math.inf      # horizon time of the last zero-velocity fusion
        self._n_zero_vel = 0
        self._landed = False
        self._rej_since = {"accel": None, "mag": None, "gps_h": None, "gps_d": None}
        # health bookkeeping
        self._ratio = {k: 0.0 for k in _RATIO_KEYS}
        self._ratio_f = {k: 1.0 for k in _RATIO_KEYS}
        self._ratio_t: dict[str, float | None] = {k: None for k in _RATIO_KEYS}
        self._ratio_t0: dict[str, float] = {}      # time of the first ratio per key
        self._bad: dict[str, int] = {}
        self._gated: dict[str, int] = {}

    def reset_after_gap(self, gap_s: float) -> None:
        """The sensor frames stopped for ``gap_s`` seconds (the caller saw the time step).

        The IMU propagation across the gap is capped as for any late frame
        (``imu_dt_max_s``), so position and velocity are stale by up to ``gap_s`` of
        unobserved motion.  Rather than gate the next fixes against that state (and
        reset only after ``gps_reset_after_s`` of rejections), horizontal and vertical
        position and velocity are re-initialised from the next GPS fix, as at the first
        one; attitude and biases are kept (the gyro drift over a few seconds is small).
        """
        if gap_s > 0.0:
            self._rej_since["gps_h"] = -math.inf
            self._rej_since["gps_d"] = -math.inf
            self._gps_pending.clear()          # fixes measured before the gap

    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Set the NED origin (lat, lon in degrees, alt m MSL); shifts an estimate already made."""
        vals = (float(lat_deg), float(lon_deg), float(alt_m))
        if not all(math.isfinite(v) for v in vals) or abs(vals[0]) > 89.0 or abs(vals[1]) > 180.0:
            raise ValueError(f"home {vals} is not a valid (lat_deg, lon_deg, alt_m)")
        new = (vals[0], vals[1], vals[2], math.cos(vals[0] * _DEG))
        if self._home is not None and self._h_init:
            dn, de, dd = self._ned_of(new[0], new[1], new[2])     # new origin in the old frame
            for x in (self._xd, self._xn):
                x[0][0] -= dn
                x[1][0] -= de
                x[2][0] -= dd
                x[2][3] -= dd        # baro_alt = −p_d + o is invariant
        self._home = new

    def set_landed(self, landed: bool) -> None:
        """The land detector's word: on the ground (True) or not known to be (False).

        Only the zero-velocity update uses it: landed, a still IMU is enough; otherwise
        the estimated speed must also be below ``at_rest_speed_max_m_s``.
        """
        self._landed = bool(landed)

    # ------------------------------------------------------------------ inputs
    def _count(self, key: str) -> None:
        self._bad[key] = self._bad.get(key, 0) + 1

    def _gate_count(self, key: str) -> None:
        self._gated[key] = self._gated.get(key, 0) + 1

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
            self._count("imu_malformed")
            return
        if not isf(t + fx + fy + fz + wx + wy + wz):
            self._count("imu_nonfinite")
            return
        f2 = fx * fx + fy * fy + fz * fz
        if f2 > p.accel_max_m_s2 ** 2 or wx * wx + wy * wy + wz * wz > p.gyro_max_rad_s ** 2:
            self._count("imu_range")
            return
        t_prev = self._t_imu
        if t_prev is None:
            dt = 0.0
        else:
            dt = t - t_prev
            if dt <= 0.0:
                self._count("imu_time")
                return
            if dt > p.imu_dt_max_s:
                self._count("imu_gap")
                dt = p.imu_dt_max_s
        self._t_imu = t
        mag = None
        if mag_b is not None:
            try:
                mx, my, mz = float(mag_b[0]), float(mag_b[1]), float(mag_b[2])
                m2 = mx * mx + my * my + mz * mz
                if isf(m2) and 1e-8 < m2 < p.mag_max_gauss ** 2:
                    mag = (mx, my, mz)
                else:
                    self._count("mag_invalid")
            except (TypeError, ValueError, IndexError):
                self._count("mag_invalid")
        baro = None
        if baro_alt_m is not None:
            try:
                b = float(baro_alt_m)
                if isf(b) and p.baro_alt_min_m <= b <= p.baro_alt_max_m:
                    baro = b
                else:
                    self._count("baro_invalid")
            except (TypeError, ValueError):
                self._count("baro_invalid")

        if not self._aligned:
            self._align_step(t, fx, fy, fz, wx, wy, wz, mag)
            return
        fx -= self._ba[0]
        fy -= self._ba[1]
        f2 = fx * fx + fy * fy + fz * fz

        # ---- attitude prediction: q ← q ⊗ Exp((w − b) dt) -----------------------------
        bg = self._bg
        ox, oy, oz = wx - bg[0], wy - bg[1], wz - bg[2]
        self._w_b = (ox, oy, oz)
        q0, q1, q2, q3 = self._q
        if dt > 0.0:
            rx, ry, rz = ox * dt, oy * dt, oz * dt
            ang2 = rx * rx + ry * ry + rz * rz
            if ang2 < 1e-12:
                c, s = 1.0 - ang2 / 8.0, 0.5
            else:
                ang = math.sqrt(ang2)
                c, s = math.cos(0.5 * ang), math.sin(0.5 * ang) / ang
            dx, dy, dz = rx * s, ry * s, rz * s
            q0, q1, q2, q3 = (q0 * c - q1 * dx - q2 * dy - q3 * dz,
                              q0 * dx + q1 * c + q2 * dz - q3 * dy,
                              q0 * dy - q1 * dz + q2 * c + q3 * dx,
                              q0 * dz + q1 * dy - q2 * dx + q3 * c)
            n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
            q0, q1, q2, q3 = q0 * n, q1 * n, q2 * n, q3 * n
            self._q = [q0, q1, q2, q3]
            R = _dcm(q0, q1, q2, q3)
            self._propagate_attitude_cov(R, dt)
        else:
            R = _dcm(q0, q1, q2, q3)

        # ---- attitude measurements (accumulated error state, injected once) ---------------
        dxa = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        fused = False
        g = p.gravity_m_s2
        fn = math.sqrt(f2)
        dev = abs(fn - g)
        if dev < p.accel_norm_max_error_m_s2 and fn > 0.0:
            inv = 1.0 / fn
            zx = (R[0] * fx + R[1] * fy + R[2] * fz) * inv
            zy = (R[3] * fx + R[4] * fy + R[5] * fz) * inv
            # NED tilt error y = unit(R f) × (−e3) = (−z_y, z_x, 0); H on δθ = e_x, e_y
            a_man = self._manoeuvre_accel(R, t)
            excess = a_man - p.accel_manoeuvre_deadband_m_s2
            sig = p.accel_tilt_noise_m_s2 ** 2 + (p.accel_norm_deweight * dev) ** 2
            if excess > 0.0:
                sig += (p.accel_manoeuvre_deweight * excess) ** 2
            r = sig / (g * g)
            fused |= self._fuse_tilt_pair(dxa, -zy, zx, r, R, t)
        if mag is not None:
            fused |= self._fuse_mag(dxa, R, mag, t)
        if fused:
            R = self._inject_attitude(dxa)
        # at rest: the IMU still on every frame (checked now, used at the horizon)
        if dev < p.at_rest_accel_max_m_s2 and ox * ox + oy * oy + oz * oz < self._rest_w2:
            if self._still_since is None:
                self._still_since = t
        else:
            self._still_since = None

        # ---- navigation: rotate the specific force, predict now, buffer, run the horizon ---
        an = R[0] * fx + R[1] * fy + R[2] * fz
        ae = R[3] * fx + R[4] * fy + R[5] * fz
        ad = R[6] * fx + R[7] * fy + R[8] * fz + g
        self._a_rot = (an, ae, ad)
        if dt > 0.0:
            h2 = 0.5 * dt * dt
            alpha = dt / (p.accel_manoeuvre_filter_tau_s + dt)
            lp = self._a_kin_lp
            for i, x, a in ((0, self._xn[0], an), (1, self._xn[1], ae), (2, self._xn[2], ad)):
                acc = a - x[2]
                x[0] += x[1] * dt + acc * h2
                x[1] += acc * dt
                lp[i] += alpha * (acc - lp[i])
        corr = self._corr
        self._buf.append((t, dt, an, ae, ad, baro, corr[0], corr[1], corr[2]))
        t_release = t - p.gps_delay_s + 1e-9
        buf = self._buf
        while buf and buf[0][0] <= t_release:
            self._horizon_step(buf.popleft())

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
            self._count("gps_malformed")
            return
        if not math.isfinite(t + lat + lon + alt + vn + ve + vd) or abs(lat) > 89.0 \
                or abs(lon) > 180.0 or vn * vn + ve * ve + vd * vd > 1e4:
            self._count("gps_invalid")
            return
        self._gps_fix = (fix, sats)
        if fix < p.gps_min_fix_type or sats < p.gps_min_satellites:
            self._count("gps_poor_fix")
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
                self._count("gps_accuracy_invalid")     # ignore the hint, keep the fix
            elif v >= 655.0:
                pass                                    # UINT16_MAX cm: "unknown" in MAVLink
            elif name == "h":
                sh = max(sh, v)
            else:
                # epv covers white noise and the slow error; the latter is the state g
                sv = max(sv, math.sqrt(max(v * v - p.gps_alt_wander_m ** 2, 0.0)))
        if self._home is None:
            self._home = (lat, lon, alt, math.cos(lat * _DEG))
            _LOG.info("home set from GPS: %.7f %.7f %.2f m", lat, lon, alt)
        self._t_gps_rx = t
        self._gps_pending.append((t - p.gps_delay_s, t, lat, lon, alt, vn, ve, vd, sh, sv))

    # ------------------------------------------------------------------ outputs
    def reset_counts(self) -> tuple[int, int]:
        """(horizontal, vertical) position resets to the GPS after long rejection, so far.

        Added for the flight logic, which moves its setpoints with a reset (as PX4's
        xy/z_reset_counter); it reads the counters the gate already keeps."""
        return self._gated.get("gps_reset_h", 0), self._gated.get("gps_reset_d", 0)

    def state(self) -> EstimatorState:
        """The current estimate (see :class:`EstimatorState`)."""
        q0, q1, q2, q3 = self._q
        if q0 < 0.0:
            q0, q1, q2, q3 = -q0, -q1, -q2, -q3
        xn = self._xn
        a = self._a_rot
        home = None if self._home is None else self._home[:3]
        return EstimatorState(
            t_s=self._t_imu if self._t_imu is not None else 0.0,
            q_ned_b=(q0, q1, q2, q3), w_b=self._w_b,
            p_ned=(xn[0][0], xn[1][0], xn[2][0]), v_ned=(xn[0][1], xn[1][1], xn[2][1]),
            accel_ned=(a[0] - xn[0][2], a[1] - xn[1][2], a[2] - xn[2][2]),
            gyro_bias_b=(self._bg[0], self._bg[1], self._bg[2]), home=home)

    def health(self, t_s: float | None = None) -> EstimatorHealth:
        """Health flags, sigmas, test ratios, counters and failing checks.

        ``t_s`` (s) evaluates the GPS age at that time; default: the latest IMU frame.
        """
        p = self._prm
        t = self._t_imu if t_s is None else float(t_s)
        Pa = self._Pa
        aligned = self._aligned
        tilt_sig = math.sqrt(max(Pa[0][0] + Pa[1][1], 0.0)) if aligned else math.inf
        head_sig = math.sqrt(max(Pa[2][2], 0.0)) if aligned and self._heading_known else math.inf
        bias_sig = math.sqrt(max(Pa[3][3], Pa[4][4], Pa[5][5], 0.0)) if aligned else math.inf
        pos_ne = math.sqrt(max(self._Ph[0][0], 0.0)) if self._h_init else math.inf
        pos_d = math.sqrt(max(self._Pv[0][0], 0.0)) if aligned else math.inf
        vel_sig = math.sqrt(max(self._Ph[1][1], self._Pv[1][1], 0.0)) if aligned else math.inf
        gps_age = None if (self._t_gps_rx is None or t is None) else t - self._t_gps_rx
        fused_age = None if (self._t_gps_fused is None or t is None) else t - self._t_gps_fused
        vel_age = (None if (self._t_gps_vel_fused is None or t is None)
                   else t - self._t_gps_vel_fused)
        gps_ok = gps_age is not None and gps_age < p.gps_timeout_s
        home_set = self._home is not None
        rf = self._ratio_f
        reasons: list[str] = []

        if not aligned:
            reasons.append("EKF: attitude not aligned (need static IMU+mag)")
        else:
            if tilt_sig > p.attitude_ok_tilt_sigma_rad:
                reasons.append("EKF: tilt uncertain")
            if not self._heading_known:
                reasons.append("EKF: no magnetometer heading")
            elif head_sig > p.attitude_ok_heading_sigma_rad:
                reasons.append("EKF: heading uncertain")
        attitude_ok = aligned and not reasons
        if attitude_ok and rf["accel"] > 1.0:
            attitude_ok = False
            reasons.append("EKF: accel tilt innovations high")

        if not home_set:
            reasons.append(self._fix_reason() or "EKF: no home (waiting for GPS fix)")
        if self._t_gps_rx is None:
            if home_set:
                reasons.append(self._fix_reason() or "EKF: no GPS fix")
        elif not gps_ok:
            reasons.append(f"EKF: GPS lost ({gps_age:.1f} s)")
            fr = self._fix_reason()
            if fr:
                reasons.append(fr)
        fused_recent = fused_age is not None and fused_age < p.gps_timeout_s
        if gps_ok and not fused_recent:
            reasons.append("EKF: GPS not fused yet" if self._t_gps_fused is None
                           else "EKF: GPS rejected (innovation gate)")
        position_ok = (aligned and home_set and self._h_init and gps_ok and fused_recent
                       and max(pos_ne, pos_d) < p.position_ok_sigma_m)
        if aligned and self._h_init and max(pos_ne, pos_d) >= p.position_ok_sigma_m:
            reasons.append("EKF: position uncertain")
        dr_ok = vel_age is not None and vel_age < p.velocity_dead_reckoning_s
        velocity_ok = aligned and self._h_init and dr_ok and vel_sig < p.velocity_ok_sigma_m_s
        if aligned and self._h_init and vel_sig >= p.velocity_ok_sigma_m_s:
            reasons.append("EKF: velocity uncertain")

        conv_reasons: list[str] = []
        if aligned:
            if tilt_sig > p.converged_tilt_sigma_rad or head_sig > p.converged_heading_sigma_rad:
                conv_reasons.append("EKF: attitude not converged")
            if bias_sig > p.converged_gyro_bias_sigma_rad_s:
                conv_reasons.append("EKF: gyro bias not converged")
            if pos_ne > p.converged_pos_sigma_m or pos_d > p.converged_pos_sigma_m \
                    or vel_sig > p.converged_vel_sigma_m_s:
                conv_reasons.append("EKF: position not converged")
            for key, label in (("accel", "accel"), ("mag", "mag"), ("gps_pos_ne", "GPS pos"),
                               ("gps_pos_d", "GPS alt"), ("gps_vel_ne", "GPS vel"),
                               ("baro", "baro")):
                t0 = self._ratio_t0.get(key)
                if t0 is None or t is None or t - t0 < p.converged_min_history_s:
                    conv_reasons.append(f"EKF: {label} innovations not checked yet")
                elif rf[key] > p.converged_test_ratio:
                    conv_reasons.append(f"EKF: {label} innovations high ({rf[key]:.2f})")
        reasons.extend(conv_reasons)
        converged = attitude_ok and position_ok and velocity_ok and not conv_reasons
        return EstimatorHealth(
            aligned=aligned, attitude_ok=attitude_ok, velocity_ok=velocity_ok,
            position_ok=position_ok, gps_ok=gps_ok, home_set=home_set, converged=converged,
            test_ratios=dict(self._ratio), test_ratios_filtered=dict(rf),
            tilt_sigma_rad=tilt_sig, heading_sigma_rad=head_sig, gyro_bias_sigma_rad_s=bias_sig,
            pos_sigma_ne_m=pos_ne, pos_sigma_d_m=pos_d, vel_sigma_m_s=vel_sig,
            gps_age_s=gps_age, rejected_inputs=dict(self._bad),
            innovation_rejections=dict(self._gated), reasons=reasons,
            at_rest=(self._still_since is not None and t is not None
                     and t - self._still_since >= p.at_rest_min_s),
            zero_velocity_fusions=self._n_zero_vel)

    def _fix_reason(self) -> str | None:
        p = self._prm
        if self._gps_fix is None:
            return None
        fix, sats = self._gps_fix
        if fix < p.gps_min_fix_type:
            return f"EKF: GPS fix type {fix} < {p.gps_min_fix_type}"
        if sats < p.gps_min_satellites:
            return f"EKF: GPS {sats} satellites < {p.gps_min_satellites}"
        return None

    # ------------------------------------------------------------------ alignment
    def _align_step(self, t, fx, fy, fz, wx, wy, wz, mag) -> None:
        p = self._prm
        al = self._al
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        static = (abs(fn - p.gravity_m_s2) < p.align_accel_tolerance_m_s2
                  and wx * wx + wy * wy + wz * wz < p.align_gyro_max_rad_s ** 2)
        if not static:
            if al[0]:
                self._count("align_restart")
            self._al = [0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            return
        if al[8] is None:
            al[8] = t
        al[0] += 1
        al[1] += fx
        al[2] += fy
        al[3] += fz
        al[9] += wx
        al[10] += wy
        al[11] += wz
        al[12] += wx * wx
        al[13] += wy * wy
        al[14] += wz * wz
        if mag is not None:
            al[4] += 1
            al[5] += mag[0]
            al[6] += mag[1]
            al[7] += mag[2]
        elapsed = t - al[8]
        if elapsed >= p.align_time_s and al[4] > 0:
            self._align(t, with_mag=True)
        elif elapsed >= max(p.align_mag_timeout_s, p.align_time_s) and al[4] == 0:
            self._align(t, with_mag=False)

    def _align(self, t: float, with_mag: bool) -> None:
        p = self._prm
        al = self._al
        fx, fy, fz = al[1] / al[0], al[2] / al[0], al[3] / al[0]
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.sqrt(fy * fy + fz * fz))
        yaw = 0.0
        if with_mag:
            mb = (al[5] / al[4], al[6] / al[4], al[7] / al[4])
            R = _dcm(*_quat_from_euler321(roll, pitch, 0.0))
            ml_x = R[0] * mb[0] + R[1] * mb[1] + R[2] * mb[2]
            ml_y = R[3] * mb[0] + R[4] * mb[1] + R[5] * mb[2]
            yaw = p.mag_declination_rad - math.atan2(ml_y, ml_x)
        self._q = list(_quat_from_euler321(roll, pitch, yaw))
        self._heading_known = with_mag
        Pa = [[0.0] * 8 for _ in range(8)]
        Pa[0][0] = Pa[1][1] = p.init_tilt_sigma_rad ** 2
        Pa[2][2] = p.init_heading_sigma_rad ** 2 if with_mag else math.pi ** 2
        bg, sb = self._align_gyro_bias(t)
        for i in (3, 4, 5):
            Pa[i][i] = sb * sb
        Pa[6][6] = Pa[7][7] = p.init_accel_bias_sigma_m_s2 ** 2
        self._Pa = Pa
        self._bg = bg
        self._ba = [0.0, 0.0]
        # navigation: at rest (0.5 m/s 1σ) at the alignment point; the horizontal position
        # is unknown (1 km 1σ) until the first GPS fix resets it; the vertical one is the
        # origin of the height (0 by definition, 1 cm 1σ: the height is measured from where
        # the vehicle aligned, as PX4's local z from where EKF2 started) and the baro
        # offset waits for its sample
        self._xd = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self._xn = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        sb2 = p.nav_init_accel_bias_sigma_m_s2 ** 2
        self._Ph = [[1e6, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, sb2]]
        self._Pv = [[1e-4, 0.0, 0.0, 0.0, 0.0], [0.0, 0.25, 0.0, 0.0, 0.0],
                    [0.0, 0.0, sb2, 0.0, 0.0], [0.0, 0.0, 0.0, 1e6, 0.0],
                    [0.0, 0.0, 0.0, 0.0, 0.0]]
        self._aligned = True
        _LOG.info("aligned at t=%.3f s: roll %.2f° pitch %.2f° yaw %.2f°%s", t, roll / _DEG,
                  pitch / _DEG, yaw / _DEG, "" if with_mag else " (no magnetometer)")

    def _align_gyro_bias(self, t: float) -> tuple[list[float], float]:
        """Gyro bias and its 1σ from the static alignment window, or (0, prior) if it moved.

        At rest the gyro reads its bias plus white noise (the earth's rate, 7e-5 rad/s at
        most, is below the noise of a MEMS gyro and not modelled): the window mean
        estimates the bias with 1σ = N_g / √T.  It is used only if the window really was
        still: every axis's sample spread within ``align_gyro_still_factor`` × the noise
        per sample and the mean within 3σ of the bias prior; otherwise a slow rotation
        (a vehicle carried by hand) would be taken for bias, and the prior is kept.
        """
        p = self._prm
        al = self._al
        n = al[0]
        T = t - al[8]
        if n < 10 or T <= 0.0:
            return [0.0, 0.0, 0.0], p.init_gyro_bias_sigma_rad_s
        dt = T / max(n - 1, 1)
        noise = p.gyro_noise_rad_s_rthz / math.sqrt(dt)            # 1σ per sample
        mean = [al[9] / n, al[10] / n, al[11] / n]
        for i in range(3):
            var = max(al[12 + i] / n - mean[i] * mean[i], 0.0)
            if (var > (p.align_gyro_still_factor * noise) ** 2
                    or abs(mean[i]) > 3.0 * p.init_gyro_bias_sigma_rad_s):
                self._count("align_gyro_not_still")
                return [0.0, 0.0, 0.0], p.init_gyro_bias_sigma_rad_s
        sigma = p.gyro_noise_rad_s_rthz / math.sqrt(T)
        return mean, min(sigma, p.init_gyro_bias_sigma_rad_s)

    # ------------------------------------------------------------------ attitude filter
    def _propagate_attitude_cov(self, R, dt: float) -> None:
        """P ← Φ P Φᵀ + Q, Φ = [[I, −R dt, 0], [0, I, 0], [0, 0, I]] for [δθ_ned, δb_g, δb_a]."""
        p = self._prm
        P = self._Pa
        M = [v * dt for v in R]
        A0, A1, A2 = P[0], P[1], P[2]
        B = [[A0[3], A0[4], A0[5]], [A1[3], A1[4], A1[5]], [A2[3], A2[4], A2[5]]]
        C = [[P[3][3], P[3][4], P[3][5]], [P[4][3], P[4][4], P[4][5]],
             [P[5][3], P[5][4], P[5][5]]]
        # B' = B − M C
        Bn = [[B[i][j] - (M[3 * i] * C[0][j] + M[3 * i + 1] * C[1][j] + M[3 * i + 2] * C[2][j])
               for j in range(3)] for i in range(3)]
        # P_θa' = P_θa − M P_ba
        Ea = [[P[i][6] - (M[3 * i] * P[3][6] + M[3 * i + 1] * P[4][6] + M[3 * i + 2] * P[5][6]),
               P[i][7] - (M[3 * i] * P[3][7] + M[3 * i + 1] * P[4][7] + M[3 * i + 2] * P[5][7])]
              for i in range(3)]
        # A' = A − M Bᵀ − B' Mᵀ + Qθ
        qth = (p.gyro_noise_rad_s_rthz ** 2) * dt
        for i in range(3):
            Mi0, Mi1, Mi2 = M[3 * i], M[3 * i + 1], M[3 * i + 2]
            Bni = Bn[i]
            for j in range(i, 3):
                Bj = B[j]
                v = (P[i][j] - (Mi0 * Bj[0] + Mi1 * Bj[1] + Mi2 * Bj[2])
                     - (Bni[0] * M[3 * j] + Bni[1] * M[3 * j + 1] + Bni[2] * M[3 * j + 2]))
                if i == j:
                    v += qth
                P[i][j] = v
                P[j][i] = v
        P3, P4, P5, P6, P7 = P[3], P[4], P[5], P[6], P[7]
        for i in range(3):
            row = P[i]
            Bni = Bn[i]
            row[3], row[4], row[5] = Bni[0], Bni[1], Bni[2]
            P3[i], P4[i], P5[i] = Bni[0], Bni[1], Bni[2]
            row[6], row[7] = Ea[i][0], Ea[i][1]
            P6[i], P7[i] = Ea[i][0], Ea[i][1]
        qb = (p.gyro_bias_walk_rad_s2_rthz ** 2) * dt
        P3[3] += qb
        P4[4] += qb
        P5[5] += qb
        qa = (p.accel_bias_walk_m_s3_rthz ** 2) * dt
        P6[6] += qa
        P7[7] += qa

    def _att_scalar(self, dxa, h0, h1, h2, h6, h7, y, r, gate, force=False):
        """Scalar update of the attitude error state; H = [h0 h1 h2 0 0 0 h6 h7]."""
        P = self._Pa
        Ph = [row[0] * h0 + row[1] * h1 + row[2] * h2 + row[6] * h6 + row[7] * h7 for row in P]
        s = h0 * Ph[0] + h1 * Ph[1] + h2 * Ph[2] + h6 * Ph[6] + h7 * Ph[7] + r
        y = y - (h0 * dxa[0] + h1 * dxa[1] + h2 * dxa[2] + h6 * dxa[6] + h7 * dxa[7])
        ratio = y * y / (gate * gate * s)
        if ratio > 1.0 and not force:
            return ratio, False
        inv = 1.0 / s
        K = [v * inv for v in Ph]
        for i in range(8):
            Ki = K[i]
            dxa[i] += Ki * y
            row = P[i]
            for j in range(i, 8):
                row[j] -= Ki * Ph[j]
        for i in range(1, 8):
            row = P[i]
            for j in range(i):
                row[j] = P[j][i]
        return ratio, True

    def _fuse_tilt_pair(self, dxa, y1, y2, r, R, t) -> bool:
        """Gravity direction: NED tilt error components (x, y).

        y = δθ⊥ + (R δb_a / g) × (−e3): H = [e_x | 0 | −R[1, :2]/g] and [e_y | 0 | R[0, :2]/g].
        """
        p = self._prm
        since = self._rej_since["accel"]
        force = since is not None and t - since > p.accel_force_after_s
        gate = p.gate_accel_sigma
        ig = 1.0 / p.gravity_m_s2
        r1, ok1 = self._att_scalar(dxa, 1.0, 0.0, 0.0, -R[3] * ig, -R[4] * ig, y1, r, gate, force)
        r2, ok2 = self._att_scalar(dxa, 0.0, 1.0, 0.0, R[0] * ig, R[1] * ig, y2, r, gate, force)
        self._note_ratio("accel", max(r1, r2), t)
        if ok1 and ok2:
            self._rej_since["accel"] = None
            if force:
                self._gate_count("accel_forced")
        else:
            self._gate_count("accel")
            if since is None:
                self._rej_since["accel"] = t
        return ok1 or ok2

    def _fuse_mag(self, dxa, R, mag, t) -> bool:
        """Magnetic heading only: yaw of the field rotated to NED, H = e_z."""
        p = self._prm
        mx, my, mz = mag
        mn = R[0] * mx + R[1] * my + R[2] * mz
        me = R[3] * mx + R[4] * my + R[5] * mz
        md = R[6] * mx + R[7] * my + R[8] * mz
        bh2 = mn * mn + me * me
        if bh2 < p.mag_min_horizontal_gauss ** 2:
            self._gate_count("mag_weak")
            return False
        if not self._heading_known:
            # aligned without a magnetometer: take the heading from this sample
            self._heading_known = True
        y = p.mag_declination_rad - math.atan2(me, mn)
        y = (y + math.pi) % (2.0 * math.pi) - math.pi
        P = self._Pa
        # heading noise: field noise over the horizontal field, a floor, and the
        # tilt uncertainty leaking through the inclination (tan inc · tilt)
        r = (p.mag_noise_gauss ** 2 / bh2 + p.mag_heading_noise_floor_rad ** 2
             + (md * md / bh2) * 0.5 * (P[0][0] + P[1][1]))
        since = self._rej_since["mag"]
        force = since is not None and t - since > p.mag_force_after_s
        ratio, ok = self._att_scalar(dxa, 0.0, 0.0, 1.0, 0.0, 0.0, y, r, p.gate_mag_sigma, force)
        self._note_ratio("mag", ratio, t)
        if ok:
            self._rej_since["mag"] = None
            if force:
                self._gate_count("mag_forced")
        else:
            self._gate_count("mag")
            if since is None:
                self._rej_since["mag"] = t
        return ok

    def _inject_attitude(self, dxa):
        """q ← Exp(δθ_ned) ⊗ q, b ← b + δb; returns the new R_ned_b."""
        ex, ey, ez = dxa[0], dxa[1], dxa[2]
        ang2 = ex * ex + ey * ey + ez * ez
        if ang2 < 1e-12:
            c, s = 1.0 - ang2 / 8.0, 0.5
        else:
            ang = math.sqrt(ang2)
            c, s = math.cos(0.5 * ang), math.sin(0.5 * ang) / ang
        dx, dy, dz = ex * s, ey * s, ez * s
        q0, q1, q2, q3 = self._q
        q0, q1, q2, q3 = (c * q0 - dx * q1 - dy * q2 - dz * q3,
                          c * q1 + dx * q0 + dy * q3 - dz * q2,
                          c * q2 - dx * q3 + dy * q0 + dz * q1,
                          c * q3 + dx * q2 - dy * q1 + dz * q0)
        n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 * n, q1 * n, q2 * n, q3 * n
        self._q = [q0, q1, q2, q3]
        bg = self._bg
        bg[0] += dxa[3]
        bg[1] += dxa[4]
        bg[2] += dxa[5]
        ba = self._ba
        ba[0] += dxa[6]
        ba[1] += dxa[7]
        c_ = self._corr
        c_[0] += ex
        c_[1] += ey
        c_[2] += ez
        return _dcm(q0, q1, q2, q3)

    def _manoeuvre_accel(self, R, t) -> float:
        """Kinematic acceleration magnitude the gravity measurement must not see, m/s².

        The larger of the centripetal ‖w_b × v_b‖ (gyro and navigation velocity)
        and, while GPS aids the navigation filter, the low-passed kinematic
        acceleration a_rot − b.  The latter is immediate (no GPS lag) and,
        because b absorbs tilt error × g, is not fooled by a tilt error; without
        GPS b cannot do that, so it is not used (a tilt error would then look
        like a manoeuvre and switch off its own correction).
        """
        xn = self._xn
        vn, ve, vd = xn[0][1], xn[1][1], xn[2][1]
        # v_b = Rᵀ v_ned
        vbx = R[0] * vn + R[3] * ve + R[6] * vd
        vby = R[1] * vn + R[4] * ve + R[7] * vd
        vbz = R[2] * vn + R[5] * ve + R[8] * vd
        ox, oy, oz = self._w_b
        cx, cy, cz = oy * vbz - oz * vby, oz * vbx - ox * vbz, ox * vby - oy * vbx
        a2 = cx * cx + cy * cy + cz * cz
        tf = self._t_gps_vel_fused
        if tf is not None and t - tf < self._prm.velocity_dead_reckoning_s:
            ax, ay, az = self._a_kin_lp
            a2 = max(a2, ax * ax + ay * ay + az * az)
        return math.sqrt(a2)

    # ------------------------------------------------------------------ navigation filter
    def _horizon_step(self, e) -> None:
        """Advance the delayed filter over one buffered frame, then fuse what is due."""
        t_e, dt, an, ae, ad, baro = e[0], e[1], e[2], e[3], e[4], e[5]
        if dt > 0.0:
            h2 = 0.5 * dt * dt
            for x, a in zip(self._xd, (an, ae, ad)):
                acc = a - x[2]
                x[0] += x[1] * dt + acc * h2
                x[1] += acc * dt
            self._xd[2][4] *= 1.0 - dt * self._nav_q[5]        # g: Gauss-Markov
            self._propagate_nav_cov(dt)
            w = self._win
            if w is not None:
                w[4] += an * dt
                w[5] += ae * dt
                w[6] += (ad - self._prm.gravity_m_s2) * dt
                w[7] += e[6] * dt
                w[8] += e[7] * dt
                w[9] += e[8] * dt
                w[10] += dt
        if baro is not None:
            self._fuse_baro(baro, t_e)
        ss = self._still_since
        if ss is not None and t_e - self._t_zero_vel >= self._prm.zero_velocity_interval_s:
            self._zero_velocity(ss, t_e)
        pend = self._gps_pending
        while pend and pend[0][0] <= t_e + 0.5 * dt + 1e-9:
            gm = pend.popleft()
            if gm[0] < t_e - self._prm.gps_stale_s:
                # measured well before the horizon (queued before the alignment, or an
                # IMU outage): fusing it now would put an old position at the wrong time
                self._count("gps_stale")
                continue
            self._fuse_gps(gm, t_e)

    def _zero_velocity(self, still_since: float, t_e: float) -> None:
        """At rest without GPS velocity: fuse v_ned = 0 (as EKF2's zero-velocity update).

        Without aiding the velocity would integrate the tilt and bias errors (metres of
        drift a minute); standing still, the IMU says it is 0.  Only while no GPS velocity
        was fused for ``gps_timeout_s``: with GPS, the GPS knows better than a still IMU,
        which cannot tell rest from a drift at constant velocity.  The still interval must
        cover the horizon frame (it is ``gps_delay_s`` old) by ``at_rest_min_s``.
        """
        p = self._prm
        tv = self._t_gps_vel_fused
        if self._t_imu is None or (tv is not None and self._t_imu - tv < p.gps_timeout_s):
            return
        if t_e - still_since < p.at_rest_min_s:
            return
        if not self._landed:
            xn = self._xn
            v2 = xn[0][1] ** 2 + xn[1][1] ** 2 + xn[2][1] ** 2
            if v2 > p.at_rest_speed_max_m_s ** 2:
                return
        self._t_zero_vel = t_e
        r = p.zero_velocity_noise_m_s ** 2
        xd = self._xd
        # N and E share one covariance and one gain (the gain does not depend on y)
        K, _, _ = _kf_scalar(self._Ph, (0.0, 1.0, 0.0), 0.0, r, 1.0, force=True)
        for axis in (0, 1):
            y = -xd[axis][1]
            self._apply_nav(axis, [k * y for k in K], t_e)
        y = -xd[2][1]
        K, _, _ = _kf_scalar(self._Pv, (0.0, 1.0, 0.0, 0.0, 0.0), y, r, 1.0, force=True)
        self._apply_nav(2, [k * y for k in K], t_e)
        self._n_zero_vel += 1

    def _propagate_nav_cov(self, dt: float) -> None:
        """P ← Φ P Φᵀ + Q for [p, v, b] (and o, g on D) with p' = v, v' = a − b, o' = w_o,
        g' = −g/τ + w_g (the exponential to first order: dt/τ ≤ 1e-4).

        Written out per entry (P symmetric): with c = −dt²/2, Φ = [[1, dt, c], [0, 1, −dt],
        [0, 0, 1]] on [p, v, b], identity on o and φ = 1 − dt/τ on g.  The stationary
        variance of g is 2σ² in the home frame (the error relative to the first fix, see
        _fuse_gps).
        """
        qv, qbh, qbd, qo, qg, itau = self._nav_q
        qv *= dt
        c = -0.5 * dt * dt
        for P in (self._Ph, self._Pv):
            P0, P1, P2 = P[0], P[1], P[2]
            p00, p01, p02, p11, p12, p22 = P0[0], P0[1], P0[2], P1[1], P1[2], P2[2]
            # rows p, v of Φ P
            m00 = p00 + dt * p01 + c * p02
            m01 = p01 + dt * p11 + c * p12
            m02 = p02 + dt * p12 + c * p22
            m11 = p11 - dt * p12
            m12 = p12 - dt * p22
            P0[0] = m00 + dt * m01 + c * m02
            P0[1] = P1[0] = m01 - dt * m02
            P0[2] = P2[0] = m02
            P1[1] = m11 - dt * m12 + qv
            P1[2] = P2[1] = m12
            if len(P0) == 3:
                P2[2] = p22 + qbh * dt
                continue
            P2[2] = p22 + qbd * dt
            P3, P4 = P[3], P[4]
            p03, p13, p23, p04, p14, p24 = P0[3], P1[3], P2[3], P0[4], P1[4], P2[4]
            P0[3] = P3[0] = p03 + dt * p13 + c * p23
            P1[3] = P3[1] = p13 - dt * p23
            P3[3] += qo * dt
            phi = 1.0 - dt * itau
            P0[4] = P4[0] = phi * (p04 + dt * p14 + c * p24)
            P1[4] = P4[1] = phi * (p14 - dt * p24)
            P2[4] = P4[2] = phi * p24
            P3[4] = P4[3] = phi * P3[4]
            P4[4] = phi * phi * P4[4] + qg * dt

    def _apply_nav(self, axis: int, delta: Sequence[float], t_e: float) -> None:
        """Add δx to the delayed state of one axis and Φ(τ) δx to the current state."""
        xd = self._xd[axis]
        xn = self._xn[axis]
        for i, v in enumerate(delta):
            xd[i] += v
        tau = (self._t_imu - t_e) if self._t_imu is not None else 0.0
        dp, dv, db = delta[0], delta[1], delta[2]
        xn[0] += dp + tau * dv - 0.5 * tau * tau * db
        xn[1] += dv - tau * db
        xn[2] += db
        if len(delta) > 3:
            xn[3] += delta[3]       # the baro offset; g (delta[4]) lives at the horizon only

    def _fuse_baro(self, z: float, t_e: float) -> None:
        p = self._prm
        xd = self._xd[2]
        P = self._Pv
        if not self._baro_init:
            # o = z + p_d: augment with the right correlations to p_d
            xd[3] = z + xd[0]
            self._xn[2][3] = xd[3]
            r = p.baro_noise_m ** 2
            P[3][3] = P[0][0] + r
            for i in (0, 1, 2, 4):
                P[i][3] = P[3][i] = P[i][0]
            self._baro_init = True
            return
        y = z - (-xd[0] + xd[3])
        K, ratio, ok = _kf_scalar(P, (-1.0, 0.0, 0.0, 1.0, 0.0), y, p.baro_noise_m ** 2,
                                  p.gate_baro_sigma)
        self._note_ratio("baro", ratio, t_e)
        if ok:
            self._apply_nav(2, [k * y for k in K], t_e)
        else:
            self._gate_count("baro")

    def _ned_of(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        h = self._home
        k = _DEG * EARTH_RADIUS_M
        dlon = (lon - h[1] + 180.0) % 360.0 - 180.0          # across the antimeridian
        return (lat - h[0]) * k, dlon * k * h[3], -(alt - h[2])

    def _fuse_gps(self, gm, t_e: float) -> None:
        p = self._prm
        t_m, t_rx, lat, lon, alt, vn, ve, vd, sh, sv = gm
        if self._home is None:
            return
        zn, ze, zd = self._ned_of(lat, lon, alt)
        rp_h, rp_d = sh * sh, sv * sv
        rv_h, rv_d = p.gps_vel_noise_ne_m_s ** 2, p.gps_vel_noise_d_m_s ** 2
        xd = self._xd

        # ---- horizontal: reset at the first fix and after long rejection ----
        since = self._rej_since["gps_h"]
        if not self._h_init or (since is not None and t_e - since > p.gps_reset_after_s):
            if self._h_init:
                self._gate_count("gps_reset_h")
            for axis, z, v in ((0, zn, vn), (1, ze, ve)):
                self._apply_nav(axis, [z - xd[axis][0], v - xd[axis][1], 0.0], t_e)
            Pb = self._Ph[2][2]
            self._Ph = [[rp_h, 0.0, 0.0], [0.0, rv_h, 0.0], [0.0, 0.0, Pb]]
            self._h_init = True
            self._rej_since["gps_h"] = None
            self._win = None
            self._t_gps_fused = self._t_gps_vel_fused = t_rx
        else:
            P = self._Ph
            ok_all = True
            for key, idx, r, gate, zs in (("gps_pos_ne", 0, rp_h, p.gate_gps_pos_sigma, (zn, ze)),
                                          ("gps_vel_ne", 1, rv_h, p.gate_gps_vel_sigma, (vn, ve))):
                yn = zs[0] - xd[0][idx]
                ye = zs[1] - xd[1][idx]
                h = (1.0, 0.0, 0.0) if idx == 0 else (0.0, 1.0, 0.0)
                s = P[idx][idx] + r
                ratio = max(yn * yn, ye * ye) / (gate * gate * s)
                self._note_ratio(key, ratio, t_e)
                if ratio > 1.0:
                    self._gate_count(key)
                    ok_all = False
                    continue
                K, _, _ = _kf_scalar(P, h, yn, r, gate, force=True)
                self._apply_nav(0, [k * yn for k in K], t_e)
                self._apply_nav(1, [k * ye for k in K], t_e)
                if idx == 0:
                    self._t_gps_fused = t_rx
                else:
                    self._t_gps_vel_fused = t_rx
            if ok_all:
                self._rej_since["gps_h"] = None
            elif since is None:
                self._rej_since["gps_h"] = t_e

        # ---- vertical ----
        since = self._rej_since["gps_d"]
        xv = xd[2]
        if not self._d_gps_init and self._Pv[0][0] < rp_d:
            # The height reference is the alignment point, carried by the barometer (or
            # still by the alignment itself): the first fix only names its altitude (home).  In that frame the GPS altitude
            # error is g = (w − w₀) − n₀: it starts at the white noise n₀ of the home fix
            # and wanders (variance towards 2σ²) as the receiver's slow error w moves.
            self._apply_nav(2, [0.0, 0.0, 0.0, 0.0, -xv[4]], t_e)
            P = self._Pv
            for i in range(5):
                P[i][4] = P[4][i] = 0.0
            P[4][4] = rp_d
            self._d_gps_init = True
            self._rej_since["gps_d"] = since = None
        if not self._d_gps_init or (since is not None and t_e - since > p.gps_reset_after_s):
            if self._d_gps_init:
                self._gate_count("gps_reset_d")
            dp = zd - xv[0]
            # keep baro_alt = −p_d + o consistent through the jump; the slow GPS error g
            # restarts at 0 (the white error of this fix is in p_d)
            self._apply_nav(2, [dp, vd - xv[1], 0.0, dp if self._baro_init else 0.0,
                                -xv[4]], t_e)
            P = self._Pv
            Pb = P[2][2]
            Po = P[3][3]
            self._Pv = [[rp_d, 0.0, 0.0, 0.0, 0.0], [0.0, rv_d, 0.0, 0.0, 0.0],
                        [0.0, 0.0, Pb, 0.0, 0.0], [0.0, 0.0, 0.0, Po, 0.0],
                        [0.0, 0.0, 0.0, 0.0, 0.0]]
            if self._baro_init:
                r = p.baro_noise_m ** 2
                self._Pv[3][3] = rp_d + r
                self._Pv[0][3] = self._Pv[3][0] = rp_d
            self._d_gps_init = True
            self._rej_since["gps_d"] = None
        else:
            P = self._Pv
            ok_all = True
            for key, idx, r, gate, z in (("gps_pos_d", 0, rp_d, p.gate_gps_pos_sigma, zd),
                                         ("gps_vel_d", 1, rv_d, p.gate_gps_vel_sigma, vd)):
                # GPS altitude: p_d + g + white noise; velocity: v_d + white noise
                if idx == 0:
                    y = z - xv[0] - xv[4]
                    h = (1.0, 0.0, 0.0, 0.0, 1.0)
                else:
                    y = z - xv[1]
                    h = (0.0, 1.0, 0.0, 0.0, 0.0)
                K, ratio, ok = _kf_scalar(P, h, y, r, gate)
                self._note_ratio(key, ratio, t_e)
                if ok:
                    self._apply_nav(2, [k * y for k in K], t_e)
                else:
                    self._gate_count(key)
                    ok_all = False
            if ok_all:
                self._rej_since["gps_d"] = None
            elif since is None:
                self._rej_since["gps_d"] = t_e

        self._gps_tilt(t_m, vn, ve, vd)

    def _gps_tilt(self, t_m: float, vn: float, ve: float, vd: float) -> None:
        """Tilt from the GPS velocity change over a window vs the integral of R f."""
        p = self._prm
        w = self._win
        if w is not None and t_m - w[0] > p.gps_tilt_window_s + 0.35:
            w = None                                   # a fix was missed: restart
        if w is not None and w[10] >= p.gps_tilt_window_s - 0.02:
            T = w[10]
            g = p.gravity_m_s2
            fi = (w[4] / T, w[5] / T, w[6] / T)                        # mean R f (NED)
            an, ae, ad = (vn - w[1]) / T, (ve - w[2]) / T, (vd - w[3]) / T
            fg = (an, ae, ad - g)                                       # from GPS
            ni = math.sqrt(fi[0] ** 2 + fi[1] ** 2 + fi[2] ** 2)
            ng = math.sqrt(fg[0] ** 2 + fg[1] ** 2 + fg[2] ** 2)
            if ni > 0.5 * g and ng > 0.5 * g:
                zx, zy, zz = fi[0] / ni, fi[1] / ni, fi[2] / ni
                ux, uy, uz = fg[0] / ng, fg[1] / ng, fg[2] / ng
                # y = ẑ × û = δθ⊥ at the window; remove corrections injected since
                yx = zy * uz - zz * uy
                yy = zz * ux - zx * uz
                yz = zx * uy - zy * ux
                c = self._corr
                cx, cy, cz = c[0] - w[7] / T, c[1] - w[8] / T, c[2] - w[9] / T
                cu = cx * ux + cy * uy + cz * uz
                yx -= cx - cu * ux
                yy -= cy - cu * uy
                yz -= cz - cu * uz
                # orthonormal basis of the plane ⊥ û
                e1x, e1y, e1z = 1.0 - ux * ux, -ux * uy, -ux * uz
                n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
                e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
                e2x, e2y, e2z = uy * e1z - uz * e1y, uz * e1x - ux * e1z, ux * e1y - uy * e1x
                sig = math.sqrt(2.0) * p.gps_vel_noise_ne_m_s / (T * ng)
                r = sig * sig + p.gps_tilt_noise_floor_rad ** 2
                # accel-bias columns: e1·((R δb_a/‖f‖) × û) = (e2ᵀ R) δb_a/‖f‖ and
                # e2·(…) = −(e1ᵀ R) δb_a/‖f‖
                # (R of now stands for the window's mean attitude)
                R = _dcm(*self._q)
                k = 1.0 / ng
                a16 = (e2x * R[0] + e2y * R[3] + e2z * R[6]) * k
                a17 = (e2x * R[1] + e2y * R[4] + e2z * R[7]) * k
                a26 = -(e1x * R[0] + e1y * R[3] + e1z * R[6]) * k
                a27 = -(e1x * R[1] + e1y * R[4] + e1z * R[7]) * k
                dxa = [0.0] * 8
                gate = p.gate_gps_tilt_sigma
                r1, ok1 = self._att_scalar(dxa, e1x, e1y, e1z, a16, a17,
                                           e1x * yx + e1y * yy + e1z * yz, r, gate)
                r2, ok2 = self._att_scalar(dxa, e2x, e2y, e2z, a26, a27,
                                           e2x * yx + e2y * yy + e2z * yz, r, gate)
                self._note_ratio("gps_tilt", max(r1, r2), t_m)
                if ok1 or ok2:
                    self._inject_attitude(dxa)
                if not (ok1 and ok2):
                    self._gate_count("gps_tilt")
            w = None
        if w is None:
            self._win = [t_m, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    def _note_ratio(self, key: str, ratio: float, t: float) -> None:
        self._ratio[key] = ratio
        t0 = self._ratio_t[key]
        self._ratio_t[key] = t
        rf = self._ratio_f
        if t0 is None:
            self._ratio_t0[key] = t
            return
        # a running mean until the history is one time constant long, then the
        # low-pass: the filtered ratio is an average of what was seen, not a fixed wait
        # from its start value
        dt = max(t - t0, 0.0)
        span = t - self._ratio_t0[key]
        tau = self._prm.test_ratio_filter_tau_s
        a = min(1.0, dt / min(tau, span)) if span > 0.0 else 1.0
        rf[key] += a * (min(ratio, 10.0) - rf[key])


# ---------------------------------------------------------------------- quaternion helpers
def _quat_from_euler321(roll: float, pitch: float, yaw: float) -> tuple:
    """q_ned_b of the aerospace yaw-pitch-roll sequence (used only for the alignment)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


__all__ = ["Estimator", "EstimatorParams", "EstimatorState", "EstimatorHealth", "EARTH_RADIUS_M"]
