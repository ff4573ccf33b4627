"""The controller design layer (issue 4): trim, linearize, LQR, gain schedule, checks.

One import for the rest of the autopilot::

    from autopilot.design import design_schedule
    schedule = design_schedule()                 # cached on disk after the first call
    law = schedule.gains("hover", 0.0, 0.0)      # ModeGains: K, x0, u0
    u = law.command(mode_state("hover", xc), v_bus=12.6)

The parts live in :mod:`.linearize` (controller state, its map to the plant,
central-difference Jacobians), :mod:`.lqr` (modes, Bryson weights,
``control.lqr``), :mod:`.schedule` (working-point grid, interpolation,
cache) and :mod:`.verify` (in-process closed-loop check on the nonlinear
model).  Only ``sitl.model`` is used from the plant, for design, as the
paper does; at run time the autopilot knows the vehicle through MAVLink.
"""

from .linearize import (INPUT_NAMES, N_CTRL, STATE_NAMES, Linearization, LinearizationError,
                        controller_derivative, controller_state_from_sim, design_env, linearize,
                        sim_state_from_controller, working_point)
from .lqr import (LAYOUTS, MODES, DesignError, DesignWeights, LoopSummary, ModeLayout, bryson,
                  layout, lqr_gain, mode_state, mode_system, summarize)
from .schedule import (CLIMBS_M_S, SPEEDS_M_S, ModeGains, Schedule, cache_dir, cache_key,
                       code_version, design_schedule)
from .verify import ClosedLoopRun, ExitStatus, simulate_closed_loop

__all__ = [
    "INPUT_NAMES", "N_CTRL", "STATE_NAMES", "Linearization", "LinearizationError",
    "controller_derivative", "controller_state_from_sim", "design_env", "linearize",
    "sim_state_from_controller", "working_point",
    "LAYOUTS", "MODES", "DesignError", "DesignWeights", "LoopSummary", "ModeLayout", "bryson",
    "layout", "lqr_gain", "mode_state", "mode_system", "summarize",
    "CLIMBS_M_S", "SPEEDS_M_S", "ModeGains", "Schedule", "cache_dir", "cache_key",
    "code_version", "design_schedule",
    "ClosedLoopRun", "ExitStatus", "simulate_closed_loop",
]
