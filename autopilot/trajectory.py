"""Trajectories of the automatic mode: paths of straight segments, arcs and helices, and
jerk-limited speed profiles along them (paper §3.2, §4.3).

The upper level decomposes a mission into a reference that moves along a
path with a speed profile; the LQR tracks it about a working point (speed
along h, climb rate) that follows the profile::

    waypoints ──▶ polyline_path (lines, arc blends at pass-through corners) ─┐
                                                                             ├─▶ Trajectory
    cruise, climb/descent limits, lateral accel ──▶ zones ──▶ plan_profile ──┘      │
                                                                                    ▼
                      sample(t) = RefPoint(p_ned, v_ned, a_ned, heading, speed_h, climb)

The profile is the arc length s(t) along the path: pieces of constant jerk
(±J), built from velocity changes v0 → v1 that each start and end with zero
acceleration (an S-curve), so the speed, the acceleration and hence the
working point and the reference frame's tilt feed-forward are continuous.
A profile is planned once, before the reference starts to move, with a
forward and a backward pass over the zones (each zone a stretch of path with
one speed limit) so every junction speed can be reached and left within its
zone, and it ends at rest exactly at the end of the path: the "stop".

Everything here is pure geometry and kinematics (no clock, no state): the
flight logic passes the time in.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

G_M_S2 = 9.81


# --- the one-dimensional jerk-limited profile ------------------------------------------------
@dataclass(frozen=True)
class MotionLimits:
    """Limits of the reference along the path."""
    accel_m_s2: float = 1.5       # |s̈| (MPC_ACC_HOR)
    jerk_m_s3: float = 3.0        # |s⃛| (MPC_JERK_AUTO)

    def __post_init__(self):
        for name in ("accel_m_s2", "jerk_m_s3"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"MotionLimits.{name} must be positive and finite, got {v!r}")


def change_time(v0: float, v1: float, lim: MotionLimits) -> float:
    """Duration (s) of the S-curve speed change v0 → v1 (zero acceleration at both ends)."""
    dv = abs(v1 - v0)
    A, J = lim.accel_m_s2, lim.jerk_m_s3
    if dv <= 0.0:
        return 0.0
    if dv >= A * A / J:
        return dv / A + A / J
    return 2.0 * math.sqrt(dv / J)


def change_distance(v0: float, v1: float, lim: MotionLimits) -> float:
    """Distance (m) covered by the S-curve v0 → v1: the speed is point-symmetric about
    the midpoint of the change, so its mean is (v0 + v1)/2."""
    return 0.5 * (v0 + v1) * change_time(v0, v1, lim)


def change_pieces(v0: float, v1: float, lim: MotionLimits) -> list[tuple[float, float]]:
    """(duration s, jerk m/s³) pieces of the S-curve v0 → v1."""
    dv = abs(v1 - v0)
    if dv <= 0.0:
        return []
    A, J = lim.accel_m_s2, lim.jerk_m_s3
    sgn = 1.0 if v1 > v0 else -1.0
    if dv >= A * A / J:
        t1 = A / J
        return [(t1, sgn * J), (dv / A - t1, 0.0), (t1, -sgn * J)]
    tp = math.sqrt(dv / J)
    return [(tp, sgn * J), (tp, -sgn * J)]


def reachable_speed(v: float, length_m: float, lim: MotionLimits, v_cap: float) -> float:
    """Largest speed, at most ``v_cap``, reachable from v within ``length_m`` (by symmetry
    also the largest speed from which v can be reached within it)."""
    if v_cap <= v or change_distance(v, v_cap, lim) <= length_m:
        return v_cap
    lo, hi = v, v_cap
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if change_distance(v, mid, lim) <= length_m:
            lo = mid
        else:
            hi = mid
    return lo


@dataclass(frozen=True)
class Zone:
    """A stretch of path with one speed limit (m, m/s)."""
    length_m: float
    v_max_m_s: float


class ProfileError(ValueError):
    """The profile cannot be planned (the start speed cannot be shed within the path)."""


class SpeedProfile:
    """s(t), v(t), a(t) along a path: constant-jerk pieces from s = 0 at t = 0 to rest.

    Build with :func:`plan_profile`.
    """

    def __init__(self, pieces: list[tuple[float, float]], v_start: float, length_m: float,
                 junction_speeds: list[float]):
        self.length_m = float(length_m)
        self.junction_speeds = junction_speeds
        t0, s0, v0, a0, jerk, dur = [], [], [], [], [], []
        t = s = a = 0.0
        v = float(v_start)
        for T, j in pieces:
            if T <= 0.0:
                continue
            t0.append(t), s0.append(s), v0.append(v), a0.append(a), jerk.append(j), dur.append(T)
            s += v * T + a * T * T / 2.0 + j * T ** 3 / 6.0
            v += a * T + j * T * T / 2.0
            a += j * T
            if abs(a) < 1e-9:
                a = 0.0
            t += T
        self._t0, self._s0, self._v0, self._a0 = t0, s0, v0, a0
        self._j, self._dur = jerk, dur
        self.duration_s = t
        self.v_start = float(v_start)
        self.end_error_m = s - self.length_m     # round-off of the pieces (checked by tests)

    def sample(self, t: float) -> tuple[float, float, float]:
        """(s m, v m/s, a m/s²) at time t (s) from the start; at rest at the end after."""
        if t >= self.duration_s:
            return self.length_m, 0.0, 0.0
        if t <= 0.0:
            return 0.0, self.v_start, 0.0
        k = bisect.bisect_right(self._t0, t) - 1
        dt = min(t - self._t0[k], self._dur[k])
        j, a0, v0 = self._j[k], self._a0[k], self._v0[k]
        s = self._s0[k] + v0 * dt + a0 * dt * dt / 2.0 + j * dt ** 3 / 6.0
        v = v0 + a0 * dt + j * dt * dt / 2.0
        a = a0 + j * dt
        return min(max(s, 0.0), self.length_m), max(v, 0.0), a

    @property
    def peak_speed_m_s(self) -> float:
        return max([self.v_start] + [max(v, 0.0) for v in self._v0])


def plan_profile(zones: list[Zone], lim: MotionLimits, v_start: float = 0.0,
                 stops: set[int] | None = None) -> SpeedProfile:
    """The speed profile through ``zones`` from ``v_start`` to rest at the end.

    Parameters
    ----------
    zones : list of Zone
        Consecutive stretches; the speed at a junction is at most the lower of
        the two limits (and 0 at junction indices in ``stops``: junction k is
        the one between zone k−1 and zone k).
    lim : MotionLimits
        Acceleration and jerk along the path.
    v_start : float
        Speed at s = 0 (m/s); a braking profile starts from the current speed.

    Raises
    ------
    ProfileError
        ``v_start`` cannot be brought down to the junction speeds in time.
    """
    zones = [z for z in zones if z.length_m > 1e-9]
    stops = stops or set()
    n = len(zones)
    if n == 0:
        return SpeedProfile([], 0.0, 0.0, [0.0])
    if v_start > 0.0 and zones[0].v_max_m_s < v_start:
        zones[0] = Zone(zones[0].length_m, v_start)       # a brake: shed the start speed
    b = [float(v_start)]
    for k in range(1, n):
        b.append(0.0 if k in stops else min(zones[k - 1].v_max_m_s, zones[k].v_max_m_s))
    b.append(0.0)
    for k in range(n - 1, -1, -1):            # backward: every junction can be left in time
        b[k] = min(b[k], reachable_speed(b[k + 1], zones[k].length_m, lim, b[k]))
    if b[0] < v_start - 1e-9:
        raise ProfileError(f"cannot stop from {v_start:.3f} m/s within "
                           f"{sum(z.length_m for z in zones):.3f} m")
    b[0] = v_start
    for k in range(n):                        # forward: every junction can be reached
        b[k + 1] = min(b[k + 1], reachable_speed(b[k], zones[k].length_m, lim, b[k + 1]))
    pieces: list[tuple[float, float]] = []
    for k, z in enumerate(zones):
        a, c, L = b[k], b[k + 1], z.length_m
        lo = max(a, c)
        vp = max(z.v_max_m_s, lo)

        def need(v):
            return change_distance(a, v, lim) + change_distance(v, c, lim)

        if need(vp) > L:
            hi = vp
            vp = lo
            for _ in range(60):
                mid = 0.5 * (vp + hi)
                if need(mid) <= L:
                    vp = mid
                else:
                    hi = mid
        pieces += change_pieces(a, vp, lim)
        cruise = L - need(vp)
        if vp > 1e-9 and cruise > 0.0:
            pieces.append((cruise / vp, 0.0))
        pieces += change_pieces(vp, c, lim)
    return SpeedProfile(pieces, v_start, sum(z.length_m for z in zones), b)


# --- path pieces -------------------------------------------------------------------------------
@dataclass(frozen=True)
class SpeedCaps:
    """Speed limits that turn a piece's direction into a speed limit along it."""
    cruise_m_s: float = 2.0       # horizontal (MPC_XY_CRUISE)
    climb_m_s: float = 1.0        # upward (MPC_Z_VEL_MAX_UP)
    descent_m_s: float = 1.0      # downward (MPC_Z_VEL_MAX_DN; keep ≪ 2 v_h, Eq. (20) VRS)
    lateral_accel_m_s2: float = 1.5   # centripetal in arcs and helices

    def along(self, t_ned: np.ndarray) -> float:
        """Largest speed along the unit direction t_ned that respects every cap."""
        h = math.hypot(t_ned[0], t_ned[1])
        up = -t_ned[2]
        v = math.inf
        if h > 1e-9:
            v = min(v, self.cruise_m_s / h)
        if up > 1e-9:
            v = min(v, self.climb_m_s / up)
        elif up < -1e-9:
            v = min(v, self.descent_m_s / -up)
        return v


