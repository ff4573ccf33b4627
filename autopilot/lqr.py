"""LQR synthesis with integral action for the three flight modes (docs/model.md §8).

Each mode feeds back a subset of the 16 controller states of
:mod:`autopilot.linearize`, augmented with integrators of chosen errors::

                      ┌──────── ∫ (x_I − x_I,ref) dt ◀──┐
                      ▼                                  │
    x_ref ──▶ (x − x_0) ──▶ [ −K ] ──▶ u_0 + · ──▶ clip(0, V_bus) ──▶ plant ──▶ x
                                                                            │
                                                              (selected states)

| mode       | feedback states                                   | n  |
|------------|---------------------------------------------------|----|
| hover      | angles, rates, Ω, p^h, v^h  (paper §4.1)          | 16 |
| operator   | angles, rates, Ω, z, v_z, ∫(z − z_ref)  (§4.2)    | 13 |
| automatic  | angles, rates, Ω, v^h, ∫(v^h − v_ref)  (§4.3)     | 16 |
| hold       | angles, rates, Ω, p^h, v^h, ∫(p^h − p_ref)         | 19 |
| track      | the same states as hold, a softer ∫p weight         | 19 |

``hold`` is not the paper's: its hover design has no position integral, so a
steady wind leaves a steady offset (about 1 m in the 4.6 m/s gust of its Fig.
15).  ``hold`` augments the hover design with ∫(p − p_ref) dt on all three
axes, designed on the same model with the same Bryson table, so the modes
that hold a point (Hold, Position with the sticks centred, the end of a leg,
a loiter, the final descent) hold it in a steady wind as PX4 and ArduPilot
do.  It is the default for users and switched by ``QS_POS_INT``; the paper's
scenarios fly ``hover``.

``track`` (not the paper's either) flies the legs of a mission, a Return and the
descent of a Land when ``QS_POS_INT`` is on.  The paper's automatic mode feeds back
∫(v − v_ref) dt, which against a reference moving along the leg is the position
error itself: a PD law on position about the moving reference, with no integral,
so a steady crosswind leaves a steady cross-track offset (1.1 m in 5 m/s).
``track`` adds the integral of that error, ∫(p − p_ref) dt = ∫∫(v − v_ref) dt,
and drives the cross-track error to zero.  Its weight is softer than hold's
(``track_integral_max_m_s``, 2 m·s): on a leg the reference moves, and a vehicle
held hard on an estimate that wanders (the GPS's slow error) follows the wander
with its true speed.  Measured on the EKF along the §4.3 profile, the largest
speed error was 3.7 % with the paper's design, 10.8 % with hold's 0.5 m·s and
7.4 % with 2 m·s.  While the reference moves, track integrates only the error
across its motion (along it, the lag behind every speed change would wind the
slow integral up).  Hold and track share their integrators (components in h): a
change between them carries the learned wind across (:mod:`autopilot.control`).

In operator mode the sticks set the attitude of r, so horizontal position
and velocity are not fed back (they would fight the pilot).  In automatic
mode ∫e_v is the position error against the moving reference ∫v_ref dt.

The control law is u = clip(u_0 − K (x − x_0), 0, V_bus), with the entries
of x_0 for positions and integrators zero (the caller feeds errors there).

Continuous design (``control.lqr``, the continuous algebraic Riccati
equation) rather than ``control.dlqr``: the control loop runs at 250 Hz and
the fastest closed-loop pole is |s| ≈ 18.4 rad/s, so |s|·T = 0.074 and the
zero-order hold adds a phase lag of ωT/2 ≈ 2° at that frequency.  Measured
at hover: the continuous K applied through a 250 Hz ZOH gives a sampled loop
with equivalent poles 1.02 … 18.97 rad/s and min ζ = 0.756 (continuous
0.751), and K is within 5 % (norm) of ``dlqr`` at 250 Hz.  The continuous
design keeps the gains independent of the loop rate and is what the paper
and docs/model.md §8 specify (their quoted poles are continuous ones).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property

import numpy as np

from .control_state import C_ANG, C_OMEGA, C_P, C_V, C_W, N_CTRL, STATE_NAMES

MODES = ("hover", "operator", "automatic", "hold", "track")


class DesignError(RuntimeError):
    """The LQR problem has no stabilising solution (or the solution is not finite)."""


@dataclass(frozen=True)
class DesignWeights:
    """Bryson weights, Q = diag(1/x_max²), R = diag(1/u_max²) (docs/model.md §8 table).

    Each field is the largest acceptable excursion of its state group.
    """
    angle_max_rad: float = 0.1
    rate_max_rad_s: float = 1.0
    rotor_speed_max_rad_s: float = 100.0     # large: leave the rotors free
    position_max_m: float = 0.5
    velocity_max_m_s: float = 0.5
    integrator_max: float = 0.5              # m·s (∫z) or m (∫v)
    # ∫p of the hold mode (not the paper's).  0.5 m·s, the same entry as the other
    # integrators, puts its slowest pole at 1.01 rad/s with the design's smallest
    # damping unchanged (0.751); 2 m·s would leave a 0.26 rad/s pole (4 s to settle)
    position_integral_max_m_s: float = 0.5
    # ∫p of the track mode on legs (not the paper's): softer, see the module docstring
    track_integral_max_m_s: float = 2.0
    voltage_max_V: float = 2.0

    def __post_init__(self):
        for name, value in asdict(self).items():
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0.0):
                raise ValueError(f"DesignWeights.{name} must be a positive finite number, "
                                 f"got {value!r}")

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class ModeLayout:
    """Which controller states a mode feeds back and which it integrates.

    ``plant_states`` index the 16-state controller vector; ``integrated``
    (a subset of them) get an integrator state appended, in that order.
    """
    name: str
    plant_states: tuple[int, ...]
    integrated: tuple[int, ...]

    @property
    def n(self) -> int:
        return len(self.plant_states) + len(self.integrated)

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        # cached: every frame's gains (autopilot.schedule.Schedule.gains) carry them
        return (tuple(STATE_NAMES[k] for k in self.plant_states)
                + tuple(f"int_{STATE_NAMES[k]}" for k in self.integrated))


_CORE = tuple(range(C_ANG, C_OMEGA + 4))   # angles, rates, rotor speeds (10)
LAYOUTS = {
    "hover": ModeLayout("hover", tuple(range(N_CTRL)), ()),
    "operator": ModeLayout("operator", _CORE + (C_P + 2, C_V + 2), (C_P + 2,)),
    "automatic": ModeLayout("automatic", _CORE + (C_V, C_V + 1, C_V + 2),
                            (C_V, C_V + 1, C_V + 2)),
    "hold": ModeLayout("hold", tuple(range(N_CTRL)), (C_P, C_P + 1, C_P + 2)),
    "track": ModeLayout("track", tuple(range(N_CTRL)), (C_P, C_P + 1, C_P + 2)),
}
# the modes whose integrators are ∫(p − p_ref) on the three axes in h
POSITION_INTEGRAL_MODES = ("hold", "track")


def layout(mode: str) -> ModeLayout:
    try:
        return LAYOUTS[mode]
    except KeyError:
        raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}") from None


def mode_system(A: np.ndarray, B: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(A_m, B_m) of a mode: the selected states plus integrators, ẋ_I = x_k − x_k,ref."""
    lay = layout(mode)
    ns, ni = len(lay.plant_states), len(lay.integrated)
    Am = np.zeros((ns + ni, ns + ni))
    Am[:ns, :ns] = A[np.ix_(lay.plant_states, lay.plant_states)]
    for row, k in enumerate(lay.integrated):
        Am[ns + row, lay.plant_states.index(k)] = 1.0
    Bm = np.zeros((ns + ni, B.shape[1]))
    Bm[:ns] = B[list(lay.plant_states)]
    return Am, Bm


