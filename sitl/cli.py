"""``quadsitl plant``: run the plant process."""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

log = logging.getLogger(__name__)


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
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
    # Added: the issue asks for a configurable actuator timeout; the resend timeout lets a
    # lossy link (or a test of one) recover faster than the 50 ms default.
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


def _cmd_plant(args: argparse.Namespace) -> int:
    from gcs_tools.lifeline import die_with_parent
    die_with_parent()                    # started by quadsitl up: end with it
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
        from gcs_tools.cli import UserError
        raise UserError(str(exc)) from None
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
    except OSError as exc:            # Fixed: a busy port printed a traceback, not one line
        from gcs_tools.cli import UserError
        raise UserError(str(exc)) from None
    for name in args.disable_sensor:
        plant.sensors.set_enabled(name, False)
        plant.log_event(f"sensor {name} disabled")
    if args.noise_scale is not None:
        for param in ("SIM_ACC_NOISE", "SIM_GYR_NOISE", "SIM_MAG_NOISE", "SIM_BARO_NOISE",
                      "SIM_GPS_NOISE", "SIM_RPM_NOISE"):
            ok, reason = server.params.set(param, args.noise_scale)
            if not ok:
                from gcs_tools.cli import UserError
                raise UserError(f"--noise-scale: {reason}")
    install_signal_handlers(server)
    from gcs_tools.lifeline import stop_on_parent_death
    stop_on_parent_death(server.stop)
    log.info("plant %s (%s) on udp %s:%d, %s, run dir %s", vehicle.name, plant.model.variant,
             cfg.host, cfg.port, "lockstep" if cfg.lockstep else f"{speed:g}x real time",
             run_dir)
    reason = server.run()
    log.info("plant stopped at t=%.3f s: %s (%d frames, %d bad datagrams, %d rejected, "
             "%d resent) %d foreign", plant.time_s, reason, plant.status.frames,
             server.link.counters.bad_frames, server.rejected, server.resends, server.foreign)
    return 0


def register(sub) -> None:
    p = sub.add_parser("plant", help="run the plant (simulated vehicle) process",
                       description="Run the simulated quadrotor: physics, sensors and the "
                                   "HIL MAVLink link on UDP 127.0.0.1:4560+N.")
    add_plant_arguments(p)
    p.set_defaults(func=_cmd_plant)
