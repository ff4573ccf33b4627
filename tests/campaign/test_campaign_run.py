"""Campaigns flown: rows, continuation after Ctrl-C, a failed run, the report, a rerun.

Tiny campaigns of short flights (3 s, the gust from 0.5 s over 1 s) so the file
stays fast; the flights are the in-process gust-hover of a real campaign.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from gcs_tools import cli
from gcs_tools.campaign.flight import run_one, run_seed
from gcs_tools.campaign.runner import run_campaign
from gcs_tools.campaign.spec import SpecError, spec_from_mapping

REPO = Path(__file__).resolve().parents[2]


def tiny(runs: int, seed: int = 7, **dispersions) -> dict:
    return {
        "campaign": {"name": "tiny", "seed": seed, "runs": runs},
        "flight": {"base": "gust-hover", "estimator": "truth", "duration_s": 3.0,
                   "gust_start_s": 0.5, "gust_rise_s": 1.0},
        "dispersions": dispersions or {"gust_toward_deg": {"uniform": [0.0, 360.0]},
                                       "gust_speed_m_s": {"uniform": [2.0, 6.0]},
                                       "vehicle.body.mass_kg": {"normal": [0.0, 0.05],
                                                                "relative": True}},
        "metrics": ["max_horizontal_m", "final_horizontal_m", "energy_J", "crashed"],
        "pass": {"max_horizontal_m": {"max": 0.5}, "crashed": False},
    }


def test_a_run_is_a_pure_function_of_the_spec_and_its_index():
    raw = tiny(2)
    a, b, c = run_one(raw, 1), run_one(raw, 1), run_one(raw, 0)
    assert a["status"] == "ok", a.get("traceback")
    assert a["seed"] == run_seed(7, 1)
    assert a["truth_sha256"] == b["truth_sha256"] and a["d.gust_speed_m_s"] == b["d.gust_speed_m_s"]
    assert c["truth_sha256"] != a["truth_sha256"]          # other draws, another flight
    # the gust blew (≥ 2 m/s drawn, risen within the 3 s) and the vehicle held near its spot
    assert a["gust_peak_m_s"] > 0.9 * a["d.gust_speed_m_s"]
    assert 0.0 < a["max_horizontal_m"] < 2.0 and not a["crashed"]
    assert a["energy_J"] > 0.0


def test_a_run_that_raises_is_a_failed_row_with_its_error_and_seed():
    # a negative mass: the plant refuses the vehicle file, the run does not fly
    raw = tiny(1, **{"vehicle.body.mass_kg": {"uniform": [-1.0, -0.5]}})
    row = run_one(raw, 0)
    assert row["status"] == "failed" and not row["passed"]
    assert row["seed"] == run_seed(7, 0)
    assert "mass_kg" in row["error"], row["error"]


def test_a_local_campaign_its_report_and_a_rerun(tmp_path):
    raw = tiny(4)
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(yaml.safe_dump(raw))
    out = tmp_path / "c"
    assert cli.main(["campaign", "run", str(spec_file), "-o", str(out), "--workers", "1"]) == 0
    df = pd.read_parquet(out / "results.parquet")
    assert list(df["run_id"]) == [0, 1, 2, 3]
    assert list(df["seed"]) == [run_seed(7, i) for i in range(4)]
    assert (df["status"] == "ok").all(), df["error"].tolist()
    assert ((df["d.gust_speed_m_s"] >= 2.0) & (df["d.gust_speed_m_s"] <= 6.0)).all()
    # the same command again: nothing to do, no row touched
    before = {p.name: p.read_bytes() for p in (out / "rows").iterdir()}
    assert run_campaign(spec_from_mapping(raw), out, workers=1)["ran"] == 0
    assert {p.name: p.read_bytes() for p in (out / "rows").iterdir()} == before
    # the report
    assert cli.main(["campaign", "report", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs_recorded"] == 4 and summary["passed"] == int(df["passed"].sum())
    lo, hi = summary["pass_rate_ci95"]
    assert lo <= summary["pass_rate"] <= hi
    assert set(summary["metrics"]["max_horizontal_m"]) >= {"p5", "p50", "p95"}
    assert (out / "histograms.png").stat().st_size > 1000
    # the envelope of trajectories, from each row's 5 Hz track (every 10th truth row of a
    # 3 s flight at 50 Hz: 15 points), a subset of the rows the metrics were taken from
    assert (out / "envelope.png").stat().st_size > 1000
    for _, r in df.iterrows():
        assert len(r["track_t_s"]) == len(r["track_h_m"]) == len(r["track_dz_m"]) == 15
        assert max(r["track_h_m"]) <= r["max_horizontal_m"] + 1e-12
    assert "Wilson" in (out / "report.md").read_text()
    # one run again, bit for bit, with its logs and figure
    assert cli.main(["campaign", "rerun", str(out), "2"]) == 0
    rerun = out / "rerun" / "run-000002"
    assert (rerun / "truth.npy").exists() and (rerun / "flight.png").exists()
    assert json.loads((rerun / "row.json").read_text())["truth_sha256"] == \
        df.loc[2, "truth_sha256"]


def test_ctrl_c_loses_no_finished_row_and_the_same_command_continues(tmp_path):
    raw = tiny(6, seed=11)
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(yaml.safe_dump(raw))
    out = tmp_path / "c"
    argv = [sys.executable, "-m", "gcs_tools.cli", "campaign", "run", str(spec_file), "-o",
            str(out), "--workers", "1"]
    env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen(argv, env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        # wall-clock bound on a shared, busy machine: a cluster start and two 3-s flights
        # take seconds; 120 s only says "hung"
        deadline = time.monotonic() + 120.0
        while len(list((out / "rows").glob("run-*.json"))) < 2:
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no rows"
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)             # Ctrl-C
        text = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0, text                # interrupted, not finished
    kept = {p.name: p.read_bytes() for p in (out / "rows").glob("run-*.json")}
    assert 2 <= len(kept) < 6, text
    for body in kept.values():
        assert json.loads(body)["status"] == "ok"    # every row whole
    # the same command again runs only the runs without a row
    counts = run_campaign(spec_from_mapping(raw), out, workers=1)
    assert counts["ran"] == 6 - len(kept)
    df = pd.read_parquet(out / "results.parquet")
    assert list(df["run_id"]) == list(range(6))      # each run once
    for name, body in kept.items():                  # rows from before untouched
        assert (out / "rows" / name).read_bytes() == body


def test_the_base_flight_is_the_papers_gust_hover():
    """The undispersed base flight makes the paper scenario's claims (gcs_tools.scenarios.
    paper.gust_hover, with its thresholds): the gust as applied, a steady offset beyond
    0.5 m with the paper's design (its strict xfail in tests/scenarios), the spot held
    within 5 cm 10 s after the gust settled with the position integral."""
    raw = {"campaign": {"seed": 0, "runs": 1}, "flight": {"base": "gust-hover"}}
    paper = run_one(raw, 0)
    raw["flight"]["position_integral"] = True
    posint = run_one(raw, 0)
    assert paper["status"] == posint["status"] == "ok"
    # the held gust's peak: |(3.5, 3.0)| = 4.610 m/s, to the scenario's 0.05 m/s
    assert abs(paper["gust_peak_m_s"] - 4.6098) < 0.05
    assert paper["final_horizontal_m"] > 0.5 and paper["max_abs_dz_m"] > 0.005
    assert posint["final_horizontal_m"] < 0.05 and posint["final_abs_dz_m"] < 0.05
    assert posint["max_horizontal_m"] < paper["max_horizontal_m"]
    assert not paper["crashed"] and not posint["crashed"]


def test_a_steady_wind_and_turbulence_under_the_gust_and_the_settling_time():
    """The flight's wind keys reach the plant (SIM_WIND_*) and are dispersible; the
    settling time is counted from the gust's full strength.

    No gust, a steady 3 m/s from the east (blowing west), the paper's design (no position
    integral): the vehicle settles west of the spot, as the held gust leaves it off (0.99 m
    in 4.6 m/s; the drag is about quadratic in the airspeed, so 3 m/s leaves over 0.2 m).
    With moderate turbulence on top (W20 15.4 m/s: σ_u about 2.9 m/s at 10 m), the wind
    seen is no longer the steady 3 m/s (the turbulence's correlation time here is L/V ≈
    25 s, longer than the run, so only a change is asserted, not a size).
    """
    base = {"campaign": {"seed": 0, "runs": 1},
            "flight": {"base": "gust-hover", "duration_s": 12.0, "gust_speed_m_s": 0.0,
                       "gust_start_s": 0.0, "gust_rise_s": 1.0, "wind_speed_m_s": 3.0,
                       "wind_from_deg": 90.0}}
    steady = run_one(base, 0)
    assert steady["status"] == "ok", steady["error"]
    assert abs(steady["gust_peak_m_s"] - 3.0) < 0.01              # the wind that blew
    assert steady["final_horizontal_m"] > 0.2 and not steady["crashed"]
    # settled within the run: offset steady to 5 cm for the last part of it
    assert 0.0 < steady["settling_time_s"] < 12.0 - 1.0 - 2.0
    base["flight"]["turbulence_w20_m_s"] = 15.4
    turbulent = run_one(base, 0)
    assert turbulent["status"] == "ok", turbulent["error"]
    assert abs(turbulent["gust_peak_m_s"] - 3.0) > 0.1           # the turbulence blew
    # dispersible, and validated like the other flight numbers
    spec = spec_from_mapping({**base, "dispersions": {"wind_from_deg": {
        "uniform": [0.0, 360.0]}}}, "wind.yaml")
    assert [d.name for d in spec.dispersions] == ["wind_from_deg"]


def _mission_file(path: Path) -> Path:
    """Take off to 3 m, 6 m north, land there: a QGroundControl .plan with its home."""
    from pymavlink.dialects.v20 import all as mavlink

    from gcs_tools.mission_transfer import WireItem
    from gcs_tools.planfile import Plan, write_plan_file
    home = (47.397742, 8.545594, 488.0)              # not the plant's default: it follows
    items = [WireItem.at_offset(home, 0.0, 0.0, 3.0, command=mavlink.MAV_CMD_NAV_TAKEOFF),
             WireItem.at_offset(home, 6.0, 0.0, 3.0),
             WireItem.at_offset(home, 6.0, 0.0, 0.0, command=mavlink.MAV_CMD_NAV_LAND)]
    write_plan_file(Plan(mission=items, home=home), path)
    return path


def test_a_mission_file_as_the_base_flight(tmp_path):
    """base: mission flies the file from the ground at its planned home, in a dispersed
    wind; each run lands where the file says (0.5 m: twice the crosswind mission's
    touchdown goal of issue 14, for a shorter flight with less time to learn the wind)."""
    plan = _mission_file(tmp_path / "hop.plan")
    raw = {"campaign": {"seed": 5, "runs": 2},
           "flight": {"base": "mission", "mission": str(plan), "estimator": "truth",
                      "position_integral": True, "wind_speed_m_s": 3.0, "duration_s": 60.0},
           "dispersions": {"wind_from_deg": {"uniform": [0.0, 360.0]}},
           "pass": {"mission_completed": True, "crashed": False,
                    "max_tracking_error_m": {"max": 1.0}}}
    rows = [run_one(raw, i) for i in range(2)]
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert r["mission_completed"] and not r["crashed"], r
        assert math.hypot(r["landed_from_home_n_m"] - 6.0, r["landed_from_home_e_m"]) < 0.5, r
        assert r["max_tracking_error_m"] < 1.0 and r["passed"], r
        assert abs(r["gust_peak_m_s"] - 3.0) < 0.01                 # the wind, no gust
        assert math.isnan(r["max_horizontal_m"])                    # a hover's metric
    assert rows[0]["d.wind_from_deg"] != rows[1]["d.wind_from_deg"]
    # refused before anything flies: no file, a file for another base, a file that is not one
    for flight, key in [({"base": "mission"}, "flight.mission"),
                        ({"base": "gust-hover", "mission": str(plan)}, "flight.mission"),
                        ({"base": "mission", "mission": str(tmp_path / "none.plan")},
                         "flight.mission")]:
        with pytest.raises(SpecError) as info:
            spec_from_mapping({"campaign": {"seed": 1, "runs": 1}, "flight": flight}, "m.yaml")
        assert info.value.key == key, str(info.value)


def test_a_failsafe_the_vehicle_announced_is_counted_and_named():
    """``failsafes`` counts the vehicle's "Failsafe: ..." STATUSTEXTs in the run's gcs.tlog.
    A battery that starts at 10 % (below BAT_LOW_THR, 15 %) is announced as low once the
    first battery report arrives; a full one gives none, and a pass criterion can ask for
    none."""
    raw = tiny(1, **{"vehicle.battery.initial_soc": {"grid": [1.0, 0.1]}})
    raw["metrics"] = ["failsafes", "crashed"]
    raw["pass"] = {"failsafes": {"max": 0}}
    full, low = run_one(raw, 0), run_one(raw, 1)
    assert full["status"] == low["status"] == "ok", (full["error"], low["error"])
    assert full["d.vehicle.battery.initial_soc"] == 1.0
    assert low["d.vehicle.battery.initial_soc"] == 0.1
    assert full["failsafes"] == 0 and full["first_failsafe"] == "" and full["passed"]
    assert low["failsafes"] >= 1 and not low["passed"]
    assert low["first_failsafe"].startswith("Failsafe: battery low"), low["first_failsafe"]


def test_design_dispersed_flies_a_controller_designed_on_the_dispersed_vehicle(tmp_path):
    """``design: dispersed``: each run's controller is designed on its own (dispersed)
    vehicle; ``nominal`` flies the paper's design on it.  The plant starts at its own hover
    trim, so a controller designed on the same vehicle sees no error in the first frame and
    commands its design's trim voltages; on a plant 30 % heavier that trim is 1.18 times
    the nominal one (the rotor speed alone rises √1.3 = 1.14 times; the motors' resistive
    drop rises with the load).  The nominal design instead sees the heavier plant's faster
    rotors as an error.  A worker keeps a bounded number of schedules."""
    from autopilot.schedule import design_schedule
    from gcs_tools.campaign import flight as campaign_flight
    first_u = {}
    for design in ("nominal", "dispersed"):
        raw = tiny(1, **{"vehicle.body.mass_kg": {"grid": [0.3], "relative": True}})
        raw["flight"]["design"] = design
        row = run_one(raw, 0, keep_dir=str(tmp_path / design))
        assert row["status"] == "ok", row["error"]
        assert row["d.vehicle.body.mass_kg"] == pytest.approx(1.3)
        first_u[design] = np.load(tmp_path / design / "control.npy")[0]
    trim = design_schedule(tmp_path / "dispersed" / "vehicle.yaml").gains("hover", 0.0, 0.0).u0
    nominal_trim = design_schedule(None).gains("hover", 0.0, 0.0).u0
    assert 1.1 < trim[0] / nominal_trim[0] < 1.25
    for j in range(4):
        # the first command's residual: the plant's first frame is its trim to float32
        assert abs(first_u["dispersed"][f"u{j + 1}_V"] - trim[j]) < 0.01
        assert abs(first_u["nominal"][f"u{j + 1}_V"] - trim[j]) > 0.5
    for k in range(campaign_flight.SCHEDULES_KEPT + 2):        # more dispersed designs
        raw = tiny(1, **{"vehicle.body.mass_kg": {"grid": [0.01 * (k + 1)],
                                                  "relative": True}})
        raw["flight"].update(design="dispersed", duration_s=0.2, gust_start_s=0.0,
                             gust_rise_s=0.1)
        assert run_one(raw, 0)["status"] == "ok"
    assert len(campaign_flight._SCHEDULES) <= campaign_flight.SCHEDULES_KEPT
