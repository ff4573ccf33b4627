"""Every README example a user would paste, run as the user would run it.

README.md marks each runnable fenced block with ``<!-- readme-test: NAME -->`` (run by the
check NAME below) or ``<!-- readme-test: skip — REASON -->`` (see ``readme_blocks``).  A
block without a marker, a marker without a check and a check whose block is gone all fail
``test_every_runnable_block_has_a_check``.

How the blocks run:

- **As written, on instance 0.**  The README's examples use instance 0's ports (API
  14540, ground station 14550), so the blocks run verbatim, with no port rewriting,
  against a vehicle started by this module as ``quadsitl up --lockstep`` (EKF, the
  default) on instance 0.  If something on this machine holds those ports (a running
  ``quadsitl up``, PX4 SITL, an open QGroundControl) the module is skipped and says which
  port; nothing else is touched.
- **In one working directory**, in README order, as a user following the README would:
  the Run-directory snippet reads the ``runs/hover20`` that the hover example wrote.
  Files a block expects the user to have (``mission.plan``, ``survey.plan``) are copied
  there from ``fixtures/`` first.
- **One shared vehicle.**  It is started when the first block needs it and stopped for
  the blocks that start their own ``quadsitl up`` on instance 0; a block that fails
  leaves it to be restarted, so one failure does not cascade.
- ``python`` blocks run as a script with this interpreter; ``sh`` blocks with
  ``bash -e -o pipefail``, with this interpreter's ``bin`` first on PATH (``python``,
  ``quadsitl``, ``mavproxy.py``).
- Long-running commands (``quadsitl up``, ``monitor``, ``joystick``, ``mavproxy.py``) run
  until they show they started, then get what ends them for a user: Ctrl-C (SIGINT),
  Ctrl-D (end of input) for MAVProxy, Ctrl-C typed on the joystick's terminal; each
  must then exit with its normal status (0; MAVProxy 1.8 always quits with 1).

Each check asserts the exit status and what the block is for: printed results
(COMMAND_ACK names, altitudes), files written, and, for flights, the autopilot's own log
of the same moments (armed, took off, landed, disarmed, no failsafe).
"""

from __future__ import annotations

import os
import pty
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from readme_blocks import README, Block, command_lines, readme_blocks
from gcs_tools.testing import hold_instances, port_free

FIXTURES = Path(__file__).parent / "fixtures"
BIN = Path(sys.executable).parent
INSTANCE0_PORTS = {4560: "plant HIL", 14580: "autopilot API link", 18570: "autopilot GCS link",
                   14540: "API port (MAVSDK, pymavlink)", 14550: "ground-station port"}
# quadsitl up's own bound on getting ready (launcher.READY_TIMEOUT_S: the first start
# compiles the numba kernels and designs the gain schedule)
UP_TIMEOUT_S = 300.0
# A README flight is 20-40 s simulated.  Lockstep runs at 8-13x real time with the EKF on
# an idle 2-core machine and was measured at 1.2x with load 9 on it; 240 s covers the
# slowest flight at 1x with a margin of 6.
FLIGHT_TIMEOUT_S = 240.0
# A short command (parameters, mission transfer) answers within a few seconds; the bound
# covers the tools' own --wait of 30 s (no vehicle heard) with a margin of 4.
COMMAND_TIMEOUT_S = 120.0


# ---------------------------------------------------------------- processes and logs

def user_env() -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PATH=str(BIN) + os.pathsep + os.environ.get("PATH", ""))
    env.pop("PYTHONPATH", None)       # what `pip install .` gives: no checkout on the path
    env.pop("QUADSITL_GCS_PORT", None)  # a user's shell: the vehicle talks to 14550
    return env


