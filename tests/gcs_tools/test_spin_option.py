"""``--spin-us`` (the lockstep poll window) on ``quadsitl plant``, ``autopilot`` and
``up``: a bad value is one line naming the option and exit status 2, before anything
starts; a good one reaches both processes."""

from __future__ import annotations

import argparse

import pytest

from gcs_tools.cli import main
from gcs_tools.launcher import vehicle_commands


@pytest.mark.parametrize("command", ["plant", "autopilot", "up"])
@pytest.mark.parametrize("value", ["-1", "2e6", "nan"])
def test_bad_spin_window_is_refused_by_name(command, value, capsys, tmp_path):
    extra = ["--lockstep"] if command in ("plant", "up") else []
    code = main([command, *extra, "--spin-us", value, "--run-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert f"quadsitl {command}: --spin-us must be 0 to 1e6 microseconds" in err
    assert len(err.strip().splitlines()) == 1


def test_up_passes_the_window_to_plant_and_autopilot(tmp_path):
    args = argparse.Namespace(seed=0, vehicle=None, variant=None, lockstep=True, speed=None,
                              initial_state=None, duration=None, estimator="truth",
                              design_vehicle=None, autopilot_arg=None, spin_us=0.0)
    plant, autopilot = vehicle_commands(args, 3, tmp_path)
    for child in (plant, autopilot):
        i = child.argv.index("--spin-us")
        assert child.argv[i + 1] == "0.0"


@pytest.mark.parametrize("lockstep, spin_us, instances, cpus, expected", [
    (True, None, 1, 2, None),        # one pair on two CPUs: the processes' default polling
    (True, None, 2, 2, 0.0),         # four lockstep processes on two CPUs: block
    (True, None, 3, 8, None),
    (True, 500.0, 3, 2, 500.0),      # the user's value wins
    (False, None, 3, 2, None),       # real time never polls anyway
])
def test_up_turns_polling_off_with_more_lockstep_processes_than_cpus(
        lockstep, spin_us, instances, cpus, expected):
    from gcs_tools.launcher import spin_window_us
    assert spin_window_us(lockstep, spin_us, instances, cpus) == expected
