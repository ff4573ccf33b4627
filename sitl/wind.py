"""The wind the plant sees, in NED m/s (docs/model.md §9, "Wind"; the paper's §4.5).

Three parts are added::

    steady  w_mean_ned = -W (cos chi_from, sin chi_from, 0) + (0, 0, w_down)
    Dryden  (u_g, v_g, w_g) in mean-wind axes ──R──▶ w_turb_ned
    SDG     sum over gusts of  profile(t) * (n, e, d)_peak

    w_ned = w_mean_ned + w_turb_ned + w_gust_ned

and the air velocity seen by the vehicle is ``v_ned - w_ned``.

Dryden turbulence, MIL-F-8785C low-altitude form (docs/model.md §9)
----------------------------------------------------------------
With h_ft = clamp(h / 0.3048, 10, 1000), h the height AGL in m:
sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h_ft)^0.4,
L_w = h_ft, L_u = L_v = h_ft / (0.177 + 0.000823 h_ft)^1.2 (ft, converted to m).
The forming filters, driven by white noise of two-sided PSD pi, are::

    H_u(s) = sigma_u sqrt(2 L_u/(pi V)) / (1 + T_u s)                    T = L/V
    H_v(s) = sigma_v sqrt(L_v/(pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2
    H_w(s) = H_v(s) with sigma_w, L_w

with the airspeed V = max(|v_ned - w_mean_ned|, 0.5 m/s) [N] (the steady wind
only: gusts and turbulence do not enter V).

*Discretisation.*  docs/model.md §9 represents the PSD-pi input by samples
N(0, pi/Dt) per physics step, i.e. by its step average.  Holding that sample
over the step (zero-order hold) gives an output variance sigma^2 (1 - O((Dt/T)^2)),
which depends on Dt.  This module instead integrates the same continuous white
noise over each step exactly: the filter state at the end of a step is the
state at its start propagated by the matrix exponential, plus the exact
integral of the PSD-pi noise through the filter over the step, which is a
Gaussian vector with the covariance Q_d = int_0^Dt e^{A s} B pi B^T e^{A^T s} ds
drawn from standard normals of the seeded generator.  The sampled output then
has exactly the continuous process's variance sigma^2 and autocorrelation at
every Dt (V and h are taken at the start of the step and held over it).  In normalised states (unit
output variance, sigma applied at the output) with lambda = V/L and e = lambda Dt:

    first order (H_u):   x' = a x + sqrt(1 - a^2) z,            a = exp(-e)
    second order (H_v, H_w), the Jordan chain ds1/dt = lambda (s2 - s1),
    ds2/dt = -lambda s2 + sqrt(2 lambda/pi) eta (eta the PSD-pi white noise):
        s' = a [[1, e], [0, 1]] s + G z,    G G^T = Q_d = [[f2/4, f1/2], [f1/2, f0]]
        y  = ((1 - sqrt 3)/sqrt 2) s_1 + sqrt(3/2) s_2
    with f0 = 1 - e^-u, f1 = 1 - e^-u (1 + u), f2 = 2 - e^-u (2 + 2u + u^2), u = 2e.

The stationary covariance of these states, P = [[1/2, 1/2], [1/2, 1]] (and 1
for the first order), does not depend on lambda, so V and h may change from one
step to the next without disturbing the variance.  A filter starts from a draw
of that stationary distribution when turbulence is switched on, so there is no
start-up transient (at hover T_u = L_u/0.5 m/s is minutes).

The outputs u_g, v_g, w_g are in mean-wind axes: u_g along the horizontal
steady wind (the direction it blows *toward*), v_g horizontal and 90 deg to its
right, w_g down.  With no horizontal steady wind the axes default to u_g along
north, v_g along east.

Statistical Discrete Gust (the paper's §4.5, after Padfield)
-------------------------------------------------------------
A "1 - cos" ramp to the peak over the rise time t_r, held, and optionally
released by the mirror ramp; see :class:`Gust`.  Any number of gusts add up.

Random numbers
--------------
Five standard normals per step (one for H_u, two each for H_v, H_w) are drawn
from the generator passed in, in blocks of 5 x 1024, only while turbulence is
on.  The same seed and the same sequence of calls give the same winds bit for
bit.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

log = logging.getLogger(__name__)

FT_M = 0.3048                    # metres per foot
MIN_AIRSPEED_M_S = 0.5           # [N] floor on V in the forming filters (docs/model.md §9)
H_MIN_FT = 10.0                  # 8785C low-altitude model: h clamped to [10, 1000] ft
H_MAX_FT = 1000.0

_BLOCK_STEPS = 1024              # steps of random normals drawn at a time
_NORMALS_PER_STEP = 5            # u: 1, v: 2, w: 2
_SERIES_BELOW = 0.2              # u = 2 lambda Dt below which f1, f2 use their series [N]

# Output row of the normalised second-order filter (unit output variance).
_C1 = (1.0 - math.sqrt(3.0)) / math.sqrt(2.0)
_C2 = math.sqrt(1.5)


# --- input checks -----------------------------------------------------------------------

def _real(owner: str, name: str, value, *, lo: float | None = None, lo_open: bool = False,
          allow_inf: bool = False) -> float:
    """``value`` as a float, or a ValueError naming ``owner.name``, the value and the range."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be a real number, got {value!r}") from None
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise ValueError(f"{owner}: {name} must be finite, got {value!r}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        op = ">" if lo_open else ">="
        raise ValueError(f"{owner}: {name} must be {op} {lo:g}, got {value!r}")
    return x


def _toward_unit(from_deg: float) -> tuple[float, float]:
    """Horizontal unit vector (north, east) *toward* which air coming from ``from_deg`` blows.

    Multiples of 90 deg give exact zeros and ones [N], so that a wind from the
    north is exactly (-W, 0, 0) rather than carrying a 1e-16 W east residue.
    """
    quarter = from_deg / 90.0
    if quarter == math.floor(quarter):
        c, s = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(quarter) % 4]
    else:
        r = math.radians(from_deg)
        c, s = math.cos(r), math.sin(r)
    return (-c if c else 0.0), (-s if s else 0.0)


