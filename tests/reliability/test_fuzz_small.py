"""A scaled-down fuzz of every port of a hovering vehicle, in real time (where defect 1 spun a
rotor): 2 000 random datagrams and 2 000 CRC-valid frames cycling through every message
id, to both ground-station ports, the plant's HIL port and the autopilot's HIL socket.
``benchmarks/fuzz.py`` runs the full-size one (10^5 of each) with the same code."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from gcs_tools.testing import InstanceLease

INSTANCE = 29
N = 2000
BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz.py"


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("quadsitl_fuzz_benchmark", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_fuzzed_ports_leave_the_hover_heartbeat_and_commands_intact(tmp_path):
    fz = _fuzz_module()
    with InstanceLease(instance=INSTANCE):          # no other test's vehicle there meanwhile
        r = fz.run(N, N, 40_000.0, lockstep=False, instance=INSTANCE, run_dir=tmp_path,
                   n_commands=50)
    assert not r["crashed"], (tmp_path / "up.out").read_text()
    iv = r["intervals"]
    # the 1 Hz wall-clock stream; 10 % and 0.8-1.2 s for scheduling on a shared 2-core
    # machine
    assert len(iv) == 10 and abs(sum(iv) / len(iv) - 1.0) < 0.1, iv
    assert all(0.8 < x < 1.2 for x in iv), iv
    # every command answered, and within MAVSDK's default 0.5 s command time-out
    assert r["lost_acks"] == 0 and max(r["rtt"]) < 0.5, r["rtt"]
    # still hovering at 3 m: 0.3 m is twice the hover band the takeoff waited for
    assert abs(r["alt_after"] - r["alt_before"]) < 0.3, r
    # every CRC-valid frame to the HIL port came from a stranger and was ignored
    assert r["sim_rx_foreign"] >= N, r
    assert r["qs_rx_bad"] > N // 4, r                     # garbage really was parsed
