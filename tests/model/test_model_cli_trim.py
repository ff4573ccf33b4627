"""``quadsitl trim`` as a user runs it: a subprocess, JSON out, one-line errors.

Expected numbers from docs/model.md §6 and §8.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

RUNS = {
    "hover": ["--json"],
    "five": ["--json", "--speed", "5"],
    "simple_five": ["--json", "--speed", "5", "--variant", "simple_thrust"],
    "impossible": ["--speed", "40"],
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """All invocations started at once (each pays the interpreter and kernel-cache start-up)."""
    cwd = tmp_path_factory.mktemp("cli")
    procs = {name: subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "trim", *args],
                                    cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
             for name, args in RUNS.items()}
    out = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=120)
        out[name] = (proc.returncode, stdout, stderr)
    return out


def test_hover_json(runs, printed, model, trim_residual_bound):
    """§6, §7.1: hover at Ω = 361.09 rad/s and 4.463 V on every motor, 90.9 W."""
    code, stdout, stderr = runs["hover"]
    assert code == 0, stderr
    trim = json.loads(stdout)
    assert trim["variant"] == "extended" and trim["vehicle"] == "zawiski2014"
    for omega, volts in zip(trim["omega_rad_s"], trim["voltage_V"]):
        printed(omega, "361.09")
        printed(volts, "4.463")
    printed(trim["omega_mean_rad_s"], "361.0866")
    printed(trim["power_el_W"], "90.9")
    assert trim["residual"] < trim_residual_bound(model.c, trim)   # round-off (conftest.py)


def test_five_metre_json(runs, printed, model, trim_residual_bound):
    """§6: 5 m/s level flight, pitch −6.84°, mean Ω 333.88 rad/s, 70.2 W.

    Rotor speeds (327.9, 332.2, 343.3, 332.1) rad/s.
    """
    code, stdout, stderr = runs["five"]
    assert code == 0, stderr
    trim = json.loads(stdout)
    assert trim["speed_m_s"] == 5.0 and trim["climb_m_s"] == 0.0
    printed(trim["pitch_deg"], "-6.84")
    printed(trim["omega_mean_rad_s"], "333.88")
    printed(trim["power_el_W"], "70.2")
    for value, text in zip(trim["omega_rad_s"], ("327.9", "332.2", "343.3", "332.1")):
        printed(value, text)
    assert trim["residual"] < trim_residual_bound(model.c, trim)   # round-off (conftest.py)


def test_simple_thrust_json(runs, printed):
    code, stdout, stderr = runs["simple_five"]
    assert code == 0, stderr
    trim = json.loads(stdout)
    assert trim["variant"] == "simple_thrust"
    printed(trim["pitch_deg"], "-2.68")
    printed(trim["omega_mean_rad_s"], "361.68")


def test_impossible_trim_is_one_line_and_exit_2(runs):
    code, stdout, stderr = runs["impossible"]
    assert code == 2
    assert stdout == ""
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1
    assert stderr.startswith("quadsitl trim: no steady flight found at speed 40 m/s")