# --- Dryden parameters and discretisation -------------------------------------------------

@dataclass(frozen=True)
class DrydenParameters:
    """MIL-F-8785C low-altitude turbulence intensities and scale lengths (docs/model.md §9)."""
    sigma_u_m_s: float
    sigma_v_m_s: float
    sigma_w_m_s: float
    L_u_m: float
    L_v_m: float
    L_w_m: float


def _dryden(height_agl_m: float, w20_m_s: float) -> tuple[float, float, float, float]:
    """Unchecked core of :func:`dryden_parameters`: (sigma_uv, sigma_w, L_uv, L_w), SI."""
    h_ft = height_agl_m / FT_M
    h_ft = H_MIN_FT if h_ft < H_MIN_FT else H_MAX_FT if h_ft > H_MAX_FT else h_ft
    d = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_m_s
    return sigma_w / d ** 0.4, sigma_w, h_ft / d ** 1.2 * FT_M, h_ft * FT_M


def dryden_parameters(height_agl_m: float, w20_m_s: float) -> DrydenParameters:
    """Turbulence intensities and scale lengths at a height (docs/model.md §9).

    Parameters
    ----------
    height_agl_m : float
        Height above ground level, m.  Clamped to [10, 1000] ft; below 10 ft
        (including below ground) the 10 ft values hold, above 1000 ft the
        1000 ft values (sigma_u = sigma_v = sigma_w, L = 1000 ft).
    w20_m_s : float
        Mean wind speed 20 ft AGL, m/s (>= 0).

    Returns
    -------
    DrydenParameters
        sigma in m/s, L in m.
    """
    h = _real("dryden_parameters", "height_agl_m", height_agl_m)
    w20 = _real("dryden_parameters", "w20_m_s", w20_m_s, lo=0.0)
    s_uv, s_w, l_uv, l_w = _dryden(h, w20)
    return DrydenParameters(s_uv, s_uv, s_w, l_uv, l_uv, l_w)


class DrydenStepGains(NamedTuple):
    """Exact one-step recurrence of the normalised Dryden filters (module docstring).

    With e = lambda Dt and standard normals z, z1, z2:

    * first order (H_u): x' = a x + g22 z;
    * second order (H_v, H_w): s1' = a (s1 + e s2) + g11 z1 + g21 z2,
      s2' = a s2 + g22 z2, so that the noise covariance is
      [[g11^2 + g21^2, g21 g22], [g21 g22, g22^2]] = Q_d.
    """
    a: float
    g11: float
    g21: float
    g22: float