class Line:
    """Straight piece from p0 to p1 (NED, m)."""

    def __init__(self, p0, p1):
        self.p0 = np.asarray(p0, float)
        self.p1 = np.asarray(p1, float)
        d = self.p1 - self.p0
        self.length_m = float(np.linalg.norm(d))
        self.t = d / self.length_m if self.length_m > 0 else np.zeros(3)

    def sample(self, s: float):
        """(p_ned, unit tangent, curvature vector dt/ds) at arc length s."""
        return self.p0 + self.t * s, self.t, np.zeros(3)

    def v_max(self, caps: SpeedCaps) -> float:
        return caps.along(self.t)


class Arc:
    """Circular blend of the corner p_corner between directions u1 and u2, tangent to both
    legs at distance ``d`` from the corner (radius d / tan(θ/2))."""

    def __init__(self, p_corner, u1, u2, d: float):
        u1, u2 = np.asarray(u1, float), np.asarray(u2, float)
        c = float(np.clip(u1 @ u2, -1.0, 1.0))
        self.theta = math.acos(c)
        n = u2 - c * u1
        self.n = n / np.linalg.norm(n)
        self.u1, self.u2 = u1, u2
        self.radius_m = d / math.tan(self.theta / 2.0)
        self.p_start = np.asarray(p_corner, float) - d * u1
        self.center = self.p_start + self.radius_m * self.n
        self.length_m = self.radius_m * self.theta

    def sample(self, s: float):
        phi = s / self.radius_m
        cp, sp = math.cos(phi), math.sin(phi)
        p = self.center + self.radius_m * (-self.n * cp + self.u1 * sp)
        t = self.n * sp + self.u1 * cp
        k = (self.n * cp - self.u1 * sp) / self.radius_m
        return p, t, k

    def v_max(self, caps: SpeedCaps) -> float:
        v = math.sqrt(caps.lateral_accel_m_s2 * self.radius_m)
        return min(v, caps.along(self.u1), caps.along(self.u2))


