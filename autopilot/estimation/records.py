"""What the estimator reports, and the named records its parts pass each other.

The records on the per-frame path are ``__slots__`` classes of plain floats: named
fields at the cost of a tuple (no numpy, no dataclass machinery on the hot path).
"""

from __future__ import annotations

from dataclasses import dataclass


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



class ImuFrame:
    """One accepted IMU frame, buffered ``gps_delay_s`` deep for the delayed horizon.

    ``a_*_m_s2``: the specific force rotated to NED plus gravity (a_rot_ned, m/s²);
    ``corr_*_rad``: the attitude corrections injected so far (Σ δθ_ned, rad), which the
    GPS tilt window integrates to take out what was corrected since its start;
    ``gap``: the frame ends a sensor gap (``dt_s`` is the whole gap, the accelerations
    the mean of its two ends).
    """

    __slots__ = ("t_s", "dt_s", "a_n_m_s2", "a_e_m_s2", "a_d_m_s2", "baro_alt_m",
                 "corr_n_rad", "corr_e_rad", "corr_d_rad", "gap")

    def __init__(self, t_s: float, dt_s: float, a_n_m_s2: float, a_e_m_s2: float,
                 a_d_m_s2: float, baro_alt_m: float | None, corr_n_rad: float,
                 corr_e_rad: float, corr_d_rad: float, gap: bool = False) -> None:
        self.t_s = t_s
        self.dt_s = dt_s
        self.a_n_m_s2 = a_n_m_s2
        self.a_e_m_s2 = a_e_m_s2
        self.a_d_m_s2 = a_d_m_s2
        self.baro_alt_m = baro_alt_m          # None: no barometer sample in this frame
        self.corr_n_rad = corr_n_rad
        self.corr_e_rad = corr_e_rad
        self.corr_d_rad = corr_d_rad
        self.gap = gap


class GpsFix:
    """One accepted GPS fix, queued until the delayed horizon reaches ``t_meas_s``.

    ``t_meas_s`` = arrival − ``gps_delay_s`` (when it was measured), ``t_rx_s`` its
    arrival; ``sigma_h_m``, ``sigma_v_m`` the 1σ position noise fused (the larger of the
    parameters and the receiver's eph/epv; vertical: its white part).
    """

    __slots__ = ("t_meas_s", "t_rx_s", "lat_deg", "lon_deg", "alt_m", "v_n_m_s", "v_e_m_s",
                 "v_d_m_s", "sigma_h_m", "sigma_v_m")

    def __init__(self, t_meas_s: float, t_rx_s: float, lat_deg: float, lon_deg: float,
                 alt_m: float, v_n_m_s: float, v_e_m_s: float, v_d_m_s: float,
                 sigma_h_m: float, sigma_v_m: float) -> None:
        self.t_meas_s = t_meas_s
        self.t_rx_s = t_rx_s
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_m = alt_m
        self.v_n_m_s = v_n_m_s
        self.v_e_m_s = v_e_m_s
        self.v_d_m_s = v_d_m_s
        self.sigma_h_m = sigma_h_m
        self.sigma_v_m = sigma_v_m


class TiltWindow:
    """The GPS velocity-change tilt window, from one fix to a later one (at the horizon).

    Opened at a fix (``t0_s``, its velocity ``v*_0_m_s``), then each horizon frame adds
    ``dt``: ``fdt_*`` = ∫ (R f) dt (NED, m/s; gravity taken out of D), ``corr_dt_*`` =
    ∫ Σδθ dt (rad·s) and ``length_s`` = ∫ dt.
    """

    __slots__ = ("t0_s", "v_n0_m_s", "v_e0_m_s", "v_d0_m_s", "fdt_n_m_s", "fdt_e_m_s",
                 "fdt_d_m_s", "corr_dt_n", "corr_dt_e", "corr_dt_d", "length_s")

    def __init__(self, t0_s: float, v_n0_m_s: float, v_e0_m_s: float, v_d0_m_s: float) -> None:
        self.t0_s = t0_s
        self.v_n0_m_s = v_n0_m_s
        self.v_e0_m_s = v_e0_m_s
        self.v_d0_m_s = v_d0_m_s
        self.fdt_n_m_s = 0.0
        self.fdt_e_m_s = 0.0
        self.fdt_d_m_s = 0.0
        self.corr_dt_n = 0.0
        self.corr_dt_e = 0.0
        self.corr_dt_d = 0.0
        self.length_s = 0.0