def _gains(e: float) -> tuple[float, float, float, float, float]:
    """(a, e, g11, g21, g22) for e = lambda Dt > 0; plain floats, no checks (hot path)."""
    a = math.exp(-e)
    u = 2.0 * e
    f0 = -math.expm1(-u)                                    # 1 - e^-u
    if u < _SERIES_BELOW:
        # The closed forms of f1 ~ u^2/2 and f2 ~ u^3/3 cancel for small u (relative
        # error ~ eps/u^2); the series of the lower incomplete gamma functions,
        # f_n = sum_m (-1)^m u^(n+1+m) / (m! (n+1+m)), truncated after twelve terms,
        # are exact to rounding here.  Both forms agree to ~2e-14 at the switch.
        f1 = u * u * (1 / 2 - u * (1 / 3 - u * (1 / 8 - u * (1 / 30 - u * (1 / 144 - u * (
            1 / 840 - u * (1 / 5760 - u * (1 / 45360 - u * (1 / 403200 - u * (
                1 / 3991680 - u * (1 / 43545600 - u / 518918400)))))))))))
        f2 = u * u * u * (1 / 3 - u * (1 / 4 - u * (1 / 10 - u * (1 / 36 - u * (1 / 168 - u * (
            1 / 960 - u * (1 / 6480 - u * (1 / 50400 - u * (1 / 443520 - u * (
                1 / 4354560 - u * (1 / 47174400 - u / 558835200)))))))))))
    else:
        a2 = a * a                                          # e^-u
        f1 = f0 - u * a2
        f2 = 2.0 * f1 - u * u * a2
    g22 = math.sqrt(f0)                                     # = sqrt(1 - a^2)
    g21 = 0.5 * f1 / g22
    g11_sq = 0.25 * f2 - g21 * g21                          # Schur complement, >= 0
    return a, e, (math.sqrt(g11_sq) if g11_sq > 0.0 else 0.0), g21, g22


def dryden_step_gains(lambda_dt: float) -> DrydenStepGains:
    """Exact discrete gains of the normalised Dryden filters for one step.

    Parameters
    ----------
    lambda_dt : float
        V Dt / L, the step in units of the filter's time constant (> 0).

    Returns
    -------
    DrydenStepGains
        Transition factor and the Cholesky factor of the exact process-noise
        covariance; with them the stationary covariance (1 for H_u,
        [[1/2, 1/2], [1/2, 1]] for H_v, H_w) is preserved for every step size.
    """
    e = _real("dryden_step_gains", "lambda_dt", lambda_dt, lo=0.0, lo_open=True)
    a, _, g11, g21, g22 = _gains(e)
    return DrydenStepGains(a, g11, g21, g22)


# --- Statistical Discrete Gust ------------------------------------------------------------

def _sdg_profile(tau_s: float, rise_s: float, hold_s: float, release: bool) -> float:
    """Fraction of the peak, tau_s after the gust's start (the paper's §4.5)."""
    if tau_s <= 0.0:
        return 0.0
    if tau_s < rise_s:
        return 0.5 - 0.5 * math.cos(math.pi * tau_s / rise_s)    # 1 - cos ramp
    if not release:
        return 1.0
    tau_s -= rise_s + hold_s
    if tau_s <= 0.0:
        return 1.0                                                # held
    if tau_s < rise_s:
        return 0.5 + 0.5 * math.cos(math.pi * tau_s / rise_s)    # mirror ramp
    return 0.0