class Helix:
    """Circle (or helix when the height changes) about ``center_ne`` (m) of ``radius_m``,
    from bearing ``phi0`` (rad, measured from north towards east), turning ``angle``
    (rad, > 0) clockwise seen from above when ``clockwise``, from z0 to z1 (NED, m).

    This is the paper's spiral (§4.3, Fig. 12) with r rotated continuously rather
    than in 60° steps."""

    def __init__(self, center_ne, radius_m: float, phi0: float, angle: float, z0: float,
                 z1: float, clockwise: bool = True):
        if not (radius_m > 0 and angle > 0):
            raise ValueError(f"helix needs a positive radius and angle, got {radius_m!r}, "
                             f"{angle!r}")
        self.center = np.array([center_ne[0], center_ne[1]], float)
        self.radius_m = float(radius_m)
        self.phi0, self.angle = float(phi0), float(angle)
        self.z0, self.z1 = float(z0), float(z1)
        self.sigma = 1.0 if clockwise else -1.0
        self.horizontal_m = self.radius_m * self.angle
        self.length_m = math.hypot(self.horizontal_m, self.z1 - self.z0)

    def sample(self, s: float):
        L = self.length_m
        f = s / L
        phi = self.phi0 + self.sigma * self.angle * f
        c, sn = math.cos(phi), math.sin(phi)
        w = self.angle / L                      # dφ/ds, rad/m
        p = np.array([self.center[0] + self.radius_m * c, self.center[1] + self.radius_m * sn,
                      self.z0 + (self.z1 - self.z0) * f])
        t = np.array([-self.radius_m * sn * self.sigma * w, self.radius_m * c * self.sigma * w,
                      (self.z1 - self.z0) / L])
        k = np.array([-self.radius_m * c * w * w, -self.radius_m * sn * w * w, 0.0])
        return p, t, k

    def v_max(self, caps: SpeedCaps) -> float:
        h = self.horizontal_m / self.length_m          # horizontal part of the tangent
        v = math.sqrt(caps.lateral_accel_m_s2 * self.radius_m) / h
        _, t, _ = self.sample(0.0)
        return min(v, caps.along(t))