class Background:
    """One command in the background, its output collected, ended by its pid."""

    def __init__(self, argv, cwd: Path, out_path: Path, stdin=subprocess.DEVNULL):
        self.out_path = out_path
        self.out = open(out_path, "w")
        self.proc = subprocess.Popen(argv, cwd=cwd, env=user_env(), stdout=self.out,
                                     stderr=subprocess.STDOUT, stdin=stdin, text=True)

    def text(self) -> str:
        return self.out_path.read_text(errors="replace")

    def wait_for(self, needle: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while needle not in self.text():
            assert self.proc.poll() is None, f"exited {self.proc.returncode}:\n{self.text()}"
            assert time.monotonic() < deadline, f"no {needle!r} in {timeout:.0f} s:\n" \
                                                f"{self.text()}"
            time.sleep(0.1)
        return self.text()

    def interrupt(self, timeout: float = 30.0) -> int:
        """Ctrl-C, as a user stops it; the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill()
                raise AssertionError(f"did not stop within {timeout:.0f} s of SIGINT")
        self.out.close()
        return self.proc.returncode

    def kill(self) -> None:
        """End it whatever it is doing: SIGINT first, since a ``quadsitl up`` killed
        outright may leave its plant and autopilot running."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.out.close()


class Vehicle:
    """``quadsitl up --lockstep`` on instance 0, and its autopilot's log."""

    def __init__(self, cwd: Path, run_dir: Path):
        self.run_dir = run_dir
        self.up = Background([str(BIN / "quadsitl"), "up", "--lockstep", "--run-dir",
                              str(run_dir)], cwd, run_dir.parent / f"{run_dir.name}.out")
        self.up.wait_for("Ctrl-C stops everything.", UP_TIMEOUT_S)

    @property
    def log(self) -> Path:
        return self.run_dir / "autopilot.log"

    def mark(self) -> int:
        return self.log.stat().st_size

    def since(self, mark: int) -> str:
        with open(self.log, "rb") as f:
            f.seek(mark)
            return f.read().decode(errors="replace")

    def wait_log(self, mark: int, needle: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while needle not in self.since(mark):
            assert self.up.proc.poll() is None, "quadsitl up died:\n" + self.up.text()
            assert time.monotonic() < deadline, \
                f"autopilot did not log {needle!r} in {timeout:.0f} s:\n{self.since(mark)}"
            time.sleep(0.1)
        return self.since(mark)

    def stop(self) -> None:
        code = self.up.interrupt()
        assert code == 0, self.up.text()


class Session:
    """The user's working directory and the shared vehicle."""

    def __init__(self, cwd: Path):
        self.cwd = cwd
        self.vehicle: Vehicle | None = None
        self.runs = 0
        # where the shared vehicle's log stood when the last ground station (a client
        # that sends HEARTBEATs: MAVProxy, MAVSDK, the quadsitl tools) left it
        self.gcs_left_at: int | None = None

    def need_vehicle(self) -> Vehicle:
        if self.vehicle is None:
            self.runs += 1
            self.vehicle = Vehicle(self.cwd, self.cwd.parent / f"vehicle{self.runs}")
            self.gcs_left_at = None
        return self.vehicle

    def gcs_left(self) -> None:
        """A block that was a ground station has ended."""
        if self.vehicle is not None:
            self.gcs_left_at = self.vehicle.mark()

    def free_instance0(self) -> None:
        if self.vehicle is not None:
            vehicle, self.vehicle = self.vehicle, None
            vehicle.stop()

    def drop_vehicle(self) -> None:
        """After a failed block: the next block gets a fresh vehicle."""
        if self.vehicle is not None:
            vehicle, self.vehicle = self.vehicle, None
            vehicle.up.kill()

    def run_sh(self, text: str, timeout: float) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", "-e", "-o", "pipefail", "-c", text], cwd=self.cwd,
                              env=user_env(), capture_output=True, text=True,
                              timeout=timeout)

    def run_python(self, name: str, text: str, timeout: float) -> subprocess.CompletedProcess:
        # "readme_block_" so that no snippet shadows a module it imports (grpc.py would)
        script = self.cwd / f"readme_block_{name.replace('-', '_')}.py"
        script.write_text(text)
        try:
            return subprocess.run([sys.executable, script.name], cwd=self.cwd,
                                  env=user_env(), capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired as e:
            raise AssertionError(f"{script.name} still running after {timeout:.0f} s\n"
                                 f"--- stdout\n{e.stdout}\n--- stderr\n{e.stderr}") from None


def ok(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, \
        f"exit status {result.returncode}\n--- stdout\n{result.stdout}\n--- stderr\n" \
        f"{result.stderr}"
    return result.stdout


def assert_flight(vehicle: Vehicle, mark: int, *modes: str) -> str:
    """The autopilot logged a whole flight since ``mark``: armed, the modes given, landed,
    disarmed, and no failsafe."""
    log = vehicle.wait_log(mark, "Disarmed", 60.0)
    for needle in ("Armed", *[f"Mode: {m}" for m in modes], "Landed"):
        assert needle in log, f"no {needle!r} in the autopilot's log:\n{log}"
    assert "Failsafe" not in log, f"a failsafe acted during the flight:\n{log}"
    # After the disarm the rotors spin down and arming is refused while they turn; the
    # readiness the next block waits for (SYS_STATUS's pre-arm bit, HEARTBEAT STANDBY)
    # is the Commander's pre-arm checks, so it says "not ready" until they stop.
    return log


# ---------------------------------------------------------------- the checks, by name

def check_quickstart_up(s: Session, block: Block) -> None:
    install = "python -m pip install . && "
    assert block.text.startswith(install), block.text
    command = block.text[len(install):].strip()
    assert command == "quadsitl up", command
    # the install is what CI runs before the suite; here the command after it runs:
    # real time, as a user starts it, until it says how to connect, then Ctrl-C
    s.free_instance0()
    up = Background(["bash", "-c", "exec " + command], s.cwd, s.cwd.parent / "quickstart.out")
    try:
        text = up.wait_for("Ctrl-C stops everything.", UP_TIMEOUT_S)
    except AssertionError:
        up.kill()
        raise
    # the ports the Connect section's examples use are the ones it prints
    assert "mavproxy.py --master=udpin:127.0.0.1:14550" in text, text
    assert re.search(r"^\s+1\s+1\s+14540\s+4560\s", text, re.M), text
    assert up.interrupt() == 0, up.text()
    assert up.text().rstrip().endswith("stopping"), up.text()


def check_hover20(s: Session, block: Block) -> None:
    s.free_instance0()
    out = ok(s.run_sh(block.text, UP_TIMEOUT_S + 120.0))
    assert "finished the --duration 6 s run" in out, out
    run = s.cwd / "runs" / "hover20"
    pngs = {p.name for p in (run / "plots").glob("*.png")}
    assert {"attitude.png", "position.png", "rotors.png"} <= pngs, pngs
    assert (run / "truth.npy").is_file() and (run / "control.npy").is_file()


def check_run_logs(s: Session, block: Block) -> None:
    if not (s.cwd / "runs" / "hover20" / "truth.npy").exists():
        check_hover20(s, block_named("hover20"))
    # the harness prints what the snippet loaded
    probe = ('\nprint(len(truth), truth["t_s"][-1], float(abs(truth["p_e_m"]).max()), '
             'len(ctl), len(ctl.dtype.names))\n')
    out = ok(s.run_python("run-logs", block.text + probe, COMMAND_TIMEOUT_S))
    rows, t_end, p_e_max, ctl_rows, ctl_cols = out.split()
    # 6 simulated seconds at the 50 Hz truth log and the 250 Hz control log; the last row
    # is within one log period (0.02 s) of the end
    # (1e-6 s: the row times are sums of 0.02 s steps, off by far less than that)
    assert 6.0 - 0.02 - 1e-6 <= float(t_end) <= 6.0 + 1e-6, out
    assert int(rows) >= 6 * 50 - 1 and int(ctl_rows) >= 6 * 250 - 1, out
    assert float(p_e_max) < 1.0 and int(ctl_cols) > 10, out   # hovered near the spot


def check_mavproxy(s: Session, block: Block) -> None:
    vehicle = s.need_vehicle()
    argv = block.text.strip()
    assert argv.startswith("mavproxy.py "), argv
    mav = Background(["bash", "-c", "exec " + argv], s.cwd, s.cwd.parent / "mavproxy.out",
                     stdin=subprocess.PIPE)
    try:
        mav.wait_for("online system 1", 60.0)
        mav.wait_for("Mode LOITER", 30.0)          # it reads PX4's mode layout
        mav.wait_for("Received ", 60.0)            # ... and fetched the parameters
        mav.proc.stdin.write("param show MIS_TAKEOFF_ALT\n")
        mav.proc.stdin.flush()
        mav.wait_for("MIS_TAKEOFF_ALT ", 30.0)
        mav.proc.stdin.close()                     # Ctrl-D: how the README says to leave
        code = mav.proc.wait(30.0)
    finally:
        mav.kill()
        s.gcs_left()
    # MAVProxy 1.8 ends every normal quit with sys.exit(1), after unloading its modules
    assert code == 1 and "Unloading module link" in mav.text(), (code, mav.text())
    assert re.search(r"Received (\d+) parameters", mav.text()), mav.text()
    assert re.search(r"MIS_TAKEOFF_ALT\s+\d", mav.text()), mav.text()
    assert vehicle.up.proc.poll() is None


def flight_snippet(s: Session, block: Block, sends_heartbeats: bool) -> tuple[str, str]:
    vehicle = s.need_vehicle()
    if not sends_heartbeats and s.gcs_left_at is not None:
        # A script that sends no HEARTBEAT, run after a ground station left: first let the
        # vehicle notice that one left (COM_DL_LOSS_T, 10 s of wall clock by default), so
        # the flight below always meets that state and not, by the machine's speed,
        # sometimes before it and sometimes during it.
        vehicle.wait_log(s.gcs_left_at, "Ground station link lost", 10.0 + 30.0)
    mark = vehicle.mark()
    try:
        out = ok(s.run_python(block.name, block.text, FLIGHT_TIMEOUT_S))
    finally:
        if sends_heartbeats:
            s.gcs_left()
    log = assert_flight(vehicle, mark, "takeoff", "land")
    return out, log


def check_mavsdk(s: Session, block: Block) -> None:
    out, _ = flight_snippet(s, block, sends_heartbeats=True)
    lines = out.splitlines()
    assert len(lines) == 2 and lines[1] == "landed", out
    m = re.fullmatch(r"in air at (\d+\.\d) m", lines[0])
    # the snippet breaks out above 4.5 m on the way to 5 m
    assert m and 4.5 <= float(m.group(1)) <= 5.5, out


def check_pymavlink(s: Session, block: Block) -> None:
    out, _ = flight_snippet(s, block, sends_heartbeats=False)
    assert out.splitlines() == ["1 LOITER", "MAV_RESULT_ACCEPTED", "MAV_RESULT_ACCEPTED",
                                "MAV_RESULT_ACCEPTED", "landed"], out


# the ground-tools block: one command per line, each with its own check

def gt_fly_mission(s: Session, command: str) -> None:
    shutil.copy(FIXTURES / "mission.plan", s.cwd / "mission.plan")
    vehicle = s.need_vehicle()
    mark = vehicle.mark()
    ok(s.run_sh(command, FLIGHT_TIMEOUT_S))
    assert_flight(vehicle, mark, "mission")


def gt_fly_hover(s: Session, command: str) -> None:
    vehicle = s.need_vehicle()
    mark = vehicle.mark()
    ok(s.run_sh(command, FLIGHT_TIMEOUT_S))
    # fly ends a flight without a mission as it ends one with: return (which lands)
    assert_flight(vehicle, mark, "takeoff", "return")


def gt_mission_upload(s: Session, command: str) -> None:
    shutil.copy(FIXTURES / "survey.plan", s.cwd / "survey.plan")
    s.need_vehicle()
    out = ok(s.run_sh(command, COMMAND_TIMEOUT_S))
    assert "mission: 6 item(s)" in out and "fence: 9 item(s)" in out \
        and "rally: 2" in out, out


def gt_mission_download(s: Session, command: str) -> None:
    from gcs_tools import planfile
    if not (s.cwd / "survey.plan").exists():
        gt_mission_upload(s, "quadsitl mission upload survey.plan")
    s.need_vehicle()
    ok(s.run_sh(command, COMMAND_TIMEOUT_S))
    got = planfile.read_plan_file(s.cwd / "backup.plan")
    assert got.same_content(planfile.read_plan_file(s.cwd / "survey.plan")), got


def gt_params_dump(s: Session, command: str) -> None:
    s.need_vehicle()
    out = ok(s.run_sh(command, COMMAND_TIMEOUT_S))
    name = command.split()[3]
    text = (s.cwd / name).read_text()
    wanted = "SIM_WIND_SPD" if "--component 25" in command else "MIS_TAKEOFF_ALT"
    assert re.search(rf"^\d+\s+\d+\s+{wanted}\s", text, re.M), text[:500]
    assert f"{name}: " in out and " parameters of system 1 " in out, out


def gt_params_load(s: Session, command: str) -> None:
    if not (s.cwd / "vehicle.params").exists():
        gt_params_dump(s, "quadsitl params dump vehicle.params")
    s.need_vehicle()
    out = ok(s.run_sh(command, COMMAND_TIMEOUT_S))
    # the file was just dumped from this vehicle: nothing differs
    assert re.search(r"vehicle\.params: 0 set, \d+ already equal", out), out


def gt_monitor(s: Session, command: str) -> None:
    s.need_vehicle()
    mon = Background(["bash", "-c", "exec " + command], s.cwd, s.cwd.parent / "monitor.out")
    try:
        # a whole screen: the vehicle, its mode and position, the link
        text = mon.wait_for("above home", 60.0)
        assert "quadsitl monitor - system 1" in text and re.search(r"^mode\s+hold", text, re.M)
        assert re.search(r"^link\s+\d", text, re.M), text
    except AssertionError:
        mon.kill()
        raise
    assert mon.interrupt() == 0, mon.text()


def gt_joystick(s: Session, command: str) -> None:
    s.need_vehicle()
    pid, fd = pty.fork()                 # it needs a terminal, as a user has
    if pid == 0:
        os.chdir(s.cwd)
        os.execvpe("bash", ["bash", "-c", "exec " + command], user_env())
    seen = b""
    try:
        deadline = time.monotonic() + 60.0
        while b"disarmed" not in seen:   # its status line: mode, arming, sticks
            assert time.monotonic() < deadline, seen.decode(errors="replace")
            if select.select([fd], [], [], 0.2)[0]:
                try:
                    seen += os.read(fd, 4096)
                except OSError:
                    break
        assert b"joystick: vehicle 1" in seen, seen
        os.write(fd, b"\x03")            # Ctrl-C on its terminal: centre the sticks, quit
        deadline = time.monotonic() + 30.0
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            assert time.monotonic() < deadline, "joystick did not quit on Ctrl-C"
            if select.select([fd], [], [], 0.2)[0]:
                try:
                    os.read(fd, 4096)
                except OSError:
                    pass
        pid = 0
        assert os.waitstatus_to_exitcode(status) == 0, seen
    finally:
        if pid:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        os.close(fd)


def gt_up_instances(s: Session, command: str) -> None:
    s.free_instance0()
    up = Background(["bash", "-c", "exec " + command], s.cwd, s.cwd.parent / "up3.out")
    try:
        text = up.wait_for("Ctrl-C stops everything.", UP_TIMEOUT_S)
    except AssertionError:
        up.kill()
        raise
    assert "quadsitl is up: 3 vehicles" in text and "system ids 1..3" in text, text
    for sysid, api in ((1, 14540), (2, 14541), (3, 14542)):
        assert re.search(rf"^\s+{sysid}\s+{sysid}\s+{api}\s", text, re.M), text
    assert up.interrupt() == 0, up.text()


GROUND_TOOLS = [
    (r"quadsitl fly mission\.plan", gt_fly_mission),
    (r"quadsitl fly --takeoff 3 --hover 10", gt_fly_hover),
    (r"quadsitl mission upload survey\.plan", gt_mission_upload),
    (r"quadsitl mission download backup\.plan", gt_mission_download),
    (r"quadsitl params dump \S+\.params( --component 25)?", gt_params_dump),
    (r"quadsitl params load vehicle\.params", gt_params_load),
    (r"quadsitl monitor", gt_monitor),
    (r"quadsitl joystick", gt_joystick),
    (r"quadsitl up --instances 3", gt_up_instances),
]


def ground_tool_check(command: str):
    for pattern, check in GROUND_TOOLS:
        if re.fullmatch(pattern, command):
            return check
    return None


CHECKS = {
    "quickstart-up": check_quickstart_up,
    "hover20": check_hover20,
    "mavproxy": check_mavproxy,
    "mavsdk-native": check_mavsdk,
    "mavsdk-grpc": check_mavsdk,
    "pymavlink": check_pymavlink,
    "ground-tools": None,                # per line, GROUND_TOOLS
    "run-logs": check_run_logs,
}

# Blocks that fail today for a reason another change fixes (remove the mark with it).
XFAIL: dict[str, str] = {}


# ---------------------------------------------------------------- collection

BLOCKS = readme_blocks()


def block_named(name: str) -> Block:
    return next(b for b in BLOCKS if b.name == name)


def cases():
    out = []
    for b in BLOCKS:
        if not b.runnable or b.name not in CHECKS:
            continue
        if b.name == "ground-tools":
            for line, command in command_lines(b):
                out.append((f"ground-tools:{command}", b, command, line))
        else:
            out.append((b.name, b, None, b.line))
    return [pytest.param(b, cmd, id=case_id,
                         marks=[pytest.mark.xfail(strict=True, reason=XFAIL[case_id])]
                         if case_id in XFAIL else [])
            for case_id, b, cmd, _line in out]


def test_every_runnable_block_has_a_check():
    problems = []
    names = set()
    for b in BLOCKS:
        if not b.runnable:
            continue
        where = f"README.md line {b.line} (```{b.lang})"
        if b.marker is None:
            problems.append(f"{where}: no <!-- readme-test: NAME --> or "
                            "<!-- readme-test: skip — REASON --> before it")
        elif b.skip_reason is not None:
            if not b.skip_reason:
                problems.append(f"{where}: a skip marker needs a reason")
        elif b.name not in CHECKS:
            problems.append(f"{where}: no check named {b.name!r} in {Path(__file__).name}")
        else:
            names.add(b.name)
        if b.name == "ground-tools":
            for line, command in command_lines(b):
                if ground_tool_check(command) is None:
                    problems.append(f"README.md line {line}: no check for {command!r} "
                                    "in GROUND_TOOLS")
    problems += [f"check {n!r} has no block in README.md" for n in set(CHECKS) - names]
    assert not problems, "\n".join(problems)


def test_both_mavsdk_packages_install_side_by_side():
    """The README shows both MAVSDK forms: the native binding (``mavsdk`` 4.x) and the gRPC
    API (``mavsdk-grpc``, imported as ``mavsdk_grpc``); the test extra installs both, so
    neither may shadow the other, and the gRPC wheel must carry the server it starts."""
    import importlib.metadata as md
    mavsdk = pytest.importorskip("mavsdk")
    mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
    from mavsdk.asyncio import Mavsdk  # noqa: F401  (the native form's entry point)
    assert int(md.version("mavsdk").split(".")[0]) >= 4
    assert Path(mavsdk.__file__).parent != Path(mavsdk_grpc.__file__).parent
    assert hasattr(mavsdk_grpc, "System") and not hasattr(mavsdk, "connect")
    server = Path(mavsdk_grpc.__file__).parent / "bin" / "mavsdk_server"
    assert server.is_file() and os.access(server, os.X_OK), server


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    # the README's commands use instances 0..2 (`quadsitl up --instances 3`): held for the
    # module, so that no lease-taking vehicle (another xdist worker's) starts there
    leases = hold_instances(0, 3)
    busy = [f"{p} ({what})" for p, what in INSTANCE0_PORTS.items() if not port_free(p)]
    if busy:
        for lease in leases:
            lease.release()
        pytest.skip("the README's examples use instance 0's ports, and this machine holds "
                    + ", ".join(busy))
    cwd = tmp_path_factory.mktemp("readme") / "user"
    cwd.mkdir()
    s = Session(cwd)
    try:
        yield s
    finally:
        if s.vehicle is not None:
            s.vehicle.up.kill()
        for lease in leases:
            lease.release()


@pytest.mark.slow
@pytest.mark.parametrize("block, command", cases())
def test_readme_block(session, block, command):
    try:
        if command is not None:
            check = ground_tool_check(command)
            assert check is not None, command
            try:
                check(session, command)
            finally:
                session.gcs_left()         # the quadsitl tools send HEARTBEATs
        else:
            CHECKS[block.name](session, block)
    except BaseException:
        session.drop_vehicle()
        raise