@dataclass(frozen=True)
class Gust:
    """One Statistical Discrete Gust (the paper's §4.5, after Padfield; docs/model.md §9).

    The gust velocity, in NED m/s, is ``profile(t) * peak_ned`` with
    ``peak_ned = -amplitude_m_s (cos from_deg, sin from_deg, 0) + (0, 0, down_m_s)``
    and, with tau = t - start_s and t_r = rise_s::

        profile = (1 - cos(pi tau / t_r)) / 2            0 <= tau <= t_r
                = 1                                      t_r < tau <= t_r + hold_s
                = (1 + cos(pi (tau - t_r - hold_s)/t_r))/2  the release, if ``release``
                = 0                                      before and after

    Without release the gust stays at its peak once it is reached.

    Parameters
    ----------
    amplitude_m_s : float
        Horizontal peak speed, m/s (>= 0).
    from_deg : float
        Horizontal direction the gust blows *from*, deg from north toward
        east, like the steady wind.
    rise_s : float
        Rise time t_r, s (> 0); the release takes the same time.
    hold_s : float
        Time at the peak before the release, s (>= 0; ``inf`` never releases).
    start_s : float
        Simulated time at which the ramp starts, s.
    release : bool
        Ramp back to zero after the hold.
    down_m_s : float
        Vertical peak component, m/s, positive down.
    """
    amplitude_m_s: float
    from_deg: float
    rise_s: float
    hold_s: float
    start_s: float
    release: bool = True
    down_m_s: float = 0.0

    def __post_init__(self) -> None:
        checks = (("amplitude_m_s", dict(lo=0.0)), ("from_deg", {}),
                  ("rise_s", dict(lo=0.0, lo_open=True)),
                  ("hold_s", dict(lo=0.0, allow_inf=True)), ("start_s", {}), ("down_m_s", {}))
        for name, kw in checks:
            object.__setattr__(self, name, _real("Gust", name, getattr(self, name), **kw))
        if not isinstance(self.release, (bool, np.bool_)):
            raise ValueError(f"Gust: release must be a bool, got {self.release!r}")
        object.__setattr__(self, "release", bool(self.release))

    @classmethod
    def from_ned(cls, n_m_s: float, e_m_s: float, d_m_s: float, rise_s: float, hold_s: float,
                 start_s: float, release: bool = True) -> "Gust":
        """The gust whose peak velocity is (n, e, d) in NED m/s.

        E.g. the paper's hover test, 3.5 m/s along +X (north) and 3 m/s along
        +Y (east) with a 5 s rise, is ``Gust.from_ned(3.5, 3.0, 0.0, 5.0, hold, t0)``
        (amplitude 4.61 m/s from 220.6 deg).
        """
        n = _real("Gust.from_ned", "n_m_s", n_m_s)
        e = _real("Gust.from_ned", "e_m_s", e_m_s)
        amplitude = math.hypot(n, e)
        from_deg = math.degrees(math.atan2(-e, -n)) % 360.0 if amplitude > 0.0 else 0.0
        return cls(amplitude, from_deg, rise_s, hold_s, start_s, release, d_m_s)

    @property
    def peak_ned(self) -> tuple[float, float, float]:
        """Gust velocity at the peak, NED m/s."""
        un, ue = _toward_unit(self.from_deg)
        return self.amplitude_m_s * un, self.amplitude_m_s * ue, self.down_m_s

    @property
    def end_s(self) -> float:
        """Time after which the gust is zero again (``inf`` without release)."""
        if not self.release:
            return math.inf
        return self.start_s + 2.0 * self.rise_s + self.hold_s

    def profile(self, t_s: float) -> float:
        """Fraction of the peak at simulated time ``t_s``, in [0, 1]."""
        return _sdg_profile(t_s - self.start_s, self.rise_s, self.hold_s, self.release)

    def ned(self, t_s: float) -> tuple[float, float, float]:
        """Gust velocity at simulated time ``t_s``, NED m/s."""
        f = self.profile(t_s)
        n, e, d = self.peak_ned
        return f * n, f * e, f * d


# --- the wind model -----------------------------------------------------------------------