class Path:
    """Pieces joined end to end; ``marks`` are arc lengths of named points (waypoints)."""

    def __init__(self, pieces: list, marks: list[float] | None = None):
        self.pieces = [p for p in pieces if p.length_m > 1e-9]
        self.starts = []
        s = 0.0
        for p in self.pieces:
            self.starts.append(s)
            s += p.length_m
        self.length_m = s
        self.marks = list(marks or [])

    def sample(self, s: float):
        if not self.pieces:
            raise ValueError("empty path")
        s = min(max(s, 0.0), self.length_m)
        k = max(bisect.bisect_right(self.starts, s) - 1, 0)
        piece = self.pieces[k]
        return piece.sample(min(s - self.starts[k], piece.length_m))

    @property
    def end(self) -> np.ndarray:
        return self.sample(self.length_m)[0]

    def zones(self, caps: SpeedCaps | list[SpeedCaps]) -> list[Zone]:
        """One zone per piece.  ``caps`` may differ per piece (a DO_CHANGE_SPEED between
        legs); an arc blend is limited by its lateral acceleration and by both legs."""
        per = caps if isinstance(caps, list) else [caps] * len(self.pieces)
        own = [p.v_max(c) for p, c in zip(self.pieces, per)]
        out = []
        for k, p in enumerate(self.pieces):
            v = own[k]
            if isinstance(p, Arc):
                if k > 0:
                    v = min(v, own[k - 1])
                if k + 1 < len(own):
                    v = min(v, own[k + 1])
            out.append(Zone(p.length_m, v))
        return out


