"""The ``quadsitl`` command line.

Each subcommand lives in its own module and registers itself here with a
``register(subparsers)`` function; user errors print one line and exit 2,
never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

from sitl.model import ConfigError, TrimError

log = logging.getLogger(__name__)


class UserError(Exception):
    """A mistake the user can fix: printed as one line, exit status 2."""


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadsitl",
        description="MAVLink software-in-the-loop quadrotor: the extended model of "
                    "Zawiski & Blachuta (2014) flown by its LQR controller.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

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

    for module in _subcommand_modules():
        module.register(sub)
    return parser


def _subcommand_modules():
    """Subcommands defined elsewhere (plant, autopilot, up, ...), imported lazily."""
    import importlib
    names = ["sitl.cli", "autopilot.cli", "autopilot.run", "gcs_tools.launcher", "gcs_tools.plots",
             "gcs_tools.mission", "gcs_tools.fly", "gcs_tools.monitor", "gcs_tools.joystick",
             "gcs_tools.params", "gcs_tools.scenarios"]
    modules = []
    for name in names:
        try:
            modules.append(importlib.import_module(name))
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
    return modules


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
    # `python -m gcs_tools.cli`: run the imported module's main, whose UserError is the
    # class the subcommands raise (this file's own copy, __main__.UserError, is not).
    from gcs_tools.cli import main as _main
    sys.exit(_main())