class WindModel:
    """Steady wind + Dryden turbulence + discrete gusts, stepped once per physics step.

    Parameters
    ----------
    rng : numpy.random.Generator
        The wind's own random stream, seeded from the run.
    dt : float
        Step of :meth:`update`, s (> 0).

    Notes
    -----
    The hot path (:meth:`update`) works on Python floats only; it allocates no
    numpy arrays except one block of 5 x 1024 normals every 1024 turbulent
    steps.  The height and airspeed are trusted plant values and are not
    checked there; the configuration setters validate their arguments.
    """

    def __init__(self, rng: np.random.Generator, dt: float):
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"WindModel: rng must be a numpy.random.Generator, got {type(rng)!r}")
        self._rng = rng
        self._dt = _real("WindModel", "dt", dt, lo=0.0, lo_open=True)
        # Steady wind and the mean-wind axes (u_g along (an, ae), v_g along (-ae, an)).
        self._speed_m_s = 0.0
        self._from_deg = 0.0
        self._mean = (0.0, 0.0, 0.0)
        self._an, self._ae = 1.0, 0.0
        # Turbulence.
        self._w20_m_s = 0.0
        self._turb_on = False
        self._z: list[float] = []
        self._k = 0
        self._xu = self._v1 = self._v2 = self._w1 = self._w2 = 0.0   # normalised states
        self._h_key = math.nan          # height the cached sigma/L are for (nan: none)
        self._v_key = math.nan          # airspeed the cached gains are for
        self._s_uv = self._s_w = self._l_uv = self._l_w = 0.0
        self._g_uv = self._g_w = (1.0, 0.0, 0.0, 0.0, 0.0)
        self._turb = (0.0, 0.0, 0.0)
        self._airspeed_m_s = math.nan
        # Gusts, and per gust the tuple the hot path reads (times, flags, peak NED).
        self._gusts: list[Gust] = []
        self._gust_rows: list[tuple] = []     # (start, rise, hold, release, end, n, e, d)
        self._gust = (0.0, 0.0, 0.0)

    # --- configuration ----------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Step of :meth:`update`, s."""
        return self._dt

    def set_steady(self, speed_m_s: float, from_deg: float, down_m_s: float = 0.0) -> None:
        """Steady wind of ``speed_m_s`` from ``from_deg`` (deg from north toward east).

        w_mean_ned = -W (cos chi_from, sin chi_from, 0) + (0, 0, w_down) (docs/model.md §9).
        Its horizontal direction also sets the turbulence's mean-wind axes; a
        change of direction while turbulence is on rotates the current
        turbulence vector with the axes.
        """
        w = _real("WindModel.set_steady", "speed_m_s", speed_m_s, lo=0.0)
        chi = _real("WindModel.set_steady", "from_deg", from_deg)
        down = _real("WindModel.set_steady", "down_m_s", down_m_s)
        un, ue = _toward_unit(chi)
        self._speed_m_s, self._from_deg = w, chi
        self._mean = (w * un, w * ue, down)
        self._an, self._ae = (un, ue) if w > 0.0 else (1.0, 0.0)   # default axes: north
        self._v_key = math.nan
        log.info("steady wind %.3g m/s from %.4g deg, %.3g m/s down", w, chi, down)

    def set_turbulence(self, w20_m_s: float) -> None:
        """Dryden turbulence for a wind speed ``w20_m_s`` 20 ft AGL, m/s; 0 disables it.

        W20 sets the intensities only; it is independent of :meth:`set_steady`
        (pass the same figure for a consistent atmosphere).  Switching on draws
        the filter states from their stationary distribution; changing W20
        while on keeps the (normalised) states, so the turbulence rescales in
        proportion and keeps its time history.
        """
        w20 = _real("WindModel.set_turbulence", "w20_m_s", w20_m_s, lo=0.0)
        was_on = self._turb_on
        self._w20_m_s = w20
        self._turb_on = w20 > 0.0
        self._h_key = math.nan
        if self._turb_on and not was_on:
            z1, z2, z3, z4, z5 = self._normals()
            self._xu = z1
            self._v1, self._v2 = 0.5 * (z2 + z3), z3     # ~ N(0, [[1/2, 1/2], [1/2, 1]])
            self._w1, self._w2 = 0.5 * (z4 + z5), z5
        if not self._turb_on:
            self._turb = (0.0, 0.0, 0.0)
        log.info("Dryden turbulence %s (W20 = %.3g m/s)", "on" if self._turb_on else "off", w20)

    def add_gust(self, gust: Gust) -> None:
        """Add a discrete gust; it superposes on the others."""
        if not isinstance(gust, Gust):
            raise ValueError(f"WindModel.add_gust: gust must be a Gust, got {gust!r}")
        self._gusts.append(gust)
        n, e, d = gust.peak_ned
        self._gust_rows.append((gust.start_s, gust.rise_s, gust.hold_s, gust.release,
                             gust.end_s, n, e, d))
        log.info("gust %s", gust)

    def clear_gusts(self) -> None:
        """Remove every gust (the gust velocity is zero from the next update on)."""
        self._gusts.clear()
        self._gust_rows.clear()
        self._gust = (0.0, 0.0, 0.0)

    @property
    def gusts(self) -> tuple[Gust, ...]:
        """Every gust added since the last :meth:`clear_gusts`, finished ones included."""
        return tuple(self._gusts)

    @property
    def steady_speed_m_s(self) -> float:
        return self._speed_m_s

    @property
    def steady_from_deg(self) -> float:
        return self._from_deg

    @property
    def w20_m_s(self) -> float:
        return self._w20_m_s

    def dryden_parameters(self, height_agl_m: float) -> DrydenParameters:
        """The intensities and lengths this model uses at ``height_agl_m``."""
        return dryden_parameters(height_agl_m, self._w20_m_s)

    # --- last values, for logging ---------------------------------------------------------
    @property
    def mean_ned(self) -> tuple[float, float, float]:
        """Steady wind, NED m/s."""
        return self._mean

    @property
    def turbulence_ned(self) -> tuple[float, float, float]:
        """Dryden part of the last :meth:`update`, NED m/s."""
        return self._turb

    @property
    def gust_ned(self) -> tuple[float, float, float]:
        """Gust part of the last :meth:`update`, NED m/s."""
        return self._gust

    @property
    def airspeed_m_s(self) -> float:
        """V used by the forming filters at the last turbulent update, m/s (nan before)."""
        return self._airspeed_m_s

    # --- the step -------------------------------------------------------------------------
    def _normals(self) -> tuple[float, float, float, float, float]:
        k = self._k
        z = self._z
        if k >= len(z):
            z = self._z = self._rng.standard_normal(_NORMALS_PER_STEP * _BLOCK_STEPS).tolist()
            k = 0
        self._k = k + 5
        return z[k], z[k + 1], z[k + 2], z[k + 3], z[k + 4]

    def update(self, t: float, height_agl_m: float, v_ned: Sequence[float]
               ) -> tuple[float, float, float]:
        """Advance the turbulence by one ``dt`` and return the wind at ``t``, NED m/s.

        Parameters
        ----------
        t : float
            Simulated time, s (gusts are evaluated at ``t``).
        height_agl_m : float
            Height above ground, m (Dryden intensities and lengths).
        v_ned : sequence of 3 floats
            Vehicle velocity, NED m/s (airspeed V of the forming filters).

        Returns
        -------
        tuple of 3 floats
            w_ned = mean_ned + turbulence_ned + gust_ned.
        """
        wn, we, wd = self._mean
        if self._turb_on:
            if height_agl_m != self._h_key:
                self._s_uv, self._s_w, self._l_uv, self._l_w = _dryden(float(height_agl_m),
                                                                      self._w20_m_s)
                self._h_key = height_agl_m
                self._v_key = math.nan
            # Python floats from here on: numpy scalars would make every operation
            # below several times slower (the plant passes a slice of its state).
            vn, ve, vd = v_ned.tolist() if type(v_ned) is np.ndarray else v_ned
            dn = vn - wn
            de = ve - we
            dd = vd - wd
            v_air_m_s = math.sqrt(dn * dn + de * de + dd * dd)
            if v_air_m_s < MIN_AIRSPEED_M_S:            # [N] hover: L/V -> inf
                v_air_m_s = MIN_AIRSPEED_M_S
            if v_air_m_s != self._v_key:
                vdt = v_air_m_s * self._dt
                self._g_uv = _gains(vdt / self._l_uv)
                self._g_w = _gains(vdt / self._l_w)
                self._v_key = v_air_m_s
                self._airspeed_m_s = v_air_m_s
            # Draw five normals (inline _normals: this is the hot path).
            k = self._k
            z = self._z
            if k >= len(z):
                z = self._z = self._rng.standard_normal(
                    _NORMALS_PER_STEP * _BLOCK_STEPS).tolist()
                k = 0
            self._k = k + 5
            a, e, g11, g21, g22 = self._g_uv
            xu = a * self._xu + g22 * z[k]                              # H_u, first order
            z2 = z[k + 2]
            v1 = a * (self._v1 + e * self._v2) + g11 * z[k + 1] + g21 * z2   # H_v
            v2 = a * self._v2 + g22 * z2
            aw, ew, h11, h21, h22 = self._g_w
            z4 = z[k + 4]
            w1 = aw * (self._w1 + ew * self._w2) + h11 * z[k + 3] + h21 * z4  # H_w
            w2 = aw * self._w2 + h22 * z4
            self._xu, self._v1, self._v2, self._w1, self._w2 = xu, v1, v2, w1, w2
            ug = self._s_uv * xu                        # mean-wind axes
            vg = self._s_uv * (_C1 * v1 + _C2 * v2)
            wg = self._s_w * (_C1 * w1 + _C2 * w2)
            an, ae = self._an, self._ae
            tn = an * ug - ae * vg                      # to NED
            te = ae * ug + an * vg
            self._turb = (tn, te, wg)
            wn += tn
            we += te
            wd += wg
        if self._gust_rows:
            gn = ge = gd = 0.0
            for t0, rise, hold, release, end, pn, pe, pd in self._gust_rows:
                if t <= t0 or t >= end:                 # not started, or released
                    continue
                f = _sdg_profile(t - t0, rise, hold, release)
                gn += f * pn
                ge += f * pe
                gd += f * pd
            self._gust = (gn, ge, gd)
            return wn + gn, we + ge, wd + gd
        self._gust = (0.0, 0.0, 0.0)
        return wn, we, wd
