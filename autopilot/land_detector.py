"""Touchdown from thrust, specific force and the baro-aided vertical speed (no GPS needed).

Three stages, as PX4's multicopter land detector has them (ground contact,
maybe landed, landed); each stage needs its own conditions and those of the
stages before it held for a third of the trigger time, so all three take
``trigger_time_s`` (PX4's LNDMC_TRIG_TIME, 1 s) when the conditions hold::

    ground contact  descent commanded, and not moving down: |v_z| < z_vel_max (the
                    EKF's v_z, baro and accelerometer, valid without GPS) or, without
                    GPS, the ground already carries some weight (support >
                    contact_support, below); |v_xy| < xy_vel_max when the horizontal
                    velocity is valid (it is not, without GPS).  The support
                    alternative is ours: without GPS the EKF's v_z needs about 1 s to
                    see the stop (measured), the accelerometer sees it at once.  With
                    GPS it is not used: in turbulence the support swings in the air
    maybe landed    + low thrust: T / T_hover < low_thrust_ratio (0.85)
                    + the ground carries weight: support > min_support (0.15), where
                      support = −f_z / g − T / T_hover is the part of the specific
                      force along body z that the rotors do not make (f_b = (T + N)/m
                      along −z: in the air N = 0 and support ≈ 0 up to the thrust
                      model's error; on the ground N > 0)
                    + no rotation: |ω| < rot_max (PX4's LNDMC_ROT_MAX, 20 deg/s)
    landed          + held

The thrust ratio comes from the rotor speeds (T ∝ Ω², docs/model.md §3), the
hover thrust from the gain schedule's hover trim.  Nothing here reads a clock
or the GPS: time and the inputs are arguments, and the tests drive it with a
fake clock.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

G_M_S2 = 9.80665


class LandState(enum.IntEnum):
    AIRBORNE = 0
    GROUND_CONTACT = 1
    MAYBE_LANDED = 2
    LANDED = 3


@dataclass(frozen=True)
class LandDetectorParams:
    trigger_time_s: float = 1.0                 # PX4 LNDMC_TRIG_TIME: all three stages
    z_vel_max_m_s: float = 0.25                 # PX4 LNDMC_Z_VEL_MAX
    xy_vel_max_m_s: float = 1.5                 # PX4 LNDMC_XY_VEL_MAX
    rot_max_rad_s: float = math.radians(20.0)   # PX4 LNDMC_ROT_MAX
    # on the ground support = 1 − T / T_hover (f_z = −g), so these two say the same there;
    # in the air |support| ≤ 0.03 was measured in every descent (the thrust model's error,
    # ground effect included): 0.15 is 5 times that
    low_thrust_ratio: float = 0.85              # T / T_hover below this: low thrust
    min_support: float = 0.15                   # the ground carries ≥ 15 % of the weight
    contact_support: float = 0.1                # ground contact without a v_z that shows it
    accel_tau_s: float = 0.1                    # low-pass of −f_z (accel noise, vibration)


class LandDetector:
    """One per landing: ``update`` every frame, ``state`` the stage reached."""

    def __init__(self, params: LandDetectorParams = LandDetectorParams()):
        self.p = params
        self.state = LandState.AIRBORNE
        self._since = [None, None, None]        # when each stage's conditions began to hold
        self._fz = None                         # filtered −f_z, m/s²
        self._t = None
        self.support = 0.0
        self.thrust_ratio = 1.0

    def update(self, t_s: float, *, descending: bool, thrust_ratio: float,
               specific_force_z_b: float | None, v_z_m_s: float, v_xy_m_s: float | None,
               rate_rad_s: float) -> LandState:
        """Advance to ``t_s`` with this frame's inputs.

        ``specific_force_z_b``: the accelerometer's z (m/s², body FRD, −g at rest), None
        when not reported (then "maybe landed" cannot be reached); ``v_xy_m_s`` None when
        the horizontal velocity is not valid (no GPS).
        """
        p = self.p
        if specific_force_z_b is not None and math.isfinite(specific_force_z_b):
            fz = -float(specific_force_z_b)
            if self._fz is None or self._t is None:
                self._fz = fz
            else:
                a = min(1.0, max(0.0, t_s - self._t) / p.accel_tau_s)
                self._fz += a * (fz - self._fz)
        self._t = t_s
        self.thrust_ratio = thrust_ratio
        self.support = (self._fz / G_M_S2 - thrust_ratio) if self._fz is not None else 0.0
        # the support alternative only without GPS (no horizontal velocity), where the v_z
        # is slow to see the stop: in turbulence the thrust per ΣΩ² swings with the gusts'
        # airspeed, and a support above 0.15 for a second came in the air (a Land in W20 =
        # 15.4 m/s turbulence cut the motors 9.2 m up); with GPS the v_z shows the stop
        moving = abs(v_z_m_s) >= p.z_vel_max_m_s
        contact = (descending and (not moving or (v_xy_m_s is None
                                                  and self.support > p.contact_support))
                   and (v_xy_m_s is None or v_xy_m_s < p.xy_vel_max_m_s))
        maybe = (contact and self._fz is not None and thrust_ratio < p.low_thrust_ratio
                 and self.support > p.min_support and rate_rad_s < p.rot_max_rad_s)
        stage_time = p.trigger_time_s / 3.0
        reached = LandState.AIRBORNE
        for k, cond in enumerate((contact, maybe, maybe)):
            # stage k + 1 counts from when stage k was reached (or its own condition began)
            if not cond or reached < k:
                self._since[k:] = [None] * (3 - k)
                break
            if self._since[k] is None:
                self._since[k] = t_s
            if t_s - self._since[k] >= stage_time - 1e-9:
                reached = LandState(k + 1)
            else:
                self._since[k + 1:] = [None] * (2 - k)
                break
        self.state = reached
        return reached
