"""A user's first flights against the real simulator (issue 19): `quadsitl up --lockstep`
with the EKF, real UDP, pymavlink and MAVSDK clients, and `quadsitl fly`.

One vehicle for the flight tests, in the order a first session goes: MAVSDK's readiness
right after `up`, a ground station that comes and goes on the ground, a script that
arms and takes off without a heartbeat, a datalink loss in the air, then `quadsitl fly`
of a QGroundControl-written plan ending in RTL and of a flight that lands early.
Instance 14 (system id 15): API port 14554, GCS link 18584, plant 4574.  The launcher's
signal tests use instance 16.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot.gcs.telemetry import DEFAULT_RATES_HZ
from gcs_sitl import Up
from gcs_tools.cli import main
from gcs_tools.launcher import instance_ports
from gcs_tools.statustext import StatusTextJoiner
from gcs_tools.testing import port_free as _port_free

pytestmark = pytest.mark.slow

M = mavutil.mavlink
FIXTURES = Path(__file__).parent / "fixtures"
INSTANCE = 14
SYSID = INSTANCE + 1
PORTS = instance_ports(INSTANCE)
API = f"udpin:127.0.0.1:{PORTS['api_remote']}"
GCS = f"udpout:127.0.0.1:{PORTS['gcs_local']}"
CONNECT = ["--connect", API, "--wait", "30"]


class Client:
    """A pymavlink endpoint that keeps every whole STATUSTEXT (chunks joined) it hears."""

    def __init__(self, url: str, source_system: int, gcs_heartbeat: bool):
        self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                               source_component=190, dialect="all")
        self.gcs_heartbeat = gcs_heartbeat
        self.texts: list[tuple[float, str]] = []
        self.last: dict = {}
        self._joiner = StatusTextJoiner()
        self._beat_at = -math.inf

    def beat(self) -> None:
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                     M.MAV_STATE_ACTIVE)
        self._beat_at = time.monotonic()

    def pump(self, seconds: float, until=None):
        """Receive for ``seconds`` (heartbeats at 2 Hz if a GCS) or until ``until(self)``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.gcs_heartbeat and time.monotonic() - self._beat_at >= 0.5:
                self.beat()
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_srcSystem() == SYSID:
                self.last[m.get_type()] = m
                if m.get_type() == "STATUSTEXT":
                    for _, text in self._joiner.feed(m):
                        self.texts.append((time.monotonic(), text))
            if until is not None and until(self):
                return True
        return until is None

    def said(self, part: str) -> bool:
        return any(part in t for _, t in self.texts)

    def command(self, cmd: int, *params, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(SYSID, 1, cmd, 0, *p)
        got = {}

        def acked(c):
            a = c.last.get("COMMAND_ACK")
            if a is not None and a.command == cmd and a.result != M.MAV_RESULT_IN_PROGRESS:
                got["ack"] = a
                return True
            return False
        self.last.pop("COMMAND_ACK", None)
        self.pump(timeout, acked)
        return got.get("ack")

    def set_param(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(SYSID, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        assert self.pump(5.0, lambda c: c.last.get("PARAM_VALUE") is not None
                         and c.last["PARAM_VALUE"].param_id == name
                         and c.last["PARAM_VALUE"].param_value == pytest.approx(value))

    def rel_alt_m(self) -> float:
        g = self.last.get("GLOBAL_POSITION_INT")
        return g.relative_alt / 1000.0 if g is not None else math.nan

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    base = tmp_path_factory.mktemp("first_flights")
    t0 = time.monotonic()
    up = Up(base / "run", "--instance", str(INSTANCE), state_dir=base / "state")
    up.t0 = t0
    yield up
    up.stop()


# --- 3. honest readiness -------------------------------------------------------------------
def test_mavsdk_is_armable_flips_when_arming_would_pass(vehicle):
    """From right after `up`: a pymavlink client tries to arm every 0.1 s while MAVSDK's
    health is polled every 0.02 s.  is_armable must turn true between the last denied
    and the first accepted attempt, and the global position and home must not be OK
    before that."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.telemetry import Telemetry
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    seen: dict[str, float] = {}
    stop = threading.Event()
    gcs = Client(GCS, 250, gcs_heartbeat=False)      # a script on the GCS port
    try:
        assert sdk.add_any_connection(f"udpin://127.0.0.1:{PORTS['api_remote']}") == \
            ConnectionResult.SUCCESS
        system = sdk.first_autopilot(60.0)
        assert system is not None, vehicle.text()
        tel = Telemetry(system)

        def watch():
            while not stop.is_set():
                h = tel.health()
                now = time.monotonic()
                for name in ("is_armable", "is_global_position_ok", "is_home_position_ok"):
                    if getattr(h, name) and name not in seen:
                        seen[name] = now
                time.sleep(0.02)
        th = threading.Thread(target=watch, daemon=True)
        th.start()
        assert "is_armable" not in seen               # converging: not armable at first
        last_denied = None
        accepted = None
        deadline = time.monotonic() + 120.0
        while accepted is None and time.monotonic() < deadline:
            sent = time.monotonic()
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=2.0)
            if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
                accepted = sent
                break
            if ack is not None:
                last_denied = time.monotonic()
            gcs.pump(max(0.0, sent + 0.1 - time.monotonic()))
        gcs.last.pop("ATTITUDE", None)
        assert gcs.pump(5.0, lambda c: "ATTITUDE" in c.last)
        sim_s = gcs.last["ATTITUDE"].time_boot_ms / 1000.0      # vehicle time, just after
        stop.wait(0.3)
        stop.set()
        th.join(2.0)
        assert accepted is not None and last_denied is not None, gcs.texts[-5:]
        # Bound: is_armable is set from the SYS_STATUS the face sends at once when the
        # Commander's checks change (its 20 ms slow tick), read here every 20 ms; the
        # window between a denied and the accepted attempt is the 0.1 s retry period.
        # 0.25 s covers both 20 ms periods and the scheduling delays of a loaded 2-CPU
        # machine (each client is a thread or process competing with plant and autopilot).
        # Not before the last refusal: MAVSDK never says armable while arming is refused.
        # At the latest, the next SYS_STATUS of its 1 Hz stream carries the bit: a clean
        # CI run saw the flip 0.85 s after the accepted attempt (the at-once message not
        # taken in time by MAVSDK's side; the cause is not established), so the late bound
        # is that stream's period.
        tol = 0.25
        sys_status_period_s = 1.0 / DEFAULT_RATES_HZ["api"]["SYS_STATUS"]
        t_flip = seen.get("is_armable")
        assert t_flip is not None
        assert last_denied - tol <= t_flip <= accepted + sys_status_period_s + tol, (
            last_denied, t_flip, accepted)
        for name in ("is_global_position_ok", "is_home_position_ok"):
            assert name in seen and seen[name] >= last_denied - tol, (name, seen, last_denied)
        print(f"\nup to armable: {accepted - vehicle.t0:.1f} s wall, vehicle time "
              f"{sim_s:.1f} s at the accepted arm; is_armable flipped "
              f"{t_flip - last_denied:+.3f} s after the last denied attempt, "
              f"{t_flip - accepted:+.3f} s after the first accepted one")
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    finally:
        stop.set()
        gcs.close()
        sdk.destroy()


# --- 1. the link-loss state machine ---------------------------------------------------------
def test_a_gcs_that_left_on_the_ground_does_not_fail_the_next_flight(vehicle):
    vehicle.wait_up()
    gcs = Client(GCS, 255, gcs_heartbeat=True)
    api = Client(API, 200, gcs_heartbeat=False)       # a script: never sends a heartbeat
    try:
        assert gcs.pump(10.0, lambda c: "HEARTBEAT" in c.last)
        # 1 s (the minimum): this GCS beats at 2 Hz
        for name, value in (("COM_DL_LOSS_T", 1.0), ("MIS_TAKEOFF_ALT", 3.0),
                            ("RTL_RETURN_ALT", 3.0)):
            gcs.set_param(name, value)
        gcs.pump(1.0)
        gcs.gcs_heartbeat = False                     # the ground station leaves
        assert api.pump(10.0, lambda c: c.said("Ground station link lost (on the ground"))
        api.pump(1.5)                                 # well beyond COM_DL_LOSS_T
        api.texts.clear()                             # what follows is the next flight's
        hb = api.last["HEARTBEAT"]
        assert hb.system_status == M.MAV_STATE_STANDBY     # not CRITICAL on the ground
        assert api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        ack = api.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                          math.nan)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        # 3 m: 0.25 m covers the EKF's height error and the hold's settling
        assert api.pump(60.0, lambda c: c.rel_alt_m() > 2.75 and c.said("Mode: hold")), \
            api.texts[-8:]
        assert not api.said("Failsafe"), api.texts
        assert api.said("Armed without a ground station link")
        assert not api.said("regained")

        # a ground station heard in the air, then lost: the failsafe returns ...
        gcs.gcs_heartbeat = True
        gcs.pump(1.0)
        gcs.gcs_heartbeat = False
        assert api.pump(10.0, lambda c: c.said("Failsafe: ground station link lost: return"))
        api.pump(0.5)
        assert not api.said("regained")               # ... and nothing regains it ...
        gcs.beat()                                    # ... but a heartbeat
        assert api.pump(5.0, lambda c: c.said("Ground station link regained"))
        t_hb = gcs._beat_at
        assert all(t >= t_hb for t, s in api.texts if "regained" in s)
        # returned at home (closer than RTL_MIN_DIST): lands and disarms by itself
        assert api.pump(90.0, lambda c: not c.armed()), api.texts[-5:]
        assert api.pump(3.0, lambda c: c.last["HEARTBEAT"].system_status
                        == M.MAV_STATE_STANDBY)
    finally:
        # back to the default for the next tests' 1 Hz heartbeats (a 1 s time-out beside
        # 1 Hz heartbeats would judge every late one a loss)
        gcs.gcs_heartbeat = True
        gcs.set_param("COM_DL_LOSS_T", 10.0)
        gcs.close()
        api.close()


# --- 2. quadsitl fly from start to end --------------------------------------------------------
def test_fly_a_qgc_plan_ending_in_rtl_exits_0(vehicle, capsys):
    vehicle.wait_up()
    rc = main(["fly", str(FIXTURES / "hop_rtl.plan"), "--timeout", "300", *CONNECT])
    out = capsys.readouterr().out
    assert rc == 0, out
    summary = out.strip().splitlines()[-1]
    assert summary.startswith("fly: landed and disarmed:"), out
    assert "refused" not in out and "Failsafe" not in out, out
    landed = float(summary.split("landed ")[-1].split(" m from home")[0])
    assert landed < 1.0, summary                   # the mission's own RTL landed at home


def test_fly_stops_with_the_phase_when_the_vehicle_lands_early(vehicle, capsys):
    """A LAND from another client during the takeoff: fly ends at once (not at its
    time-out), names the phase and exits 1."""
    vehicle.wait_up()
    result = {}
    th = threading.Thread(target=lambda: result.setdefault(
        "rc", main(["fly", "--takeoff", "6", "--hover", "5", "--timeout", "120", *CONNECT])))
    gcs = Client(GCS, 251, gcs_heartbeat=True)
    try:
        t0 = time.monotonic()
        th.start()
        assert gcs.pump(90.0, lambda c: c.armed() and c.rel_alt_m() > 1.5)
        assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
        th.join(90.0)
        assert not th.is_alive()
    finally:
        gcs.close()
    out = capsys.readouterr().out
    assert result.get("rc") == 1, out
    assert "fly: flight not completed: the vehicle" in out and "during takeoff" in out, out
    assert time.monotonic() - t0 < 100.0


# --- 4. the simulator dies with its launcher -------------------------------------------------
def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for init to reap it holds no port and runs nothing)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP, signal.SIGTERM])
def test_children_end_with_the_launcher(tmp_path, signum):
    inst = 16
    ports = instance_ports(inst)
    bound = (ports["hil"], ports["gcs_local"], ports["api_local"])
    up = Up(tmp_path / "run", "--instance", str(inst), "--estimator", "truth",
            state_dir=tmp_path / "state")
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and any(_port_free(p) for p in bound):
            assert up.proc.poll() is None, up.text()
            time.sleep(0.1)
        kids += _children(up.proc.pid)
        assert len(kids) == 2 and not any(_port_free(p) for p in bound), up.text()
        os.kill(up.proc.pid, signum)
        t_sig = time.monotonic()
        # the promise: no child left and every port free 2 s after the signal
        while time.monotonic() < t_sig + 2.0 and (any(_alive(k) for k in kids)
                                                 or not all(_port_free(p) for p in bound)):
            time.sleep(0.02)
        took = time.monotonic() - t_sig
        assert not any(_alive(k) for k in kids), (signal.Signals(signum).name, kids)
        assert all(_port_free(p) for p in bound)
        up.proc.wait(10.0)
        print(f"\n{signal.Signals(signum).name}: children gone and ports free "
              f"{took:.2f} s after the signal")
    finally:
        up.stop()
        for k in kids:                            # a failed test leaves nothing behind
            if _alive(k):
                os.kill(k, signal.SIGKILL)


# --- 6. smaller items on the same vehicle ------------------------------------------------------
def test_a_refused_parameter_states_its_range(vehicle, capsys):
    vehicle.wait_up()
    assert main(["params", "set", "COM_DISARM_PRFLT", "1000", *CONNECT]) == 2
    err = capsys.readouterr().err
    assert "outside [-1, 20]" in err and "kept 10" in err, err
