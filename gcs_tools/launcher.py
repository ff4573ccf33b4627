"""``quadsitl up``: start the plant and the autopilot as two processes, and watch them.

Both children log into one run directory.  The launcher waits until the
autopilot reports it is flying the plant (it touches ``ready-<name>`` in
the run directory), prints how to connect, and then supervises: Ctrl-C or
SIGTERM stops both children cleanly; if either child dies the other is
stopped and the user is told which one died and why.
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

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 300.0      # first start designs the gain schedule (cached afterwards)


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
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.log_file:
            self.log_file.close()

    def last_lines(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in lines[-n:])


def instance_ports(instance: int) -> dict:
    """PX4 SITL's port conventions for instance i."""
    return {"hil": 4560 + instance, "gcs_remote": 14550, "gcs_local": 18570 + instance,
            "api_remote": 14540 + instance, "api_local": 14580 + instance}


def vehicle_commands(args: argparse.Namespace, instance: int, run_dir: Path) -> list[Child]:
    py = sys.executable
    plant = [py, "-m", "sitl", "--instance", str(instance), "--seed", str(args.seed + instance),
             "--run-dir", str(run_dir)]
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
    autopilot = [py, "-m", "autopilot", "--instance", str(instance),
                 "--estimator", args.estimator, "--run-dir", str(run_dir),
                 "--ready-file", str(run_dir / "ready-autopilot")]
    if args.design_vehicle or args.vehicle:
        autopilot += ["--design-vehicle", args.design_vehicle or args.vehicle]
    if args.initial_state:
        autopilot.append("--start-airborne")
    autopilot += list(args.autopilot_arg or [])
    return [Child("plant", plant, run_dir / "plant.log"),
            Child("autopilot", autopilot, run_dir / "autopilot.log")]


def connect_text(instances: list[int]) -> str:
    lines = ["quadsitl is up. Connect with:"]
    for i in instances:
        p = instance_ports(i)
        lines.append(f"  vehicle {i + 1} (system id {i + 1}):")
        lines.append(f"    QGroundControl / MAVProxy  listen on udp 127.0.0.1:{p['gcs_remote']} "
                     f"(mavproxy.py --master=udpin:127.0.0.1:{p['gcs_remote']})")
        lines.append(f"    MAVSDK                     udpin://0.0.0.0:{p['api_remote']}")
        lines.append(f"    pymavlink                  mavutil.mavlink_connection("
                     f"'udpin:127.0.0.1:{p['api_remote']}')")
    lines.append("Ctrl-C stops everything.")
    return "\n".join(lines)


def _cmd_up(args: argparse.Namespace) -> int:
    from gcs_tools.cli import UserError
    run_root = Path(args.run_dir) if args.run_dir else \
        Path("runs") / time.strftime("up-%Y%m%d-%H%M%S")
    instances = [args.instance + k for k in range(args.instances)]
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    repo_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = repo_root + os.pathsep + env.get("PYTHONPATH", "")
    children: list[Child] = []
    stopping = {"signal": None}

    def on_signal(signum, _frame):
        stopping["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        for i in instances:
            run_dir = run_root / f"vehicle{i + 1}" if len(instances) > 1 else run_root
            run_dir.mkdir(parents=True, exist_ok=True)
            for child in vehicle_commands(args, i, run_dir):
                child.start(env)
                children.append(child)
        print(f"starting {len(instances)} vehicle(s); logs in {run_root}", flush=True)
        ready = [c for c in children if c.name == "autopilot"]
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not all(Path(c.argv[c.argv.index('--ready-file') + 1]).exists() for c in ready):
            dead = [c for c in children if not c.alive()]
            if dead or stopping["signal"] or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        else:
            print(connect_text(instances), flush=True)
        while not stopping["signal"]:
            dead = [c for c in children if not c.alive()]
            if dead:
                c = dead[0]
                code = c.proc.returncode
                if code == 0 and args.duration is not None:
                    print(f"{c.name} finished its --duration run", flush=True)
                    return 0
                raise UserError(f"the {c.name} process died (exit code {code}); its log "
                                f"{c.log_path} ends with:\n{c.last_lines()}")
            if time.monotonic() > deadline and not all(
                    Path(c.argv[c.argv.index('--ready-file') + 1]).exists() for c in ready):
                raise UserError(f"the vehicle was not ready within {READY_TIMEOUT_S:.0f} s; "
                                f"see the logs in {run_root}")
            time.sleep(0.1)
        print("stopping", flush=True)
        return 0
    finally:
        for c in reversed(children):
            c.stop()


def register(sub) -> None:
    p = sub.add_parser("up", help="start plant and autopilot and print how to connect",
                       description="Start the simulated vehicle (plant) and its flight "
                                   "controller as two processes. Real time by default.")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle file (default: the paper's)")
    p.add_argument("--design-vehicle", metavar="FILE",
                   help="vehicle file the controller is designed on (default: --vehicle)")
    p.add_argument("--variant", choices=("extended", "no_gyro", "simple_thrust"))
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true",
                       help="lockstep: the plant waits for the autopilot each frame")
    clock.add_argument("--speed", type=float, default=None, metavar="F",
                       help="speed factor against the wall clock")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="first instance number (ports and system id offset)")
    p.add_argument("--instances", type=int, default=1, metavar="N", help="number of vehicles")
    p.add_argument("--estimator", choices=("ekf", "truth"), default="ekf")
    p.add_argument("--initial-state", metavar="FILE",
                   help="start in the air (YAML, see quadsitl plant --help)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds")
    p.add_argument("--run-dir", metavar="DIR", help="where the logs go (default runs/up-<time>)")
    p.add_argument("--autopilot-arg", action="append", metavar="ARG",
                   help="extra argument passed to the autopilot (repeatable)")
    p.set_defaults(func=_cmd_up)
