"""The plant's physics: the extended quadrotor model of Zawiski & Błachuta (2014).

Public entry points::

    from sitl.model import Model, load_vehicle, make_state
    model = Model()                      # the paper's vehicle, extended variant
    hover = model.trim_hover()           # Ω_h = 361.09 rad/s, u_h = 4.463 V
    trim = model.trim_flight(3.0, 0.0)   # 3 m/s level flight

See docs/model.md-derived docstrings in each part: :mod:`.rotor` (aerodynamics and
flapping), :mod:`.powertrain` (motor, ESC, battery), :mod:`.dynamics` (rigid
body, ground contact, integrator), :mod:`.frames` (attitude conventions).
"""

from . import _kernel_cache

_kernel_cache.ensure_fresh()

from .dynamics import N_STATE, default_env  # noqa: E402
from .model import Model, Trim, TrimError, make_state
from .schema import ConfigError
from .vehicle import (DEFAULT_VEHICLE, PRESETS, VARIANTS, ModelTerms, Vehicle, load_vehicle,
                      resolve_terms)

__all__ = ["Model", "Trim", "TrimError", "make_state", "ConfigError", "Vehicle", "load_vehicle",
           "DEFAULT_VEHICLE", "VARIANTS", "PRESETS", "ModelTerms", "resolve_terms", "N_STATE",
           "default_env"]
