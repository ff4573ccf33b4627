"""joystick (keys to MANUAL_CONTROL, 25 Hz), monitor's screen, PX4 modes, launcher checks."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import all as mavlink

from gcs_fake_vehicle import FakeVehicle, free_udp_port
from gcs_tools import joystick, launcher, px4
from gcs_tools.cli import main
from gcs_tools.joystick import RELEASE_S, Pacer, Sticks, decode_keys
from gcs_tools.link import Link, SourceStats, parse_connect, LinkError
from gcs_tools.testing import InstanceLease
from gcs_tools.monitor import render
from gcs_tools.telemetry import Telemetry
from gcs_tools.vehicle import Target


# --- joystick -------------------------------------------------------------------------------
def test_keys_to_axes_with_spring_back():
    s = Sticks()
    assert s.manual_control(0.0) == (0, 0, 500, 0)          # centred, throttle holds height
    s.press("w", 0.0)
    s.press("d", 0.0)
    s.press("Q", 0.0)                                        # capital: full stick
    assert s.manual_control(0.1) == (500, 500, 500, -1000)
    s.press("w", 0.4)                                        # auto-repeat keeps it deflected
    assert s.manual_control(0.4 + RELEASE_S - 0.01)[0] == 500
    assert s.manual_control(0.4 + RELEASE_S + 0.01) == (0, 0, 500, 0)   # released
    s.press("s", 2.0)
    s.press("a", 2.0)
    assert s.manual_control(2.0)[:2] == (-500, -500)


def test_throttle_is_latched_and_clamped():
    s = Sticks()
    for _ in range(3):
        s.press("r", 0.0)
    assert s.manual_control(100.0)[2] == 800                 # stays where put
    s.press("DOWN", 0.0)
    assert s.manual_control(0.0)[2] == 700
    for _ in range(20):
        s.press("UP", 0.0)
    assert s.manual_control(0.0)[2] == 1000
    s.press(" ", 0.0)
    assert s.manual_control(0.0) == (0, 0, 500, 0)


def test_action_keys():
    s = Sticks()
    assert s.press("p", 0) == ("mode", "position")
    assert s.press("o", 0) == ("mode", "altitude")
    assert s.press("b", 0) == ("return", None)
    assert s.press("z", 0) == ("arm", True) and s.press("x", 0) == ("arm", False)
    assert s.press("ESC", 0) == ("quit", None) and s.press("\x03", 0) == ("quit", None)
    assert s.press("?", 0) is None
    assert decode_keys("w\x1b[Aq\x1b") == ["w", "UP", "q", "ESC"]
    target = Target(1, 1, None)
    assert joystick.action_command(target, "mode", "position") == (
        mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0))


def test_pacer_is_25_hz_without_drift_or_bursts():
    p = Pacer(25.0)
    t, sent = 0.0, 0
    while t < 10.0:                     # polled every 7 ms for 10 s
        if p.due(t):
            sent += 1
        t += 0.007
    assert sent == 250
    p = Pacer(25.0)
    assert p.due(0.0) and not p.due(0.01)
    assert p.due(5.0) and not p.due(5.001)          # after a stall: one, not a burst


class ScriptedKeys:
    """Keys at given times (wall seconds from the start), as a terminal would give them."""

    def __init__(self, script, clock):
        self.script = sorted(script)
        self.clock = clock
        self.start = clock()

    def read(self, timeout):
        import time
        time.sleep(timeout)
        now = self.clock() - self.start
        keys = [k for t, k in self.script if t <= now]
        self.script = [(t, k) for t, k in self.script if t > now]
        return keys


def test_joystick_sends_manual_control_at_25_hz_over_udp():
    port = free_udp_port()
    with FakeVehicle(port) as v:
        with Link(f"udpin:127.0.0.1:{port}") as link:
            hb = link.wait_vehicle(timeout=5)
            target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
            keys = ScriptedKeys([(0.3, "w"), (0.5, "r"), (1.1, "p"), (1.5, "ESC")], link.clock)
            sent = joystick.run(link, target, keys, duration=5.0)
        import time
        time.sleep(0.2)
        got = list(v.manual_control)
    assert 1.4 < got[-1][0] - got[0][0] < 1.7               # quit at 1.5 s
    rate = (len(got) - 1) / (got[-1][0] - got[0][0])
    assert 22 <= rate <= 27, rate
    assert sent == len(got)
    assert any(x == 500 for _, x, _, _, _ in got)           # pitch forward after "w"
    assert got[-1][1:] == (0, 0, 500, 0)                    # quitting centres the sticks
    assert v.received["COMMAND_LONG"] >= 1                  # "p": Position mode asked for


def test_joystick_needs_a_terminal(capsys, monkeypatch):
    import io
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert main(["joystick", "--wait", "0.1"]) == 2
    assert "needs a terminal" in capsys.readouterr().err


# --- PX4 modes ------------------------------------------------------------------------------
def test_px4_custom_modes():
    assert px4.encode(4, 4) == 0x04040000
    assert px4.mode_name(px4.encode(4, 4)) == "mission"
    assert px4.mode_name(px4.encode(4, 5)) == "return"
    assert px4.mode_name(px4.encode(3)) == "position"
    assert px4.mode_name(px4.encode(2)) == "altitude"
    assert px4.mode_name(0x7700) .startswith("custom")


# --- monitor ----------------------------------------------------------------------------------
def _pack(msg, sysid=1, compid=1):
    mav = mavlink.MAVLink(None, sysid, compid)
    data = msg.pack(mav)
    return mavlink.MAVLink(None, 255, 190).parse_buffer(data)[0]


def test_monitor_screen_from_messages():
    tel = Telemetry(1, 1)
    msgs = [
        mavlink.MAVLink_heartbeat_message(2, 12, 1 | 128, px4.encode(4, 4), 4, 3),
        mavlink.MAVLink_extended_sys_state_message(0, 2),
        mavlink.MAVLink_global_position_int_message(1000, 502885000, 186773000, 3100, 3000,
                                                    50, 0, 0, 9000),
        mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0),
        mavlink.MAVLink_attitude_message(1000, 0.1, -0.05, 1.57, 0, 0, 0),
        mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [12400] + [65535] * 9, 850, -1, -1,
                                               97),
        mavlink.MAVLink_esc_telemetry_1_to_4_message([0] * 4, [440] * 4, [850] * 4,
                                                     [0] * 4, [3450, 3460, 3440, 3450],
                                                     [0] * 4),
        mavlink.MAVLink_mission_current_message(1, 3, 3, 0),
        mavlink.MAVLink_statustext_message(4, b"Takeoff complete"),
    ]
    for m in msgs:
        tel.update(_pack(m), 10.0)
    stats = {(1, 1): SourceStats()}
    for k in range(50):
        stats[(1, 1)].on_message(k if k != 30 else 31, 9.0 + k * 0.02)  # one lost
    lines = render(tel, stats, 10.0)
    screen = "\n".join(lines)
    assert "mode      mission    ARMED     in air" in screen
    assert "lat 50.2885000  lon 18.6773000" in screen and "3.00 m above home" in screen
    assert "roll    5.73  pitch   -2.86  yaw   89.95 deg" in screen
    assert "12.40 V    8.50 A   105.4 W  97% remaining" in screen
    assert "361.3" in screen                                  # 3450 rpm in rad/s
    assert "mission   item 2/3" in screen
    assert "lost" in screen and "[warning] Takeoff complete" in screen


def test_monitor_without_vehicle_is_one_line(capsys):
    port = free_udp_port()
    assert main(["monitor", "--once", "--connect", f"udpin:127.0.0.1:{port}",
                 "--wait", "0.2"]) == 2
    assert "no vehicle heard" in capsys.readouterr().err


# --- link and launcher ------------------------------------------------------------------------
def test_connection_strings():
    assert parse_connect("udpin:127.0.0.1:14550") == ("udpin", "127.0.0.1", 14550)
    assert parse_connect("udp::14540") == ("udpin", "0.0.0.0", 14540)
    assert parse_connect("udpout:10.0.0.2:14550") == ("udpout", "10.0.0.2", 14550)
    assert parse_connect("tcp:localhost:5760")[0] == "other"
    with pytest.raises(LinkError):
        parse_connect("udpin:127.0.0.1:abc")


def test_busy_port_named_before_anything_starts(tmp_path, capsys):
    lease = InstanceLease(instance=9)              # no other test's vehicle on 9 meanwhile
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 4569))                              # instance 9's plant port
    try:
        assert launcher.busy_ports([9]) == ["4569 (plant of instance 9)"]
        assert main(["up", "--instance", "9", "--run-dir", str(tmp_path / "r")]) == 2
        assert "UDP port 4569 (plant of instance 9) is in use" in capsys.readouterr().err
    finally:
        s.close()
        lease.release()
    assert main(["up", "--instance", "8", "--instances", "3",
                 "--run-dir", str(tmp_path / "r")]) == 2
    assert "allows 0..39 except 10" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()                      # nothing started


def test_connect_text_lists_every_vehicle():
    text = launcher.connect_text([0, 1, 2], {0: "runs/x/vehicle1"}, "lockstep")
    assert text.startswith("quadsitl is up: 3 vehicles (lockstep)")
    assert "system ids 1..3" in text
    assert "    2        2          14541     4561" in text
