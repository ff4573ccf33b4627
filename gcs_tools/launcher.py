"""``quadsitl up``: start the plant and the autopilot as two processes, and watch them.

Both children log into one run directory.  The launcher waits until the
autopilot reports it is flying the plant (it touches ``ready-<name>`` in
the run directory), prints how to connect, and then supervises: Ctrl-C or
SIGTERM stops both children cleanly; if either child dies the other is
stopped and the user is told which one died and why.  SIGHUP (the terminal
closed) stops them like Ctrl-C; a launcher killed outright (SIGKILL) takes
its children with it (:mod:`gcs_tools.lifeline`, armed by ``quadsitl plant`` and
``quadsitl autopilot``, the commands it starts them with).

``--instances N`` starts N such vehicles, instance ``I+k`` (``I`` from
``--instance``, default 0) with system id ``1+I+k`` and PX4 SITL's port
offsets: plant HIL port 4560+i; the autopilot sends to 127.0.0.1:14550 from
18570+i (every vehicle on the one QGroundControl port, told apart by system
id) and to 127.0.0.1:14540+i from 14580+i (one API port per vehicle).  Each
vehicle logs into ``RUN_DIR/vehicle<id>``; one summary lists them all.  As in
PX4's multi-vehicle SITL (``sitl_multiple_run.sh`` spawns vehicle N at 3·N m
along its world's y axis, north in Gazebo's ENU), the k-th vehicle of a
launch starts :data:`SPACING_M` · k metres north of the first one's home.  The
ports are checked before anything starts, so a second ``quadsitl up`` on the
same instances fails at once with the port it needs.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import UserError

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 300.0      # first start designs the gain schedule (cached afterwards)
SPACING_M = 3.0              # between the vehicles of one launch, north (PX4 SITL's 3 m)


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    log_file: object = field(default=None, repr=False)

    def start(self, env: dict) -> None:
        self.log_file = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.argv, stdout=self.log_file, stderr=subprocess.STDOUT,
                                     env=env, start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> None:
        stop_all([self], timeout)

    def last_lines(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in lines[-n:])


# Instance 10's API port would be 14550 (the GCS port); from 40 on, API ports 14540+i
# meet the autopilots' own local ports 14580+i.
MAX_INSTANCE = 39
GCS_PORT_INSTANCE = 10


def gcs_remote_port() -> int:
    """The port the vehicles' ground-station links send to: $QUADSITL_GCS_PORT (the
    autopilot reads the same variable), else 14550."""
    raw = os.environ.get("QUADSITL_GCS_PORT", "").strip()
    if not raw:
        return 14550
    try:
        port = int(raw)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise UserError(f"QUADSITL_GCS_PORT={raw!r}: a UDP port is 1..65535")
    return port


def instance_ports(instance: int) -> dict:
    """PX4 SITL's port conventions for instance i."""
    return {"hil": 4560 + instance, "gcs_remote": gcs_remote_port(),
            "gcs_local": 18570 + instance,
            "api_remote": 14540 + instance, "api_local": 14580 + instance}


def busy_ports(instances: list[int]) -> list[str]:
    """The UDP ports the vehicles bind that something else holds already."""
    import socket
    busy = []
    for i in instances:
        p = instance_ports(i)
        for label, port in (("plant", p["hil"]), ("autopilot GCS link", p["gcs_local"]),
                            ("autopilot API link", p["api_local"])):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                busy.append(f"{port} ({label} of instance {i})")
            finally:
                s.close()
    return busy


def spaced_home(k: int) -> tuple[float, float, float]:
    """The home of the k-th vehicle of a launch: :data:`SPACING_M` · k north of the default."""
    import math

    from sitl.plant import DEFAULT_HOME           # the plant's default --home

    from .telemetry import EARTH_RADIUS_M         # the same sphere as the plant's GPS
    lat, lon, alt = DEFAULT_HOME
    return lat + math.degrees(SPACING_M * k / EARTH_RADIUS_M), lon, alt


def vehicle_commands(args: argparse.Namespace, instance: int, run_dir: Path,
                     label: str = "", index: int = 0) -> list[Child]:
    # `quadsitl plant` / `quadsitl autopilot` (the same command lines as `python -m sitl` /
    # `python -m autopilot`): gcs_tools.cli is what makes a child end with its launcher
    cli = [sys.executable, "-m", "gcs_tools.cli"]
    plant = [*cli, "plant", "--instance", str(instance), "--seed", str(args.seed + instance),
             "--run-dir", str(run_dir)]
    if index:
        plant += ["--home", *(repr(v) for v in spaced_home(index))]
    if args.vehicle:
        plant += ["--vehicle", args.vehicle]
    if args.variant:
        plant += ["--variant", args.variant]
    if args.lockstep:
        plant.append("--lockstep")
    if args.speed is not None:
        plant += ["--speed", str(args.speed)]
    if args.initial_state:
        plant += ["--initial-state", args.initial_state]
    if args.duration is not None:
        plant += ["--duration", str(args.duration)]
    autopilot = [*cli, "autopilot", "--instance", str(instance),
                 "--estimator", args.estimator, "--run-dir", str(run_dir),
                 "--ready-file", str(run_dir / "ready-autopilot")]
    if args.design_vehicle or args.vehicle:
        autopilot += ["--design-vehicle", args.design_vehicle or args.vehicle]
    if args.initial_state:
        autopilot.append("--start-airborne")
    if getattr(args, "spin_us", None) is not None:
        plant += ["--spin-us", str(args.spin_us)]
        autopilot += ["--spin-us", str(args.spin_us)]
    autopilot += list(args.autopilot_arg or [])
    suffix = f" {label}" if label else ""
    return [Child("plant" + suffix, plant, run_dir / "plant.log"),
            Child("autopilot" + suffix, autopilot, run_dir / "autopilot.log")]


