"""The plant process's command line: ``python -m sitl``, also ``quadsitl plant``.

This module is the plant's entry point and imports nothing outside ``sitl``.
It exposes what a front end needs to offer the same command line:

- :func:`add_arguments` puts the plant's options on a parser;
- :func:`run` runs the plant for parsed arguments and returns the exit status;
- :class:`PlantUserError` is what :func:`run` raises for a mistake the user can
  fix (a bad option value, a busy port); :class:`sitl.model.ConfigError` for a
  bad vehicle file; both are meant to be printed as one line, exit status 2;
- :func:`main` is ``python -m sitl``: parse, run, map those errors to status 2.

``quadsitl plant`` (``gcs_tools.cli``) is the same parser and :func:`run`; when
started by ``quadsitl up`` it passes ``on_start`` to end the plant with its
launcher.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)

DESCRIPTION = ("Run the simulated quadrotor: physics, sensors and the HIL MAVLink link on "
               "UDP 127.0.0.1:4560+N.")
PROG = "quadsitl plant"          # the name user errors are printed under (either front end)


class PlantUserError(Exception):
    """A mistake in the plant's command line the user can fix: one line, exit status 2."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the plant's options to ``p``."""
    p.add_argument("--vehicle", metavar="FILE", help="vehicle file (default: the paper's)")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"),
                   help="model variant (default: the vehicle file's)")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="instance N: port and system id offset by N")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    p.add_argument("--port", type=int, default=4560, help="HIL UDP port before the offset")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only when the autopilot answered the last frame")
    p.add_argument("--speed", type=float, default=None, metavar="F",
                   help="speed factor against the wall clock (default 1 in real time; "
                        "as fast as possible in lockstep)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random process")
    p.add_argument("--physics-rate", type=float, default=1000.0, metavar="HZ")
    p.add_argument("--frame-rate", type=float, default=250.0, metavar="HZ",
                   help="sensor frame (HIL_SENSOR) rate")
    p.add_argument("--log-rate", type=float, default=50.0, metavar="HZ",
                   help="truth log rows per simulated second")
    p.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"),
                   help="home latitude, longitude (deg) and altitude MSL (m)")
    p.add_argument("--initial-state", metavar="FILE",
                   help="YAML file placing the vehicle (e.g. airborne with a misalignment)")
    p.add_argument("--duration", type=float, default=float("inf"), metavar="S",
                   help="stop after S simulated seconds")
    # the resend timeout lets a lossy link (or a test of one) recover faster than 50 ms
    p.add_argument("--actuator-timeout", type=float, default=0.5, metavar="S",
                   help="real time: motors to zero after S wall seconds without "
                        "HIL_ACTUATOR_CONTROLS (default 0.5)")
    p.add_argument("--resend-timeout", type=float, default=0.05, metavar="S",
                   help="lockstep: resend an unanswered sensor frame after S wall seconds "
                        "(default 0.05)")
    p.add_argument("--spin-us", type=float, default=None, metavar="US",
                   help="lockstep: poll for the autopilot's answer for up to US "
                        "microseconds before blocking (default 2000 with two or more CPUs, "
                        "else 0; 0 always blocks)")
    p.add_argument("--control-port", type=int, default=None, metavar="PORT",
                   help="also serve the SIM_* parameters and commands (not the motors) to "
                        "any local tool on this UDP port (default: only through the "
                        "autopilot)")
    p.add_argument("--disable-sensor", action="append", default=[], metavar="NAME",
                   choices=("accel", "gyro", "mag", "baro", "gps", "rotor_speed"),
                   help="leave a sensor out of the messages (repeatable): accel, gyro, mag, "
                        "baro, gps, rotor_speed")
    p.add_argument("--noise-scale", type=float, default=None, metavar="K",
                   help="multiply every sensor's noise by K at start (0: noiseless; the "
                        "SIM_*_NOISE parameters change them one by one at run time)")
    p.add_argument("--run-dir", metavar="DIR", help="where to write the truth log "
                   "(default runs/plant-<time>)")


def lockstep_spin_s(spin_us: float | None, default_us: float) -> float:
    """The lockstep poll window in seconds: ``spin_us`` if given, else ``default_us`` when
    this process may run on two or more CPUs (polling on the partner's only CPU would
    take its time away)."""
    if spin_us is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
            else os.cpu_count() or 1
        spin_us = default_us if cpus >= 2 else 0.0
    return spin_us * 1e-6


def run(args: argparse.Namespace,
        on_start: Callable[[Callable[[], None]], None] | None = None) -> int:
    """Run the plant for the options of :func:`add_arguments`; the exit status.

    ``on_start``, if given, is called once with the server's clean stop (callable
    from a signal handler) just before the loop starts. Raises
    :class:`PlantUserError` or :class:`sitl.model.ConfigError` for what the user
    gave wrong, before anything runs.
    """
    from .initial_state import load_initial_state
    from .model import load_vehicle
    from .plant import DEFAULT_HOME, Plant, Rates
    from .server import PlantServer, ServerConfig, install_signal_handlers

    vehicle = load_vehicle(args.vehicle)
    initial = load_initial_state(args.initial_state) if args.initial_state else None
    rates = Rates(physics_hz=args.physics_rate, frame_hz=args.frame_rate,
                  log_hz=min(args.log_rate, args.frame_rate))
    try:
        rates.check()
        if args.spin_us is not None and not 0 <= args.spin_us <= 1e6:
            raise ValueError(f"--spin-us must be 0 to 1e6 microseconds, got {args.spin_us!r}")
        if args.control_port is not None and not 1 <= args.control_port <= 65535:
            raise ValueError(f"--control-port must be a UDP port 1-65535, got "
                             f"{args.control_port!r}")
        for name in ("actuator_timeout", "resend_timeout"):
            value = getattr(args, name)
            if not (value > 0 and value < 1e6):
                raise ValueError(f"--{name.replace('_', '-')} must be a positive number of "
                                 f"seconds, got {value!r}")
    except ValueError as exc:
        raise PlantUserError(str(exc)) from None
    run_dir = Path(args.run_dir) if args.run_dir else \
        Path("runs") / time.strftime(f"plant-%Y%m%d-%H%M%S-i{args.instance}")
    run_dir.mkdir(parents=True, exist_ok=True)
    plant = Plant(vehicle, seed=args.seed, rates=rates, home=tuple(args.home or DEFAULT_HOME),
                  initial=initial, variant=args.variant)
    speed = args.speed if args.speed is not None else (0.0 if args.lockstep else 1.0)
    cfg = ServerConfig(host=args.host, port=args.port + args.instance,
                       system_id=1 + args.instance, lockstep=args.lockstep, speed=speed,
                       duration_s=args.duration, run_dir=run_dir,
                       actuator_timeout_s=args.actuator_timeout,
                       resend_timeout_s=args.resend_timeout,
                       control_port=args.control_port,
                       spin_s=lockstep_spin_s(args.spin_us, 2000.0) if args.lockstep else 0.0)
    try:
        server = PlantServer(plant, cfg)
    except OSError as exc:            # a busy port: one line, not a traceback
        raise PlantUserError(str(exc)) from None
    for name in args.disable_sensor:
        plant.sensors.set_enabled(name, False)
        plant.log_event(f"sensor {name} disabled")
    if args.noise_scale is not None:
        for param in ("SIM_ACC_NOISE", "SIM_GYR_NOISE", "SIM_MAG_NOISE", "SIM_BARO_NOISE",
                      "SIM_GPS_NOISE", "SIM_RPM_NOISE"):
            ok, reason = server.params.set(param, args.noise_scale)
            if not ok:
                raise PlantUserError(f"--noise-scale: {reason}")
    install_signal_handlers(server)
    if on_start is not None:
        on_start(server.stop)
    log.info("plant %s (%s) on udp %s:%d, %s, run dir %s", vehicle.name, plant.model.variant,
             cfg.host, cfg.port, "lockstep" if cfg.lockstep else f"{speed:g}x real time",
             run_dir)
    reason = server.run()
    # the counters' part in parentheses keeps its format: tools and tests read it
    log.info("plant stopped at t=%.3f s: %s (%d frames, %d bad datagrams, %d rejected, "
             "%d resent) %d foreign, %d frames at rest, %d polled for (%d hold-offs)",
             plant.time_s, reason,
             plant.status.frames, server.link.counters.bad_frames, server.rejected,
             server.resends, server.foreign, plant.status.rest_frames, server.polled_frames,
             server.spare_cpu.hold_offs)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl``: the plant's command line on its own; the exit status."""
    from .model import ConfigError, TrimError
    parser = argparse.ArgumentParser(prog="python -m sitl", description=DESCRIPTION)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    try:
        return run(args)
    except (PlantUserError, ConfigError, TrimError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
