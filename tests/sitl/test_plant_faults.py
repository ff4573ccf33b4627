"""Bad input and faults (issue 3): fuzzed datagrams, out-of-range commands, a lossy link,
a silent autopilot in real time and an autopilot restart in lockstep.

The strongest check here is byte equality with the shared lossless reference run
(conftest.py ``reference_run``): whatever the noise on the link, lockstep must produce the
very same truth log.
"""

from __future__ import annotations

import math
import random
import re
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink
from pymavlink.dialects.v20.all import x25crc

from gcs_tools.testing import SitlPlant
from harness import (REFERENCE_DURATION_S, LossyProxy, Responder, SimClient, airborne,
                     constant_policy, feedback_policy, reference_plant)

pytestmark = pytest.mark.usefixtures("warm_kernels")


def raw_frame(msgid: int, payload: bytes, seq: int = 0, sysid: int = 1, compid: int = 1,
              crc_extra: int | None = None, length: int | None = None) -> bytes:
    """A MAVLink 2 frame packed by hand; the CRC is right unless told otherwise."""
    header = bytes([0xFD, len(payload) if length is None else length, 0, 0, seq & 0xFF, sysid,
                    compid, msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    if crc_extra is None:
        crc_extra = mavlink.mavlink_map[msgid].crc_extra if msgid in mavlink.mavlink_map else 0
    crc = x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + crc.to_bytes(2, "little")


def nonfinite(truth: np.ndarray) -> int:
    a = truth.view((np.float64, len(truth.dtype.names)))
    return int(np.count_nonzero(~np.isfinite(a)))


def exit_counters(plant: SitlPlant) -> dict:
    m = re.search(r"\((\d+) frames, (\d+) bad datagrams, (\d+) rejected, (\d+) resent\)",
                  plant.output())
    assert m, plant.output()
    return dict(zip(("frames", "bad", "rejected", "resent"), map(int, m.groups())))


class Fuzzer:
    """Before each answer, throws a few hostile datagrams at the plant (seeded).

    Some come from the responder's own socket, some from a stranger's; the worst ones
    carry this very frame's time_usec with full-power commands, so that if the plant
    ever accepted one the trajectory (and the truth log) would change.
    """

    def __init__(self, plant_port: int, system_id: int, seed: int = 1):
        self.rng = random.Random(seed)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.bind(("127.0.0.1", 0))
        self.stranger.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
        self.plant = ("127.0.0.1", plant_port)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)   # the autopilot's
        self.known_ids = sorted(mavlink.mavlink_map)
        self.sent = {"garbage": 0, "nonfinite": 0, "random_valid": 0, "stale": 0,
                     "nonfinite_own": 0, "nonfinite_stranger": 0}

    def close(self) -> None:
        self.stranger.close()

    def _answer(self, t_us: int, controls) -> bytes:
        return self.mav.hil_actuator_controls_encode(
            t_us, list(controls) + [0.0] * 12, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 1
        ).pack(self.mav)

    def __call__(self, responder: Responder, t_us: int) -> None:
        rng = self.rng
        full = self._answer(t_us, [1.0] * 4)
        for _ in range(3):
            kind = rng.randrange(9)
            own = rng.random() < 0.5
            via = responder.send_bytes if own else \
                (lambda d: self.stranger.sendto(d, self.plant))
            if kind == 0:      # random bytes, not starting with a MAVLink magic byte
                data = bytes([rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])]) + \
                    rng.randbytes(rng.randrange(0, 300))
                self.sent["garbage"] += 1
            elif kind == 1:    # random bytes after a MAVLink 2 magic (header-deep garbage)
                data = b"\xfd" + rng.randbytes(rng.randrange(0, 300))
            elif kind == 2:    # CRC-valid frame of a random known id, random payload
                msgid = rng.choice(self.known_ids)
                size = mavlink.mavlink_map[msgid].unpacker.size
                data = raw_frame(msgid, rng.randbytes(rng.randrange(1, size + 1)),
                                 rng.randrange(256), rng.randrange(256), rng.randrange(256))
                self.sent["random_valid"] += 1
            elif kind == 3:    # CRC-valid frame of an unknown id
                data = raw_frame(rng.randrange(20000, 1 << 24) | 0x800000,
                                 rng.randbytes(rng.randrange(1, 200)))
                self.sent["garbage"] += 1
            elif kind == 4:    # this frame's answer with NaN / inf commands
                bad = [1.0] * 4
                bad[rng.randrange(4)] = rng.choice([math.nan, math.inf, -math.inf])
                data = self._answer(t_us, bad)
                self.sent["nonfinite"] += 1
                self.sent["nonfinite_own" if own else "nonfinite_stranger"] += 1
            elif kind == 5:    # this frame's full-power answer with a broken CRC
                data = bytearray(full)
                data[-1 - rng.randrange(2)] ^= 1 + rng.randrange(255)
                data = bytes(data)
                self.sent["garbage"] += 1
            elif kind == 6:    # ... truncated
                data = full[:rng.randrange(1, len(full) - 1)]
                self.sent["garbage"] += 1
            elif kind == 7:    # ... with a wrong length byte
                data = bytearray(full)
                data[1] = (data[1] + rng.choice([-7, -1, 1, 9])) % 256
                data = bytes(data)
                self.sent["garbage"] += 1
            else:              # well-formed answers for the previous or the next frame
                data = self._answer(t_us + rng.choice([-4000, 4000, 8000]), [1.0] * 4)
                self.sent["stale"] += 1
            via(data)


