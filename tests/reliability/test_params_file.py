"""Settings are never lost (issue 18, defect 4): an unreadable params.json is moved aside
as ``params.json.bad-<time>``, never overwritten; the ground station is told and
``quadsitl up`` prints it; writes are atomic and a stale ``.tmp`` is removed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import all as mavlink

from autopilot.gcs.params import ParamRegistry
from gcs.sim import REPO, env

from .procs import up

M = mavlink
INSTANCE = 22
BAD_FILES = {
    "truncated": '{"MIS_TAKEOFF_ALT": 4.0, "RTL_RETURN_ALT": 3',
    "garbage": "\x00\x9f\xff garbage \x01",
    "empty": "",
    "list": '[["MIS_TAKEOFF_ALT", 4.0]]',
}


def _files(d):
    return sorted(p.name for p in d.iterdir())


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_unreadable_file_moved_aside_never_overwritten(tmp_path, kind):
    path = tmp_path / "params.json"
    raw = BAD_FILES[kind].encode("latin-1")
    path.write_bytes(raw)
    reg = ParamRegistry(None, path)
    assert len(reg.problems) == 1 and "kept as params.json.bad-" in reg.problems[0]
    assert reg.get("MIS_TAKEOFF_ALT") == reg.spec("MIS_TAKEOFF_ALT").default
    bad = [p for p in tmp_path.iterdir() if p.name.startswith("params.json.bad-")]
    assert len(bad) == 1 and bad[0].read_bytes() == raw          # byte for byte
    assert not path.exists()
    ok, _ = reg.set("MIS_TAKEOFF_ALT", 7.0)                       # the first change ...
    assert ok
    assert json.loads(path.read_text()) == {"MIS_TAKEOFF_ALT": 7.0}
    assert bad[0].read_bytes() == raw                            # ... leaves the old file be
    # a second bad file in the same second gets its own name
    path.write_text("{")
    ParamRegistry(None, path)
    assert len([p for p in tmp_path.iterdir() if p.name.startswith("params.json.bad-")]) == 2


def test_good_file_loads_and_stale_tmp_is_removed(tmp_path):
    path = tmp_path / "params.json"
    path.write_text('{"MIS_TAKEOFF_ALT": 4.5}\n')
    (tmp_path / "params.json.tmp").write_text('{"MIS_TAKEO')   # a save killed half-way
    reg = ParamRegistry(None, path)
    assert reg.problems == []
    assert reg.get("MIS_TAKEOFF_ALT") == 4.5
    assert _files(tmp_path) == ["params.json"]


def test_save_is_atomic_replace(tmp_path, monkeypatch):
    """A save that fails before the rename leaves the previous file whole."""
    path = tmp_path / "params.json"
    reg = ParamRegistry(None, path)
    assert reg.set("MIS_TAKEOFF_ALT", 4.0)[0]
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", boom)
    assert reg.set("MIS_TAKEOFF_ALT", 6.0)[0]            # in force, not saved (warned)
    assert path.read_bytes() == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_permissions_never_written_over(tmp_path):
    path = tmp_path / "params.json"
    path.write_text('{"MIS_TAKEOFF_ALT": 4.5}\n')
    path.chmod(0)
    try:
        reg = ParamRegistry(None, path)
        assert reg.problems and "cannot read" in reg.problems[0]
        reg.set("MIS_TAKEOFF_ALT", 7.0)
    finally:
        path.chmod(0o600)
    assert json.loads(path.read_text()) == {"MIS_TAKEOFF_ALT": 4.5}


def test_damaged_file_told_to_the_ground_station_and_printed_by_up(tmp_path):
    state = tmp_path / "state"
    (state / f"instance{INSTANCE}").mkdir(parents=True)
    path = state / f"instance{INSTANCE}" / "params.json"
    path.write_text(BAD_FILES["truncated"])
    with up(tmp_path / "run", INSTANCE, state_dir=state) as sim:
        g = sim.gcs()
        # said to every ground station first heard: this one, heard now
        text = g.recv("STATUSTEXT", 15.0, lambda m: "Params:" in m.text)
        g.mav.param_set_send(sim.sysid, 1, b"MIS_TAKEOFF_ALT", 6.0, M.MAV_PARAM_TYPE_REAL32)
        echo = g.recv("PARAM_VALUE", 5.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
        g.close()
    out = (tmp_path / "run" / "up.log").read_text()
    assert text is not None and text.severity <= M.MAV_SEVERITY_CRITICAL, out
    assert echo is not None and echo.param_value == 6.0
    assert "WARNING: Params: params.json was not JSON" in out, out
    bad = [p for p in path.parent.iterdir() if p.name.startswith("params.json.bad-")]
    assert len(bad) == 1 and bad[0].read_text() == BAD_FILES["truncated"]
    assert json.loads(path.read_text()) == {"MIS_TAKEOFF_ALT": 6.0}


def test_bad_vehicle_file_is_a_user_error_not_a_dead_process(tmp_path):
    bad = tmp_path / "vehicle.yaml"
    bad.write_text("mass: [\n")
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "up", "--vehicle", str(bad),
                          "--instance", str(INSTANCE), "--run-dir", str(tmp_path / "run")],
                         env=env(tmp_path / "state"), cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2
    assert str(bad) in run.stderr and "not valid YAML" in run.stderr, run.stderr
    assert "died" not in run.stderr and "exit code" not in run.stderr, run.stderr