def connect_text(instances: list[int], run_dirs: dict | None = None, clock: str = "") -> str:
    """How to reach every vehicle: one summary for all of them."""
    run_dirs = run_dirs or {}
    n = len(instances)
    ids = [i + 1 for i in instances]
    gcs = instance_ports(instances[0])["gcs_remote"]
    which = (f"system id {ids[0]}" if n == 1 else
             f"all {n} vehicles, system ids {ids[0]}..{ids[-1]}")
    head = f"quadsitl is up: {n} vehicle{'s' if n > 1 else ''}" + (f" ({clock})" if clock else "")
    lines = [head + ". Connect with:",
             f"  QGroundControl, MAVProxy: listen on udp 127.0.0.1:{gcs} ({which})",
             f"      mavproxy.py --master=udpin:127.0.0.1:{gcs}"]
    lines.append("  one vehicle each on its API port: MAVSDK udpin://0.0.0.0:PORT, pymavlink "
                 "mavutil.mavlink_connection('udpin:127.0.0.1:PORT'), quadsitl tools "
                 "--connect udpin:127.0.0.1:PORT")
    lines.append(f"    {'vehicle':<8} {'system id':<10} {'API PORT':<9} {'plant HIL':<10} logs")
    for i in instances:
        p = instance_ports(i)
        lines.append(f"    {i + 1:<8} {i + 1:<10} {p['api_remote']:<9} {p['hil']:<10} "
                     f"{run_dirs.get(i, '')}")
    lines.append("Ctrl-C stops everything.")
    return "\n".join(lines)


def ready_notices(child: Child) -> list[str]:
    """The notices an autopilot wrote into its ready file (one a line)."""
    path = Path(child.argv[child.argv.index("--ready-file") + 1])
    try:
        return [line for line in path.read_text().splitlines() if line.strip()]
    except OSError:
        return []


def user_error_line(child: Child) -> str | None:
    """The user error (``quadsitl <command>: ...`` to the end of the log, exit status 2)
    a child printed, if it did."""
    try:
        lines = child.log_path.read_text(errors="replace").splitlines()
    except OSError:
        return None
    starts = [k for k, line in enumerate(lines) if line.startswith("quadsitl ")]
    return "\n".join(lines[starts[-1]:]).rstrip() if starts else None


def spin_window_us(lockstep: bool, spin_us: float | None, instances: int,
                   cpus: int) -> float | None:
    """The ``--spin-us`` to pass on (None: the processes' own default).

    With more lockstep processes than CPUs, polling is off: a process polling for
    its partner would only take the CPU the partner needs (3 pairs on 2 CPUs, 20
    simulated s: 14.8 s wall polling, 10.3 s blocking).
    """
    if spin_us is None and lockstep and 2 * instances > cpus:
        return 0.0
    return spin_us


# Ctrl-C: the children get time to close their logs.  SIGTERM and SIGHUP (a closed
# terminal, a service manager) promise no process and no bound port after 2 s: a shorter
# grace, then SIGKILL, which needs no CPU time of a busy machine.
STOP_GRACE_S = {signal.SIGINT: 10.0, signal.SIGTERM: 1.2, signal.SIGHUP: 1.2}


def stop_all(children: list[Child], grace_s: float) -> None:
    """SIGTERM to every child at once, then SIGKILL to any still running after ``grace_s``."""
    for c in children:
        if c.alive():
            c.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for c in children:
        if c.proc is not None:
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()
        if c.log_file:
            c.log_file.close()
            c.log_file = None