def polyline_path(points: list, blend_m: list[float] | None = None,
                  max_turn_rad: float = math.radians(100.0)) -> tuple[Path, list[int], list[int]]:
    """Straight legs through ``points`` (NED) with arc blends at the interior ones.

    A corner is blended when its turn angle is below ``max_turn_rad`` and its
    blend distance (``blend_m[i]``, clipped to half of each adjacent leg) is at
    least 5 cm; otherwise the path stops there (the reference comes to rest at
    the corner).  Returns the path (marks: arc length of the point of the path
    nearest each of ``points[1:]``), the leg index of each piece (an arc counts
    with the leg before it), and the junction indices (between zone k−1 and
    zone k) where the profile must stop.
    """
    pts = [np.asarray(p, float) for p in points]
    n = len(pts)
    blend_m = list(blend_m or [0.0] * n)
    while len(blend_m) < n:
        blend_m.append(0.0)
    legs = [(pts[i], pts[i + 1]) for i in range(n - 1)]
    lens = [float(np.linalg.norm(b - a)) for a, b in legs]
    dirs = [(b - a) / L if L > 1e-6 else None for (a, b), L in zip(legs, lens)]
    trim_start = [0.0] * len(legs)
    trim_end = [0.0] * len(legs)
    arcs = {}
    for i in range(1, n - 1):                 # corner at pts[i] between leg i-1 and leg i
        u1, u2 = dirs[i - 1], dirs[i]
        if u1 is None or u2 is None:
            arcs[i] = "stop"                  # a repeated point: come to rest there
            continue
        theta = math.acos(float(np.clip(u1 @ u2, -1.0, 1.0)))
        if theta < 1e-4:
            arcs[i] = None                    # collinear: no blend, no stop
            continue
        d = min(blend_m[i], 0.5 * lens[i - 1], 0.5 * lens[i])
        if theta > max_turn_rad or d < 0.05 or _vertical(u1) or _vertical(u2):
            arcs[i] = "stop"
            continue
        arcs[i] = Arc(pts[i], u1, u2, d)
        trim_end[i - 1] = d
        trim_start[i] = d
    pieces, marks, stops, piece_leg = [], [], set(), []
    s = 0.0
    for i, (a, b) in enumerate(legs):
        line = Line(a, b) if dirs[i] is None else \
            Line(a + dirs[i] * trim_start[i], b - dirs[i] * trim_end[i])
        if line.length_m > 1e-6:
            piece_leg.append(i)
            pieces.append(line)
            s += line.length_m
        corner = arcs.get(i + 1)
        if isinstance(corner, Arc):
            marks.append(s + corner.length_m / 2.0)
            piece_leg.append(i)
            pieces.append(corner)
            s += corner.length_m
        else:
            marks.append(s)
            if corner == "stop":
                stops.add(len(pieces))        # junction before the next piece
    return Path(pieces, marks), piece_leg, sorted(stops)


def _vertical(u) -> bool:
    return math.hypot(u[0], u[1]) < 0.05


# --- the reference -------------------------------------------------------------------------------
@dataclass(frozen=True)
class RefPoint:
    """The moving reference at one instant (NED, SI)."""
    p_ned: np.ndarray
    v_ned: np.ndarray
    a_ned: np.ndarray
    heading_rad: float            # of the path's horizontal tangent (or the held heading)
    s_m: float
    speed_m_s: float              # along the path
    done: bool                    # the profile has ended (at rest at the end)


@dataclass(frozen=True)
class StopTurn:
    """r turned on the spot where the profile rests inside the path: from ψ0, the
    direction ``sign``, by |Δψ| along ``profile``, starting at the profile's time
    ``t_profile_s`` (the time the turn takes is added to the trajectory's)."""
    t_profile_s: float
    s_m: float
    psi0: float
    sign: float
    profile: SpeedProfile