def test_fuzzed_datagrams_leave_lockstep_running_counted_and_unchanged(tmp_path, u_hover,
                                                                       reference_run):
    with reference_plant(tmp_path) as plant:
        fuzz = Fuzzer(plant.port, plant.system_id)
        r = Responder(plant.port, feedback_policy(u_hover), hook=fuzz, system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        try:
            r.run(REFERENCE_DURATION_S - 0.1)
            sent = dict(fuzz.sent)          # all of it handled before the plant advanced
            bad = sim.param_get("SIM_RX_BAD")
            dropped = sim.param_get("SIM_RX_DROP")
            foreign = sim.param_get("SIM_RX_FOREIGN")
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
            fuzz.close()
        assert plant.wait(10) == 0, plant.output()
        log = plant.truth()
    assert sent["garbage"] > 300 and sent["nonfinite"] > 50 and sent["random_valid"] > 50
    assert r.frames == reference_run["frames"]                   # every frame, in order
    assert bad >= sent["garbage"]                                # each counted at least once
    # non-finite commands from the autopilot's address are rejected; the stranger's (and
    # its stale, well-formed answers) are ignored as foreign before they are even read
    assert dropped >= sent["nonfinite_own"]
    assert foreign >= sent["nonfinite_stranger"] > 10
    assert nonfinite(log) == 0
    # Nothing of it reached the physics: the same bytes as the clean run.
    assert plant.truth_bytes() == reference_run["bytes"]
    assert "Traceback" not in plant.output()
    # ... nor the link: the plant never took a stranger for its autopilot.
    assert plant.output().count("autopilot at") == 1


def test_bad_frames_and_rejected_commands_are_counted_exactly(tmp_path):
    with SitlPlant(tmp_path, plant_args=("--duration", 0.1)) as plant:
        r = Responder(plant.port, system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            r.run(0.05)                               # the plant waits at t = 0.052 s
            mav = mavlink.MAVLink(None, srcSystem=plant.system_id, srcComponent=1)
            good = mav.hil_actuator_controls_encode(r.pending, [0.5] * 16, 0, 1).pack(mav)
            broken = bytearray(good)
            broken[-2] ^= 0x5A
            hostile = ([raw_frame(0xABCDE + k, b"\x01" * 20) for k in range(5)]  # unknown id
                       + [bytes(broken)] * 4                                     # bad CRC
                       + [good[:k] for k in (5, 20, 40)])                        # truncated
            nan = mav.hil_actuator_controls_encode(r.pending, [math.nan] * 16, 0, 1).pack(mav)
            for data in hostile + [good]:
                stranger.sendto(data, ("127.0.0.1", plant.port))
            for data in (nan, nan):       # non-finite commands from the autopilot itself
                r.send_bytes(data)
            bad = sim.param_get("SIM_RX_BAD")
            dropped = sim.param_get("SIM_RX_DROP")
            foreign = sim.param_get("SIM_RX_FOREIGN")
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
            stranger.close()
    assert bad == 5 + 4 + 3                 # one count per bad frame, unknown ids included
    assert dropped == 2
    assert foreign == 1                     # the stranger's well-formed answer, ignored
    # Resends are a wall-clock matter (an answer later than --resend-timeout, e.g. while
    # this test talks to the plant, or on a busy machine); over loopback each one arrives,
    # so the count must equal the copies the responder saw, 0 on an idle machine.
    resent = len(r.received) - len(r.frames)
    assert exit_counters(plant) == {"frames": 25, "bad": 12, "rejected": 2, "resent": resent}


def test_commands_outside_0_1_are_clamped(tmp_path, u_hover):
    def run(name, controls):
        d = tmp_path / name
        with SitlPlant(d, initial_state=airborne(), plant_args=("--duration", 1.0)) as plant:
            r = Responder(plant.port, constant_policy(controls), system_id=plant.system_id)
            try:
                r.run_to_exit(plant)
            finally:
                r.close()
            assert plant.wait(10) == 0, plant.output()
            return plant.truth_bytes(), plant.truth()

    wild, log = run("wild", [5.0, 1.0, -2.0, 1e30])
    tame, _ = run("tame", [1.0, 1.0, 0.0, 1.0])
    assert wild == tame
    assert nonfinite(log) == 0
    assert np.all(log["u1_cmd_V"][1:] == log["v_bus_V"][1:])      # 5.0 -> 1.0 x V_bus
    assert np.all(log["u3_cmd_V"] == 0.0)                        # -2.0 -> 0


def test_lossy_link_lockstep_recovers_every_frame(tmp_path, u_hover, reference_run):
    with reference_plant(tmp_path, "--resend-timeout", 0.01) as plant, \
            LossyProxy(plant.port, loss=0.1, seed=5) as proxy:
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        resends = []
        hook = (lambda resp, t_us: resends.append(sim.param_get("SIM_RESEND"))
                if t_us == 1_400_000 else None)
        r = Responder(proxy.port, feedback_policy(u_hover), hook=hook, system_id=plant.system_id)
        try:
            r.run_to_exit(plant, wall_timeout=90)
        finally:
            r.close()
            sim.close()
        assert plant.wait(10) == 0, plant.output()
        log = plant.truth()
        counters = exit_counters(plant)
    # the proxy really dropped ~10 % each way
    for way in ("up", "down"):
        total = proxy.passed[way] + proxy.dropped[way]
        assert 0.05 < proxy.dropped[way] / total < 0.15
    assert r.frames == reference_run["frames"]
    assert len(r.received) > len(r.frames)                       # resends did arrive
    t_us = np.round(log["t_s"] * 1e6).astype(np.int64)
    assert np.all(np.diff(t_us) == 20_000) and t_us[0] == 0      # no row lost or repeated
    assert plant.truth_bytes() == reference_run["bytes"]
    # Each datagram lost on the critical path (a frame, or its answer) costs one resend:
    # the plant waits for every frame it sent (none is sent at --duration).  Drops of copies
    # already delivered (spurious resends on a busy machine) and of heartbeats cost none.
    assert resends and resends[0] > 0
    critical = proxy.critical_dropped["up"] + proxy.critical_dropped["down"]
    assert critical > 0.5 * 0.1 * len(r.frames)                  # ~10 % of each way is real loss
    assert counters["resent"] >= critical, (counters, proxy.critical_dropped, proxy.dropped)


def test_real_time_silent_autopilot_motors_stop_vehicle_falls_and_rests(tmp_path, u_hover,
                                                                        vehicle):
    """Real time at 4x: motors on while answered, held for the timeout, then off; it falls.

    Every bound on simulated time here is stated in the wall-clock delays the run itself
    measured (``Responder.schedule_lateness_s``): on a busy machine a frame reaches the
    responder late, and at 4x each wall millisecond is 4 simulated ones.  Nothing is a guess
    at how busy the machine is.
    """
    speed, timeout_s, T = 4.0, 0.25, 6.0
    with SitlPlant(tmp_path, lockstep=False, speed=speed, initial_state=airborne(z_m=-4.0),
                   plant_args=("--actuator-timeout", timeout_s, "--duration", T)) as plant:
        r = Responder(plant.port, constant_policy([u / 12.46 for u in u_hover]), hello_s=0.01,
                      system_id=plant.system_id)
        try:
            r.run(1.2)                      # answer up to 1.2 s, then fall silent
            wall0 = time.monotonic()
            r.listen(plant)                 # go on timing the frames, answering none
            wall = time.monotonic() - wall0
            plant.wait(10)
        finally:
            r.close()
        assert plant.proc.returncode == 0, plant.output()
        log = plant.truth()
    t_first_us, t_last_us = min(r.answers), max(r.answers)
    t_first, t_last = t_first_us * 1e-6, t_last_us * 1e-6
    late = r.schedule_lateness_s(speed)
    w0 = r.schedule_origin_wall(speed)
    t = log["t_s"]
    cmd = log["u1_cmd_V"]
    # Slack in simulated time for what is not wall delay: the truth log's row period
    # (--log-rate 50 Hz: 0.02 s), one frame (250 Hz: 0.004 s; the plant reads its socket
    # once per frame) and the answer's encode + loopback transit (≤ 2 ms wall, 0.008 s at
    # 4x): 0.032 s, ×1.25 → 0.04 s.
    slack_s = 0.04
    # The responder found the plant at its first heartbeat the plant could take: frames
    # start once the plant has a peer.  The plant's sim time when a heartbeat arrives is at
    # most speed × (its wall time − W0).  (The vehicle falls from the start: the checks at
    # the end need the answers to start within ~1 s.)
    # The plant reads the heartbeat on a frame of its own, as late as the machine lets it
    # run: that delay is bounded by the worst lateness the run measured (a CI-like run with
    # both cores busy saw the plant take it 4 ms of wall, 16 ms simulated, after the slack).
    hello = min((w for w in r.hello_wall if w >= w0), default=w0)
    worst_late = max(0.0, max(late.values()))
    assert t_first <= speed * (hello - w0 + r.hello_s + worst_late) + slack_s, \
        (t_first, hello - w0, worst_late)
    assert t_first < 1.0
    # flying on the commands from the first answer on (it takes effect when it arrives:
    # the first answer left when frame t_first reached the responder, late[t_first] wall
    # seconds behind the schedule, and the plant reads it on its next frame) to the last
    # (plus whatever the plant itself fell behind its schedule before it read the answer,
    # as the frames it sent meanwhile show: a clean CI run saw the plant's first frames
    # stall, and the command act 0.096 s simulated after the first answered frame)
    answered = (t > t_first) & (t <= t_last)
    t_on = t[answered][np.flatnonzero(cmd[answered] > 4.0)[0]]
    late_first = r.local_lateness_s(speed, t_first_us, wall=r.answer_wall)
    behind_on = max([0.0] + [r.local_lateness_s(speed, f) for f in r.frames
                             if t_first_us <= f <= round(t_on * 1e6)])
    assert t_on - t_first <= speed * (late_first + behind_on) + slack_s, \
        (t_on, t_first, late_first, behind_on)
    assert np.all(cmd[(t >= t_on) & (t <= t_last)] > 4.0)
    t_cut = t[np.flatnonzero((t > t_last) & (cmd == 0.0))[0]]
    assert np.all(cmd[t >= t_cut] == 0.0)                       # and never again
    # The ESCs held the last command for the timeout, 0.25 s wall = 1 s simulated at 4x,
    # counted from the last answer's arrival (it left late_last behind the schedule), less
    # whatever the plant itself fell behind its schedule meanwhile (at most the lateness of
    # the frames then) and plus what the plant lost in reading it (the frames then show it:
    # a plant that stalls falls behind, then catches up to its schedule).
    # (Lateness against the schedule of the second before: the plant re-anchors when it is
    # more than 0.5 s behind, and a re-anchored schedule is not lateness.)
    t_cut_us = min(f for f in r.frames if f >= round(t_cut * 1e6))
    behind = max(r.local_lateness_s(speed, f) for f in r.frames if t_last_us <= f <= t_cut_us)
    late_last = r.local_lateness_s(speed, t_last_us, wall=r.answer_wall)
    held = t_cut - t_last
    assert (speed * (timeout_s - behind) < held
            <= speed * (late_last + behind + timeout_s) + slack_s), (held, behind, late_last)
    # paced: never faster than 4x the wall clock.  run(1.2) returned on frame r.pending,
    # which reached us late[r.pending] behind the schedule; the plant then still had
    # T − t_pending to run, which takes at least that / speed of wall time.
    t_pending = r.pending * 1e-6
    assert wall >= (T - t_pending) / speed - late[r.pending] - 0.002, (wall, t_pending,
                                                                       late[r.pending])
    # ... falls and lands: comes to rest at the rest height, level
    m, g = vehicle.body.mass_kg, vehicle.environment.gravity_m_s2
    gear = np.array(vehicle.ground.gear_points_b_m).reshape(-1, 3)
    z_rest = -(gear[:, 2].max() - m * g / (len(gear) * vehicle.ground.stiffness_N_m))
    end = t > T - 0.5
    assert np.all(np.abs(log["p_d_m"][end] - z_rest) < 1e-3)
    assert np.all(np.abs(log["v_d_m_s"][end]) < 1e-3)
    assert np.all(log["f_ground_d_N"][end] < -0.9 * m * g)
    assert np.max(log["p_d_m"]) < z_rest + 0.01                 # gear compression only
    assert np.min(log["p_d_m"][t > t_cut]) < -3.0                # it was still up at the cut
    assert nonfinite(log) == 0


def test_lockstep_survives_an_autopilot_restart(tmp_path, u_hover, reference_run):
    with reference_plant(tmp_path) as plant:
        first = Responder(plant.port, feedback_policy(u_hover), system_id=plant.system_id)
        try:
            first.run(0.6)                  # answers up to 0.596 s, then "crashes"
        finally:
            first.close()
        second = Responder(plant.port, feedback_policy(u_hover),   # new socket, new port
                           system_id=plant.system_id)
        try:
            second.run_to_exit(plant)
        finally:
            second.close()
        assert plant.wait(10) == 0, plant.output()
    assert first.frames[-1] == 600_000 and first.pending == 600_000
    assert second.frames[0] == 600_000                           # the plant waited there
    assert first.frames[:-1] + second.frames == reference_run["frames"]
    assert plant.truth_bytes() == reference_run["bytes"]
