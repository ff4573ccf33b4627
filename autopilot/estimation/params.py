"""The estimator's parameters: every gain, noise figure, gate and threshold, with unit and range."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping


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

    # --- sensor gaps: no IMU frames for a while (see autopilot/estimator.py) --------------------
    imu_dt_max_s: float = _param(
        0.05, "s", 1e-3, 1.0,
        "a longer step between IMU frames is a gap (or one the caller announces): propagated "
        "at the mean of the rates and accelerations at its two ends, covariances inflated")
    gap_rate_sigma_rad_s: float = _param(
        0.2, "rad/s", 0.0, 10.0,
        "1σ per axis of the unobserved body rate's departure from that mean over a gap: the "
        "attitude 1σ grows by this × the gap (a 1 s lockstep gap in hover, motors held 0.5 s "
        "then cut: the pitch turned 0.22 rad more than the mean of the end rates said)")
    gap_attitude_sigma_max_rad: float = _param(
        0.5, "rad", 0.01, 3.2, "at most this is added to the attitude 1σ per axis by a gap")
    gap_accel_sigma_m_s2: float = _param(
        9.81, "m/s^2", 0.0, 100.0,
        "1σ per axis of the unobserved acceleration's departure from that mean over a gap (g: "
        "the motors may have stopped): velocity 1σ grows by this × the gap, position by "
        "this × gap²/2")

    # --- input sanity (checked at the wire) ----------------------------------------------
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