class Trajectory:
    """A path, a speed profile along it and a start time: the automatic mode's reference.

    With ``turn_rate_rad_s`` (the steps pass ``MPC_YAWRAUTO_MAX``) the reference rests
    at each stop inside the path while r turns to the next piece's heading
    (:class:`StopTurn`); with a fixed heading there is nothing to turn.
    """

    def __init__(self, path: Path, profile: SpeedProfile, t_start_s: float,
                 heading_rad: float, zones: list[Zone] | None = None,
                 turn_rate_rad_s: float | None = None):
        if abs(profile.length_m - path.length_m) > 1e-6:
            raise ValueError("profile and path lengths differ")
        self.path = path
        self.profile = profile
        self.t_start_s = float(t_start_s)
        self.zones = zones
        self.fixed_heading: float | None = None   # r held at this heading (a brake, a climb)
        self._heading = float(heading_rad)     # when no piece has a horizontal direction
        # A vertical piece keeps the heading of the nearest horizontal piece ahead (else
        # behind, else the given one): r is turned before the climb, not during it.
        own = []
        for piece in path.pieces:
            _, t, _ = piece.sample(0.0)
            own.append(None if _vertical(t) else math.atan2(t[1], t[0]))
        self._fallback = []
        for k in range(len(own)):
            ahead = [h for h in own[k:] if h is not None]
            behind = [h for h in own[:k] if h is not None]
            self._fallback.append(ahead[0] if ahead else behind[-1] if behind else self._heading)
        self.turns = self._turns_at_stops(turn_rate_rad_s) if turn_rate_rad_s else []

    def _turns_at_stops(self, rate: float) -> list[StopTurn]:
        """Where the profile comes to rest inside the path (a corner too sharp to blend)
        and the path's heading changes there, r turns on the spot before going on, by the
        same jerk-limited profile as a step's first turn: without it the heading would
        step (by 180° where a mission doubles back), and the yaw loop, saturated for a
        second, would throw the vehicle about a metre off its point."""
        prof = self.profile
        turns = []
        for t0, s0, v0 in zip(prof._t0, prof._s0, prof._v0):
            if t0 <= 0.0 or v0 > 1e-9 or s0 >= prof.length_m - 1e-6:
                continue
            psi0, psi1 = self._heading_at(s0 - 1e-6), self._heading_at(s0 + 1e-6)
            if abs(wrap_pi(psi1 - psi0)) <= math.radians(0.5):
                continue
            turn, sign = heading_profile(psi0, psi1, rate, 2.0 * rate, 8.0 * rate)
            turns.append(StopTurn(t0, s0, psi0, sign, turn))
        return turns

    def _heading_at(self, s: float) -> float:
        s = min(max(s, 0.0), self.path.length_m)
        _, tan, _ = self.path.sample(s)
        k_idx = max(bisect.bisect_right(self.path.starts, s) - 1, 0)
        if math.hypot(tan[0], tan[1]) >= 0.05:
            return math.atan2(tan[1], tan[0])
        return self._fallback[k_idx]

    @property
    def t_end_s(self) -> float:
        return (self.t_start_s + self.profile.duration_s
                + sum(turn.profile.duration_s for turn in self._active_turns()))

    def _active_turns(self) -> list[StopTurn]:
        return self.turns if self.fixed_heading is None else []

    def first_heading(self) -> float:
        if self.fixed_heading is not None:
            return self.fixed_heading
        return self._fallback[0] if self._fallback else self._heading

    def sample(self, t_s: float) -> RefPoint:
        tau = t_s - self.t_start_s                 # the profile's time: less the turns done
        for turn in self._active_turns():
            if tau < turn.t_profile_s:
                break
            if tau < turn.t_profile_s + turn.profile.duration_s:
                turned, _, _ = turn.profile.sample(tau - turn.t_profile_s)
                p, _, _ = self.path.sample(turn.s_m)
                return RefPoint(p, np.zeros(3), np.zeros(3),
                                wrap_pi(turn.psi0 + turn.sign * turned), turn.s_m, 0.0, False)
            tau -= turn.profile.duration_s
        s, v, a = self.profile.sample(tau)
        if not self.path.pieces:
            return RefPoint(np.zeros(3), np.zeros(3), np.zeros(3), self._heading, 0.0, 0.0, True)
        p, tan, k = self.path.sample(s)
        k_idx = max(bisect.bisect_right(self.path.starts, min(s, self.path.length_m)) - 1, 0)
        h = math.hypot(tan[0], tan[1])
        if self.fixed_heading is not None:
            heading = self.fixed_heading
        else:
            heading = math.atan2(tan[1], tan[0]) if h >= 0.05 else self._fallback[k_idx]
        vel = tan * v
        acc = tan * a + k * v * v
        return RefPoint(p, vel, acc, heading, s, v, t_s >= self.t_end_s)


def heading_profile(psi0: float, psi1: float, rate_rad_s: float, accel_rad_s2: float,
                    jerk_rad_s3: float) -> tuple[SpeedProfile, float]:
    """A jerk-limited turn from ψ0 to ψ1 the short way: (profile of |Δψ|, sign)."""
    d = wrap_pi(psi1 - psi0)
    prof = plan_profile([Zone(abs(d), rate_rad_s)], MotionLimits(accel_rad_s2, jerk_rad_s3))
    return prof, (1.0 if d >= 0 else -1.0)


def wrap_pi(a: float) -> float:
    """a wrapped to (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


def helix_entry(center_ne, radius_m: float, p_ned) -> tuple[np.ndarray, float]:
    """The point of a circle nearest ``p_ned`` (at its height) and its bearing from the
    centre (north when ``p_ned`` is at the centre)."""
    d = np.asarray(p_ned[:2], float) - np.asarray(center_ne, float)
    phi = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-3 else 0.0
    return np.array([center_ne[0] + radius_m * math.cos(phi),
                     center_ne[1] + radius_m * math.sin(phi), p_ned[2]]), phi