def _state_max(weights: DesignWeights, k: int) -> float:
    if k < C_W:
        return weights.angle_max_rad
    if k < C_OMEGA:
        return weights.rate_max_rad_s
    if k < C_P:
        return weights.rotor_speed_max_rad_s
    if k < C_V:
        return weights.position_max_m
    return weights.velocity_max_m_s


def bryson(weights: DesignWeights, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of a mode from the Bryson table."""
    lay = layout(mode)
    x_max = [_state_max(weights, k) for k in lay.plant_states]
    i_max = {"hold": weights.position_integral_max_m_s,
             "track": weights.track_integral_max_m_s}.get(mode, weights.integrator_max)
    x_max += [i_max] * len(lay.integrated)
    Q = np.diag(1.0 / np.square(x_max))
    R = np.eye(4) / weights.voltage_max_V ** 2
    return Q, R


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray,
             R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K, S, closed-loop poles of the infinite-horizon continuous LQR (``control.lqr``).

    Raises
    ------
    DesignError
        No stabilising solution (an uncontrollable unstable mode), or a
        result that is not finite or not stable.
    """
    # python-control only here, for the design: an autopilot that loads a cached schedule
    # never imports it (its import, with scipy.signal and matplotlib, is ~1.3 s)
    import control
    try:
        K, S, E = control.lqr(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise DesignError(f"LQR failed: {exc}") from exc
    K, S, E = np.asarray(K, float), np.asarray(S, float), np.asarray(E, complex)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(E))) or np.max(E.real) >= 0.0:
        raise DesignError(f"LQR gave no stabilising gain (largest real part of a pole "
                          f"{np.max(E.real):.3g})")
    return K, S, E


@dataclass(frozen=True)
class LoopSummary:
    """Closed-loop figures of one mode at one working point."""
    poles: np.ndarray          # complex, sorted by |s|
    slowest_rad_s: float       # min |s|
    fastest_rad_s: float       # max |s|
    min_damping: float         # min ζ = −Re s / |s| (1 for real poles)
    gain_norm: float           # ‖K‖₂ (largest singular value), V per state unit

    def as_dict(self) -> dict:
        return {"poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "slowest_rad_s": self.slowest_rad_s, "fastest_rad_s": self.fastest_rad_s,
                "min_damping": self.min_damping, "gain_norm": self.gain_norm}


def summarize(poles: np.ndarray, K: np.ndarray) -> LoopSummary:
    poles = np.asarray(poles, complex)
    poles = poles[np.lexsort((poles.imag, np.abs(poles)))]
    mag = np.abs(poles)
    zeta = -poles.real / mag
    return LoopSummary(poles, float(mag.min()), float(mag.max()), float(zeta.min()),
                       float(np.linalg.norm(K, 2)))


def mode_state(mode: str, xc: np.ndarray, integrators: np.ndarray | None = None) -> np.ndarray:
    """The feedback vector of a mode: selected entries of the 16-state ``xc``, then integrators."""
    lay = layout(mode)
    ints = np.zeros(len(lay.integrated)) if integrators is None else np.asarray(integrators, float)
    if ints.shape != (len(lay.integrated),):
        raise ValueError(f"mode {mode} has {len(lay.integrated)} integrators, got {ints.shape}")
    return np.concatenate([np.asarray(xc, float)[list(lay.plant_states)], ints])
