"""``quadsitl design``: the gain schedule of a vehicle, per working point and mode.

Registered into the ``quadsitl`` command line by ``gcs_tools.cli`` through
:func:`register`.  User mistakes are raised as :class:`sitl.errors.ConfigError`
(printed as one line by the CLI); this module imports nothing from
``gcs_tools`` (the autopilot uses the plant model for design only and the
ground tools not at all).
"""

from __future__ import annotations

import argparse
import json

from sitl.errors import ConfigError



def register(subparsers) -> None:
    """Add ``design`` to the ``quadsitl`` subcommands."""
    p = subparsers.add_parser(
        "design", help="design (or load) the LQR gain schedule and print it",
        description="Trim, linearize and design the LQR of every flight mode at every "
                    "working point (V in 0..3 m/s, Vz in -1..+1 m/s; docs/model.md §8). The "
                    "result is cached under $QUADSITL_CACHE_DIR (default ~/.cache/quadsitl).")
    p.add_argument("--vehicle", metavar="FILE", help="design vehicle file (default: the paper's)")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"),
                   help="model variant to design on (default: the vehicle file's)")
    p.add_argument("--no-cache", action="store_true",
                   help="redesign and do not read or write the cache")
    p.add_argument("--json", action="store_true",
                   help="machine-readable output: trims, all poles, damping, gain matrices")
    p.set_defaults(func=_cmd_design)


def _cmd_design(args: argparse.Namespace) -> int:
    # Imported here: python-control is slow to import and only `design` needs it.
    from .linearize import LinearizationError
    from .lqr import MODES, DesignError, layout
    from .schedule import design_schedule
    from sitl.model import load_vehicle          # the kernels only when designing
    vehicle = load_vehicle(args.vehicle)          # ConfigError names the file and the key
    try:
        sched = design_schedule(vehicle, cache=not args.no_cache, variant=args.variant)
    except (DesignError, LinearizationError) as exc:
        raise ConfigError(vehicle.source, "<design>", str(exc)) from None
    if args.json:
        print(json.dumps(sched.summary(poles=True, gains=True), indent=2))
        return 0
    meta = sched.meta
    where = (f"loaded from {sched.cache_path}" if sched.from_cache
             else f"designed in {sched.design_time_s:.2f} s"
             + (f", cached in {sched.cache_path}" if sched.cache_path else ", not cached"))
    print(f"vehicle {meta['vehicle']}, variant {meta['variant']}: "
          f"{len(sched.speeds) * len(sched.climbs)} working points, {where}")
    w = meta["weights"]
    print("  Bryson x_max: angles {angle_max_rad:g} rad, rates {rate_max_rad_s:g} rad/s, "
          "rotors {rotor_speed_max_rad_s:g} rad/s, position {position_max_m:g} m, "
          "velocity {velocity_max_m_s:g} m/s, integrators {integrator_max:g}; "
          "u_max {voltage_max_V:g} V".format(**w))
    print("  modes: " + "; ".join(f"{m} ({layout(m).n} states)" for m in MODES))
    summary = sched.summary(poles=False)
    for point in summary["working_points"]:
        t = point["trim"]
        print(f"\nV = {point['speed_m_s']:g} m/s, Vz = {point['climb_m_s']:+g} m/s: "
              f"pitch {t['pitch_deg']:+.3f} deg, roll {t['roll_deg']:+.4f} deg, "
              f"mean Omega {t['omega_mean_rad_s']:.2f} rad/s, "
              f"u = " + " ".join(f"{v:.3f}" for v in t["voltage_V"]) + " V")
        print(f"  {'mode':<10} {'slowest |s|':>12} {'fastest |s|':>12} {'min zeta':>9} "
              f"{'|K|_2':>8}")
        for mode in MODES:
            s = point["modes"][mode]
            print(f"  {mode:<10} {s['slowest_rad_s']:9.3f} /s {s['fastest_rad_s']:9.3f} /s "
                  f"{s['min_damping']:9.3f} {s['gain_norm']:8.2f}")
    worst = min(p["modes"][m]["min_damping"] for p in summary["working_points"] for m in MODES)
    print(f"\nsmallest damping ratio over all points and modes: {worst:.3f}")
    return 0
