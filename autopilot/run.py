"""The autopilot process's command line: ``python -m autopilot``, also ``quadsitl autopilot``.

This module is the autopilot's entry point and imports nothing of ``gcs_tools``
(of ``sitl`` only the model's errors, for a bad design vehicle file). It
exposes what a front end needs to offer the same command line:

- :func:`add_arguments` puts the autopilot's options on a parser;
- :func:`run` flies for parsed arguments and returns the exit status;
- :class:`AutopilotUserError` is what :func:`run` raises for a mistake the user
  can fix (a bad option value, a busy port, an unreadable signing key);
  :class:`sitl.model.ConfigError` for a bad design vehicle file; both are meant
  to be printed as one line, exit status 2;
- :func:`main` is ``python -m autopilot``: parse, run, map those errors to status 2.

``quadsitl autopilot`` (``gcs_tools.cli``) is the same parser and :func:`run`;
when started by ``quadsitl up`` it passes ``on_start`` to end the autopilot with
its launcher.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Callable

log = logging.getLogger(__name__)

DESCRIPTION = ("Fly the plant over its HIL link with the paper's LQR, on the plant's "
               "simulated clock.")
PROG = "quadsitl autopilot"      # the name user errors are printed under (either front end)


class AutopilotUserError(Exception):
    """A mistake in the autopilot's command line the user can fix: one line, exit status 2."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the autopilot's options to ``p``."""
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="instance N: system id 1+N, ports offset by N")
    p.add_argument("--plant-port", type=int, default=4560, help="plant HIL port before the offset")
    p.add_argument("--estimator", choices=("ekf", "truth"), default="ekf",
                   help="fly on the simulated sensors (ekf) or on the plant's truth, as the "
                        "paper assumes (truth)")
    p.add_argument("--design-vehicle", metavar="FILE",
                   help="vehicle file the controller is designed on (default: the paper's); "
                        "may differ from the plant's to fly a mismatched model")
    p.add_argument("--design-variant", choices=("extended", "no_gyro", "simple_thrust"),
                   help="model variant the controller is designed on")
    p.add_argument("--start-airborne", action="store_true",
                   help="start armed and hold the position found (for --initial-state runs)")
    p.add_argument("--hold-heading", type=float, default=None, metavar="DEG",
                   help="with --start-airborne: heading of the reference frame to hold "
                        "(default: the heading found)")
    p.add_argument("--run-dir", metavar="DIR",
                   help="write the control log (control.npy) and link logs here (the "
                        "ground-station telemetry log is DIR/gcs.tlog)")
    p.add_argument("--ready-file", metavar="PATH",
                   help="touch PATH once frames flow and the estimate is ready (launchers)")
    p.add_argument("--takeoff", type=float, default=None, metavar="ALT",
                   help="arm and take off to ALT metres as soon as the estimate is ready")
    p.add_argument("--spin-us", type=float, default=None, metavar="US",
                   help="after answering a frame, poll for the next for up to US "
                        "microseconds before blocking, while the plant answers that fast "
                        "(lockstep; default 1000 with two or more CPUs, else 0)")
    g = p.add_argument_group("ground-station link (MAVLink face)")
    g.add_argument("--identity", choices=("px4", "generic"), default="px4",
                   help="HEARTBEAT identity and mode encoding: px4 (MAV_AUTOPILOT_PX4, PX4 "
                        "custom modes, so QGroundControl/MAVSDK show and set modes; not a "
                        "claim to be PX4) or generic (MAV_AUTOPILOT_GENERIC)")
    g.add_argument("--signing-key", metavar="FILE",
                   help="turn MAVLink 2 signing on with the key in FILE (32 raw bytes, 64 hex "
                        "digits, or a passphrase hashed with SHA-256)")
    g.add_argument("--state-dir", metavar="DIR",
                   help="where parameters persist (default $QUADSITL_STATE_DIR, else "
                        "~/.local/state/quadsitl), in DIR/instance<N>/params.json")
    g.add_argument("--gcs-port", type=int, default=None, metavar="PORT",
                   help="UDP port on the remote host the ground-station link sends to "
                        "(default $QUADSITL_GCS_PORT, else 14550, where QGroundControl "
                        "listens; a test harness may listen on a port of its own)")
    g.add_argument("--gcs-bind", default="127.0.0.1", metavar="ADDR",
                   help="address the ground-station ports bind to (default loopback)")


def _spin_s(spin_us: float | None, default_us: float) -> float:
    """The poll window in seconds: ``spin_us`` if given, else ``default_us`` when this
    process may run on two or more CPUs (polling on the plant's only CPU would take
    its time away)."""
    if spin_us is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
            else os.cpu_count() or 1
        spin_us = default_us if cpus >= 2 else 0.0
    if not 0 <= spin_us <= 1e6:
        raise AutopilotUserError(f"--spin-us must be 0 to 1e6 microseconds, got {spin_us!r}")
    return spin_us * 1e-6


def build_autopilot(args: argparse.Namespace):
    from pathlib import Path

    from .app import Autopilot, AutopilotConfig
    from .schedule import design_schedule
    spin_s = _spin_s(args.spin_us, 1000.0)              # a bad value fails before the design
    schedule = design_schedule(args.design_vehicle, variant=args.design_variant)
    cfg = AutopilotConfig(instance=args.instance, plant_port=args.plant_port,
                          estimator=args.estimator, start_airborne=args.start_airborne,
                          auto_takeoff_alt_m=args.takeoff, hold_heading_deg=args.hold_heading,
                          run_dir=Path(args.run_dir) if args.run_dir else None,
                          spin_s=spin_s)
    ap = Autopilot(cfg, schedule)
    if args.ready_file:
        ready = Path(args.ready_file)

        def announce(autopilot):
            if autopilot.source.ready():
                # the start-up notices (a damaged parameter file ...), one a line
                ready.write_text("".join(f"{text}\n" for text in autopilot.notices))
                autopilot.frame_hooks.remove(announce)
        ap.frame_hooks.append(announce)
    return ap


def run(args: argparse.Namespace,
        on_start: Callable[[Callable[[], None]], None] | None = None) -> int:
    """Fly for the options of :func:`add_arguments`; the exit status.

    ``on_start``, if given, is called once with the autopilot's clean stop
    (callable from a signal handler) just before the loop starts. Raises
    :class:`AutopilotUserError` or :class:`sitl.model.ConfigError` for what the
    user gave wrong, before anything flies.
    """
    from .gcs import attach
    ap = build_autopilot(args)
    try:
        face = attach(ap, args)
    except (OSError, ValueError) as exc:
        raise AutopilotUserError(str(exc)) from None
    signal.signal(signal.SIGTERM, ap.stop)
    signal.signal(signal.SIGINT, ap.stop)
    if on_start is not None:
        on_start(ap.stop)
    log.info("autopilot system %d, estimator %s, plant at %s:%d", ap.system_id,
             args.estimator, *ap.plant_addr)
    try:
        ap.run(extra_sockets=face.extra_sockets(), on_idle=face.on_idle)
    finally:
        face.close()
    log.info("autopilot stopped after %d frames (%d duplicates), %d polled for (%d hold-offs)",
             ap.frames, ap.duplicates, ap.polled_frames, ap.spare_cpu.hold_offs)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m autopilot``: the autopilot's command line on its own; the exit status."""
    from sitl.errors import ConfigError, TrimError     # a bad design vehicle file
    parser = argparse.ArgumentParser(prog="python -m autopilot", description=DESCRIPTION)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    try:
        return run(args)
    except (AutopilotUserError, ConfigError, TrimError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
