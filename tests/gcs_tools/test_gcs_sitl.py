"""The ground tools against the real simulator: `quadsitl up --lockstep` (plant + autopilot).

One vehicle for the whole module: instance 12 (system id 13), reached on its API port
udpin:127.0.0.1:14552, so the tests never take 14550 from a ground station the user
may have open, and the ``--instance`` offsets are exercised too.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from gcs_sitl import Up, is_png
from gcs_tools import planfile
from gcs_tools.cli import main

pytestmark = pytest.mark.slow

FIXTURES = Path(__file__).parent / "fixtures"
CONNECT = ["--connect", "udpin:127.0.0.1:14552", "--wait", "30"]
FIGURES = {"attitude.png", "position.png", "velocity.png", "rotors.png", "motors.png",
           "battery.png", "path3d.png"}


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    base = tmp_path_factory.mktemp("gcs_sitl")
    up = Up(base / "run", "--instance", "12", "--estimator", "truth", state_dir=base / "state")
    text = up.wait_up()
    assert "system id 13" in text and "14552" in text
    yield up
    up.stop()


def test_plan_with_fence_and_rally_round_trips(vehicle, tmp_path, capsys):
    src = FIXTURES / "survey_gliwice.plan"
    assert main(["mission", "upload", str(src), *CONNECT]) == 0
    out = capsys.readouterr().out
    assert "mission: 6 item(s)" in out and "fence: 9 item(s)" in out and "rally: 2" in out
    back = tmp_path / "back.plan"
    assert main(["mission", "download", str(back), *CONNECT]) == 0
    original, got = planfile.read_plan_file(src), planfile.read_plan_file(back)
    assert got.same_content(original), (got, original)
    assert got.home is not None and got.home[:2] == pytest.approx((50.2885, 18.6773), abs=1e-6)
    # our own file survives a second trip byte for byte
    assert main(["mission", "upload", str(back), *CONNECT]) == 0
    again = tmp_path / "again.plan"
    assert main(["mission", "download", str(again), *CONNECT]) == 0
    assert again.read_bytes() == back.read_bytes()


def test_wpl_round_trips(vehicle, tmp_path):
    src = FIXTURES / "square.waypoints"
    assert main(["mission", "upload", str(src), *CONNECT]) == 0
    back = tmp_path / "back.waypoints"
    assert main(["mission", "download", str(back), *CONNECT]) == 0
    assert planfile.read_plan_file(back).same_content(planfile.read_plan_file(src))
    assert main(["mission", "upload", str(back), *CONNECT]) == 0
    again = tmp_path / "again.waypoints"
    assert main(["mission", "download", str(again), *CONNECT]) == 0
    assert again.read_bytes() == back.read_bytes()


def test_malformed_file_leaves_the_vehicle_mission_alone(vehicle, tmp_path, capsys):
    assert main(["mission", "upload", str(FIXTURES / "square.waypoints"), *CONNECT]) == 0
    doc = json.loads((FIXTURES / "survey_gliwice.plan").read_text())
    doc["mission"]["items"][2] = {"type": "ComplexItem", "complexItemType": "survey"}
    bad = tmp_path / "survey.plan"
    bad.write_text(json.dumps(doc, indent=4))
    capsys.readouterr()
    assert main(["mission", "upload", str(bad), *CONNECT]) == 2
    err = capsys.readouterr().err
    assert "mission.items[2]" in err and "ComplexItem 'survey'" in err
    back = tmp_path / "still.waypoints"
    assert main(["mission", "download", str(back), *CONNECT]) == 0
    assert planfile.read_plan_file(back).same_content(
        planfile.read_plan_file(FIXTURES / "square.waypoints"))


def test_clear(vehicle, tmp_path, capsys):
    assert main(["mission", "upload", str(FIXTURES / "survey_gliwice.plan"), *CONNECT]) == 0
    assert main(["mission", "clear", "--type", "fence", *CONNECT]) == 0
    back = tmp_path / "after.plan"
    assert main(["mission", "download", str(back), *CONNECT]) == 0
    plan = planfile.read_plan_file(back)
    assert (len(plan.mission), len(plan.fence), len(plan.rally)) == (6, 0, 2)
    assert main(["mission", "clear", *CONNECT]) == 0
    assert main(["mission", "download", str(back), *CONNECT]) == 0
    plan = planfile.read_plan_file(back)
    assert (len(plan.mission), len(plan.fence), len(plan.rally)) == (0, 0, 0)


def test_params_dump_load_round_trip(vehicle, tmp_path, capsys):
    first = tmp_path / "first.params"
    assert main(["params", "dump", str(first), *CONNECT]) == 0
    text = first.read_text()
    assert text.startswith("# Onboard parameters for Vehicle 13\n")
    assert re.search(r"^13\t1\tMPC_XY_VEL_MAX\t\S+\t9$", text, re.M)
    assert re.search(r"^13\t1\tNAV_DLL_ACT\t-?\d+\t6$", text, re.M)     # INT32, typed
    assert main(["params", "set", "MPC_XY_VEL_MAX", "2.75", *CONNECT]) == 0
    assert main(["params", "set", "NAV_DLL_ACT", "0", *CONNECT]) == 0
    capsys.readouterr()
    assert main(["params", "load", str(first), *CONNECT]) == 0
    assert "2 set" in capsys.readouterr().out
    second = tmp_path / "second.params"
    assert main(["params", "dump", str(second), *CONNECT]) == 0
    assert second.read_bytes() == first.read_bytes()


def test_monitor_once(vehicle, capsys):
    assert main(["monitor", "--once", "--settle", "1", *CONNECT]) == 0
    screen = capsys.readouterr().out
    for label in ("system 13", "mode ", "position  lat", "attitude  roll", "battery ",
                  "rotors ", "estimator ", "link "):
        assert label in screen, screen
    assert "\x1b[" not in screen


def test_fly_mission_then_plot(vehicle, tmp_path, capsys):
    # return at mission height, not PX4's default 10 m: a shorter test flight
    assert main(["params", "set", "RTL_RETURN_ALT", "3", *CONNECT]) == 0
    tlog = tmp_path / "fly.tlog"
    assert main(["fly", str(FIXTURES / "hop.plan"), "--takeoff", "3", "--tlog", str(tlog),
                 "--timeout", "300", *CONNECT]) == 0
    out = capsys.readouterr().out
    summary = out.strip().splitlines()[-1]
    assert summary.startswith("fly: landed and disarmed:"), out
    assert "mission complete, 3/3 items reached" in summary, out
    flown = float(re.search(r"([\d.]+) m flown", summary).group(1))
    assert 15.0 < flown < 40.0                      # 3 up, ~12 around, back, 3 down
    landed = float(re.search(r"landed ([\d.]+) m from home", summary).group(1))
    assert landed < 1.0
    assert "item 2/3" in out or "item 3/3" in out   # the progress line was shown

    # the figures, from the run directory (truth and control logs) ...
    for source, name in ((vehicle.run_dir, "run"), (vehicle.run_dir / "gcs.tlog", "gcs"),
                         (tlog, "fly")):
        outdir = tmp_path / f"plots-{name}"
        assert main(["plot", str(source), "-o", str(outdir)]) == 0
        written = {p.name for p in outdir.glob("*.png")}
        assert written == FIGURES, (name, written)
        for png in outdir.glob("*.png"):
            assert is_png(png), png
