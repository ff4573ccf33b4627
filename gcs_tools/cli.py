"""The ``quadsitl`` command line.

Each ground-tool subcommand lives in its own module of ``gcs_tools`` and
registers itself here with a ``register(subparsers)`` function, as does
``autopilot.cli`` (``quadsitl design``, whose user errors are ``ConfigError``).
The two processes are mapped here (:data:`PROCESSES`): ``quadsitl plant`` is
``sitl.cli`` and ``quadsitl autopilot`` is ``autopilot.run``, each exposing
``DESCRIPTION``, ``add_arguments(parser)``, ``run(args, on_start)`` and a
user-error class of its own; neither imports anything of ``gcs_tools``.  Started
by ``quadsitl up``, they end with it (:mod:`gcs_tools.lifeline`).

User errors (:class:`~gcs_tools.errors.UserError`, the processes' own,
``sitl.model.ConfigError`` and ``TrimError``) print one line and exit 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

from autopilot import run as autopilot_run
from sitl import cli as plant_cli
from sitl.errors import ConfigError, TrimError

from .errors import UserError

log = logging.getLogger(__name__)

__all__ = ["PROCESSES", "UserError", "build_parser", "main"]

# subcommand -> (the process's entry-point module, its user-error class, help)
PROCESSES = {
    "plant": (plant_cli, plant_cli.PlantUserError, "run the plant (simulated vehicle) process"),
    "autopilot": (autopilot_run, autopilot_run.AutopilotUserError,
                  "run the flight controller process"),
}


def _cmd_trim(args: argparse.Namespace) -> int:
    from sitl.model import Model
    model = Model(args.vehicle, variant=args.variant)
    trim = model.trim_flight(args.speed, args.climb)
    if args.json:
        out = trim.as_dict()
        out["vehicle"] = model.vehicle.name
        print(json.dumps(out, indent=2))
        return 0
    d = trim.as_dict()
    print(f"vehicle {model.vehicle.name}, variant {trim.variant}: "
          f"speed {trim.speed_m_s:g} m/s, climb {trim.climb_m_s:g} m/s")
    print(f"  attitude   roll {d['roll_deg']:+.3f} deg   pitch {d['pitch_deg']:+.3f} deg")
    print("  rotor      " + "  ".join(f"{k + 1}" .rjust(9) for k in range(4)))
    print("  speed      " + "  ".join(f"{v:9.2f}" for v in d["omega_rad_s"]) + "  rad/s")
    print("  voltage    " + "  ".join(f"{v:9.4f}" for v in d["voltage_V"]) + "  V")
    print("  current    " + "  ".join(f"{v:9.3f}" for v in d["current_A"]) + "  A")
    print("  thrust     " + "  ".join(f"{v:9.4f}" for v in d["thrust_N"]) + "  N")
    print(f"  electrical power {d['power_el_W']:.2f} W (motors, before the ESC), "
          f"mean rotor speed {d['omega_mean_rad_s']:.2f} rad/s "
          f"({d['omega_mean_rad_s'] * 30 / math.pi:.0f} rpm)")
    print(f"  residual max|xdot| = {d['residual']:.2e}")
    return 0


def build_parser(process: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; ``process`` ("plant" or "autopilot"): only that
    subcommand, which is how ``quadsitl up`` starts its processes, so that neither
    builds the other subcommands' parsers or imports their modules (the ground tools'
    modules are none of a process's business)."""
    parser = argparse.ArgumentParser(
        prog="quadsitl",
        description="MAVLink software-in-the-loop quadrotor: the extended model of "
                    "Zawiski & Blachuta (2014) flown by its LQR controller.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    if process is not None:
        _add_process(sub, process)
        return parser

    p = sub.add_parser("trim", help="print a steady working point of the vehicle",
                       description="Trim the plant model: hover, or steady flight at a "
                                   "speed and climb rate (docs/model.md §8).")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle file (default: the paper's)")
    p.add_argument("--speed", type=float, default=0.0, metavar="V", help="forward speed, m/s")
    p.add_argument("--climb", type=float, default=0.0, metavar="VZ",
                   help="climb rate, m/s (positive up)")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"),
                   help="model variant (default: the vehicle file's)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_trim)

    from autopilot import cli as design_cli
    _add_process(sub, "plant")
    design_cli.register(sub)
    _add_process(sub, "autopilot")
    for module in _subcommand_modules():
        module.register(sub)
    return parser


def _add_process(sub, name: str) -> None:
    module, _error, help_text = PROCESSES[name]
    p = sub.add_parser(name, help=help_text, description=module.DESCRIPTION)
    module.add_arguments(p)
    p.set_defaults(func=_run_process)


def _run_process(args: argparse.Namespace) -> int:
    """``quadsitl plant`` / ``quadsitl autopilot``: the process's ``run``, which ends with
    the launcher that started it, if one did; its user errors become ours."""
    from .lifeline import die_with_parent, stop_on_parent_death
    module, error, _help = PROCESSES[args.command]
    die_with_parent()                    # started by quadsitl up: end with it
    try:
        return module.run(args, on_start=stop_on_parent_death)
    except error as exc:
        raise UserError(str(exc)) from None


def _subcommand_modules():
    """The ground-tool modules registering the other subcommands (up, plot, ...), in the
    order of ``quadsitl --help``."""
    from . import fly, joystick, launcher, mission, monitor, params, plots, scenarios
    from . import campaign
    return [launcher, plots, mission, fly, monitor, joystick, params, scenarios, campaign]


def _process_command(argv: list[str]) -> str | None:
    """"plant" or "autopilot" when that is the subcommand ``argv`` names."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in PROCESSES else None
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_process_command(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ConfigError, TrimError, UserError) as exc:
        print(f"quadsitl {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:              # `quadsitl design | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
