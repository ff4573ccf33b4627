"""An airborne start on the EKF is refused with a clear error, wherever it is asked for.

The EKF aligns at rest (a still window of the accelerometer and magnetometer; its height
from where it aligned), so a vehicle started in the air fell 10 m to the ground while
the filter waited, and its height origin was left 10 m up.  Until the filter can start
in flight, every way in says so before anything flies.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from autopilot.app import AIRBORNE_EKF, AutopilotConfig
from gcs_tools import cli
from gcs_tools.testing import SitlVehicle


def test_the_autopilot_config_refuses_it():
    with pytest.raises(ValueError, match="needs the truth estimator"):
        AutopilotConfig(estimator="ekf", start_airborne=True)
    assert AutopilotConfig(estimator="truth", start_airborne=True).start_airborne
    assert AutopilotConfig(estimator="ekf").estimator == "ekf"


def test_the_autopilot_command_exits_2_saying_why():
    done = subprocess.run([sys.executable, "-m", "autopilot", "--start-airborne",
                           "--estimator", "ekf"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr[-2000:]
    assert AIRBORNE_EKF in done.stderr


def test_quadsitl_up_refuses_an_initial_state_with_the_ekf(tmp_path, capsys):
    init = tmp_path / "init.yaml"
    init.write_text("p_ned: [0, 0, -10]\nairborne: true\n")
    assert cli.main(["up", "--initial-state", str(init), "--estimator", "ekf"]) == 2
    err = capsys.readouterr().err
    assert "--estimator truth" in err and str(init) in err


def test_the_pytest_plugins_vehicle_refuses_it(tmp_path):
    with pytest.raises(ValueError, match="estimator='truth'"):
        SitlVehicle(tmp_path, initial_state={"p_ned": [0, 0, -10], "airborne": True},
                    estimator="ekf")
