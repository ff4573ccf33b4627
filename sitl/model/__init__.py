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

import importlib

from . import _kernel_cache

_kernel_cache.ensure_fresh()

from ..errors import TrimError  # noqa: E402
from .schema import ConfigError  # noqa: E402
from .vehicle import (DEFAULT_VEHICLE, PRESETS, VARIANTS, ModelTerms, Vehicle,  # noqa: E402
                      load_vehicle, resolve_terms)

# The vehicle file and the errors above are plain Python. The names below need the numba
# kernels (numba's import alone is 0.25 s of CPU), so they load on first use: a process
# that only reads a vehicle file (the autopilot with its design cached, a ground tool)
# never imports numba.
_KERNEL_NAMES = {"N_STATE": ".dynamics", "default_env": ".dynamics", "Model": ".model",
                 "Trim": ".model", "make_state": ".model"}


def __getattr__(name: str):
    module = _KERNEL_NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value

__all__ = ["Model", "Trim", "TrimError", "make_state", "ConfigError", "Vehicle", "load_vehicle",
           "DEFAULT_VEHICLE", "VARIANTS", "PRESETS", "ModelTerms", "resolve_terms", "N_STATE",
           "default_env"]