def _cmd_up(args: argparse.Namespace) -> int:
    if args.instances < 1:
        raise UserError(f"--instances {args.instances}: at least one vehicle")
    if args.spin_us is not None and not 0 <= args.spin_us <= 1e6:
        raise UserError(f"--spin-us must be 0 to 1e6 microseconds, got {args.spin_us!r}")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
        else os.cpu_count() or 1
    args.spin_us = spin_window_us(args.lockstep, args.spin_us, args.instances, cpus)
    instances = [args.instance + k for k in range(args.instances)]
    if instances[0] < 0 or instances[-1] > MAX_INSTANCE or GCS_PORT_INSTANCE in instances:
        raise UserError(f"instances {instances[0]}..{instances[-1]}: PX4's port layout allows "
                        f"0..{MAX_INSTANCE} except {GCS_PORT_INSTANCE} (whose API port, 14550, "
                        "is the ground-station port)")
    busy = busy_ports(instances)
    if busy:
        raise UserError(f"UDP port {busy[0]} is in use (another quadsitl or PX4 SITL running? "
                        "--instance N picks other ports)")
    run_root = Path(args.run_dir) if args.run_dir else \
        Path("runs") / time.strftime("up-%Y%m%d-%H%M%S")
    from .lifeline import child_env
    env = child_env(os.environ)          # the children die with this process
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    repo_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = repo_root + os.pathsep + env.get("PYTHONPATH", "")
    children: list[Child] = []
    stopping = {"signal": None}

    def on_signal(signum, _frame):
        stopping["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)      # the terminal closed: as Ctrl-C
    run_dirs = {}
    try:
        for i in instances:
            run_dir = run_root / f"vehicle{i + 1}" if len(instances) > 1 else run_root
            run_dir.mkdir(parents=True, exist_ok=True)
            run_dirs[i] = run_dir
            for child in vehicle_commands(args, i, run_dir,
                                          str(i + 1) if len(instances) > 1 else "",
                                          index=i - instances[0]):
                child.start(env)
                children.append(child)
        print(f"starting {len(instances)} vehicle(s); logs in {run_root}", flush=True)
        autopilots = [c for c in children if c.name.startswith("autopilot")]
        plants = [c for c in children if c.name.startswith("plant")]
        partner = {id(a): b for x, y in zip(plants, autopilots) for a, b in ((x, y), (y, x))}

        def all_ready() -> bool:
            return all(Path(c.argv[c.argv.index("--ready-file") + 1]).exists()
                       for c in autopilots)

        clock = "lockstep" if args.lockstep else (f"speed x{args.speed:g}" if args.speed
                                                  else "real time")
        deadline = time.monotonic() + READY_TIMEOUT_S
        announced = False
        while not stopping["signal"]:
            if not announced and all_ready():
                print(connect_text(instances, run_dirs, clock), flush=True)
                announced = True
                for c in autopilots:          # what the autopilot wants the user to know
                    for line in ready_notices(c):
                        print(f"{c.name}: WARNING: {line}", flush=True)
            for c in children:
                if c.alive():
                    continue
                code = c.proc.returncode
                if code == 0 and args.duration is not None and (
                        c in plants or not partner[id(c)].alive()):
                    continue           # this vehicle finished its --duration run
                said = user_error_line(c) if code == 2 else None
                if said:                   # the child refused what the user gave it
                    raise UserError(f"{said.removeprefix('quadsitl ')} (nothing is running)")
                raise UserError(f"the {c.name} process died (exit code {code}); its log "
                                f"{c.log_path} ends with:\n{c.last_lines()}")
            if args.duration is not None and not any(p.alive() for p in plants):
                print(f"finished the --duration {args.duration:g} s run"
                      + (f" of {len(plants)} vehicles" if len(plants) > 1 else ""), flush=True)
                return 0
            if not announced and time.monotonic() > deadline:
                raise UserError(f"the vehicle was not ready within {READY_TIMEOUT_S:.0f} s; "
                                f"see the logs in {run_root}")
            time.sleep(0.1)
        print("stopping", flush=True)
        return 0
    finally:
        stop_all(list(reversed(children)), STOP_GRACE_S.get(stopping["signal"], 10.0))


def register(sub) -> None:
    p = sub.add_parser("up", help="start plant and autopilot and print how to connect",
                       description="Start the simulated vehicle (plant) and its flight "
                                   "controller as two processes. Real time by default.")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle file (default: the paper's)")
    p.add_argument("--design-vehicle", metavar="FILE",
                   help="vehicle file the controller is designed on (default: --vehicle)")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"))
    p.add_argument("--lockstep", action="store_true",
                   help="lockstep: the plant waits for the autopilot each frame (as fast as "
                        "both go, or paced by --speed)")
    p.add_argument("--speed", type=float, default=None, metavar="F",
                   help="speed factor against the wall clock (real time: 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="first instance number (ports and system id offset)")
    p.add_argument("--instances", type=int, default=1, metavar="N",
                   help="number of vehicles: system ids 1+I .. N+I, each with its own plant "
                        "and autopilot and PX4's port offsets (default 1)")
    p.add_argument("--estimator", choices=("ekf", "truth"), default="ekf")
    p.add_argument("--initial-state", metavar="FILE",
                   help="start in the air (YAML, see quadsitl plant --help)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds")
    p.add_argument("--run-dir", metavar="DIR", help="where the logs go (default runs/up-<time>)")
    p.add_argument("--spin-us", type=float, default=None, metavar="US",
                   help="lockstep: how long plant and autopilot poll for each other's "
                        "datagram before blocking (default: 2000 plant, 1000 autopilot with "
                        "two or more CPUs; 0 always blocks and leaves the CPUs idle between "
                        "datagrams, at about half the speed)")
    p.add_argument("--autopilot-arg", action="append", metavar="ARG",
                   help="extra argument passed to the autopilot (repeatable)")
    p.set_defaults(func=_cmd_up)
