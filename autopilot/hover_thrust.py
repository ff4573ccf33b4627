"""The rotor speed that would hold the vehicle up now: the land detector's thrust reference.

The land detector (:mod:`autopilot.land_detector`) judges ground contact by how
much of the weight the rotors do not carry, ``support = −f_z / g − T / T_hover``,
with T ∝ ΣΩ².  The thrust a rotor makes at a given Ω is not a constant: with
air flowing across the disk (translational lift, docs/model.md §7.10) it makes
more.  In a 5 m/s wind the vehicle hovers on ΣΩ² = 0.85 of the still-air trim,
so with the trim as T_hover a hovering vehicle showed a support of 0.15 and
low thrust, and the detector declared a touchdown 4.7 m up at the start of a
Land (it then fell at 4.7 m/s).

As PX4 does with its hover thrust estimator, the reference is measured in
flight instead.  The accelerometer gives the specific force along body z,
which in the air is the rotors' thrust per mass (body drag along z is small), so
``ΣΩ² · g / (−f_z)`` is the ΣΩ² that would make thrust equal to weight in the
air the vehicle is in now, whatever it is accelerating.  It is low-passed
(``tau_s``) in level flight only:

- while airborne (not on the ground, where the ground carries the weight and
  the quotient is meaningless, and not in the landing itself, which is what it
  is for: a LandStep reads the value its descent began with);
- with plausible inputs: the rotors between half and 1.5 times the trim's
  ΣΩ², the specific force between 0.5 g and 1.5 g;
- clamped to ``[low, high]`` times the trim, so no run of bad samples can move
  the detector far from the model's own figure.
"""

from __future__ import annotations

G_M_S2 = 9.80665


class HoverThrust:
    """ΣΩ² at thrust = weight, learned in flight; starts at the still-air trim."""

    def __init__(self, trim_omega_sq: float, tau_s: float = 2.0, low: float = 0.6,
                 high: float = 1.3):
        if not trim_omega_sq > 0.0:
            raise ValueError(f"trim ΣΩ² must be positive, got {trim_omega_sq!r}")
        self.trim_omega_sq = float(trim_omega_sq)
        self.omega_sq = self.trim_omega_sq
        self.tau_s = float(tau_s)
        self.low, self.high = float(low), float(high)
        self.samples = 0

    def update(self, dt_s: float, omega_sq: float, specific_force_z_b: float) -> None:
        """One airborne frame: ΣΩ² (rad²/s²) and the accelerometer's z (m/s², body FRD)."""
        lift = -specific_force_z_b / G_M_S2
        ratio = omega_sq / self.trim_omega_sq
        if not (0.5 <= lift <= 1.5 and 0.5 <= ratio <= 1.5 and dt_s > 0.0):
            return
        a = min(1.0, dt_s / self.tau_s)
        value = self.omega_sq + a * (omega_sq / lift - self.omega_sq)
        self.omega_sq = min(max(value, self.low * self.trim_omega_sq),
                            self.high * self.trim_omega_sq)
        self.samples += 1

    def ratio(self, omega_sq: float) -> float:
        """T / T_hover for the rotors' ΣΩ² now."""
        return omega_sq / self.omega_sq
