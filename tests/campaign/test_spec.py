"""Campaign specs, seeds, draws, the row store and the pass-rate interval: no flight flown."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_tools import cli
from gcs_tools.campaign.flight import draws, run_seed
from gcs_tools.campaign.report import wilson_interval
from gcs_tools.campaign.spec import SpecError, load_spec, spec_from_mapping
from gcs_tools.campaign.store import Store
from gcs_tools.errors import UserError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "campaigns" / "gust_hover_mc.yaml"


def example() -> dict:
    return yaml.safe_load(EXAMPLE.read_text())


def test_the_example_spec_is_the_papers_gust_experiment():
    spec = load_spec(EXAMPLE)
    assert spec.runs == 200 and spec.flight["base"] == "gust-hover"
    # the paper's gust: 3.5 m/s north and 3 m/s east (§4.5)
    speed, toward = spec.flight["gust_speed_m_s"], math.radians(spec.flight["gust_toward_deg"])
    assert speed * math.cos(toward) == pytest.approx(3.5)
    assert speed * math.sin(toward) == pytest.approx(3.0)
    assert {d.name for d in spec.dispersions} == {"gust_toward_deg", "gust_speed_m_s",
                                                   "vehicle.body.mass_kg"}


def _set(data: dict, dotted: str, value):
    node = data
    *path, last = dotted.split("/")
    for k in path:
        node = node[k]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value


_DELETE = object()
MALFORMED = [
    ("surprise", 1, "surprise"),
    ("campaign/runs", 0, "campaign.runs"),
    ("campaign/seed", "twelve", "campaign.seed"),
    ("campaign/seed", _DELETE, "campaign.seed"),
    ("flight/base", "barrel-roll", "flight.base"),
    ("flight/estimator", "oracle", "flight.estimator"),
    ("flight/duration_s", -1.0, "flight.duration_s"),
    ("flight/wind_speed_m_s", -1.0, "flight.wind_speed_m_s"),
    ("flight/turbulence_w20_m_s", 40.0, "flight.turbulence_w20_m_s"),
    ("flight/position_integral", "no", "flight.position_integral"),
    ("flight/gust_speed", 3.0, "flight.gust_speed"),
    ("dispersions/wind_color", {"uniform": [0, 1]}, "dispersions.wind_color"),
    ("dispersions/vehicle.body.weight_kg", {"uniform": [0, 1]},
     "dispersions.vehicle.body.weight_kg"),
    ("dispersions/gust_speed_m_s", {"uniform": [6.0, 2.0]}, "dispersions.gust_speed_m_s.uniform"),
    ("dispersions/gust_speed_m_s", {"normal": [4.0, -1.0]}, "dispersions.gust_speed_m_s.normal"),
    ("dispersions/gust_speed_m_s", {"uniform": [1, 2], "normal": [1, 2]},
     "dispersions.gust_speed_m_s"),
    ("dispersions/gust_speed_m_s", {"uniform": [1, 2], "relativ": True},
     "dispersions.gust_speed_m_s.relativ"),
    ("metrics", ["max_horizontal_m", "happiness"], "metrics[1]"),
    ("pass/max_horizontal_m", {"max": "half a metre"}, "pass.max_horizontal_m.max"),
    ("pass/crashed", {"max": 0}, "pass.crashed"),
    ("pass/luck", {"min": 1}, "pass.luck"),
]


@pytest.mark.parametrize("where,value,key", MALFORMED, ids=[m[2] for m in MALFORMED])
def test_a_malformed_spec_is_refused_with_the_key_at_fault(where, value, key):
    data = example()
    _set(data, where, value)
    with pytest.raises(SpecError) as info:
        spec_from_mapping(data, "bad.yaml")
    assert info.value.key == key, str(info.value)
    assert str(info.value).startswith(f"bad.yaml: {key}: ")


def test_the_command_refuses_a_malformed_spec_before_anything_runs(tmp_path, capsys):
    data = example()
    data["dispersions"]["gust_speed_m_s"] = {"uniform": [6.0, 2.0]}
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    assert cli.main(["campaign", "run", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "dispersions.gust_speed_m_s.uniform" in err and "above high" in err
    assert not out.exists()                    # no directory, no cluster, no run


def test_run_seeds_derive_from_the_campaign_seed_and_the_index():
    seeds = [run_seed(2014, i) for i in range(1000)]
    assert seeds == [run_seed(2014, i) for i in range(1000)]
    assert len(set(seeds)) == 1000             # 1000 draws of 2^32: a clash is 1e-4 likely
    assert run_seed(2015, 0) != run_seed(2014, 0)


def test_draws_follow_the_spec():
    spec = load_spec(EXAMPLE)
    d = [draws(spec, run_seed(spec.seed, i)) for i in range(400)]
    assert d[7] == draws(spec, run_seed(spec.seed, 7))
    mass = np.array([x["vehicle.body.mass_kg"] for x in d])
    speed = np.array([x["gust_speed_m_s"] for x in d])
    assert 0.8 <= mass.min() and mass.max() <= 1.2          # the clip
    # relative N(0, 0.05) on the 1.0 kg of the vehicle file: the mean of 400 draws is
    # within 4 standard errors (4 * 0.05 / 20 = 0.01) of 1.0, and the spread near 0.05
    assert abs(mass.mean() - 1.0) < 0.01
    assert 0.04 < mass.std() < 0.06                          # ±20 %: 400 draws, σ_s ≈ 3.5 %
    assert 2.0 <= speed.min() and speed.max() <= 6.0


def test_the_wilson_interval():
    # textbook values (z = 1.96): 5 of 10 -> 0.2366 .. 0.7634; 0 of 10 -> 0 .. 0.2775
    lo, hi = wilson_interval(5, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.2366, 0.7634)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and round(hi, 4) == 0.2775
    lo, hi = wilson_interval(10, 10)
    # the upper end is exactly 1 in arithmetic, within an ulp or two in floating point
    assert round(lo, 4) == 0.7225 and hi == pytest.approx(1.0, abs=1e-12)


def test_the_store_keeps_one_row_per_run_and_one_spec(tmp_path):
    spec = load_spec(EXAMPLE)
    store = Store.create_or_continue(tmp_path / "c", spec)
    store.write_row({"run_id": 3, "seed": 1, "status": "ok", "passed": True})
    store.write_row({"run_id": 3, "seed": 1, "status": "ok", "passed": True})   # again
    store.write_row({"run_id": 4, "seed": 2, "status": "lost", "passed": False})
    store.write_row({"run_id": 5, "seed": 3, "status": "failed", "passed": False,
                     "error": "ValueError: x"})
    assert store.done() == {3, 5}              # a lost run is run again, a failed one is not
    df = store.combine()
    assert list(df["run_id"]) == [3, 4, 5]
    import pandas as pd
    assert list(pd.read_parquet(store.parquet)["run_id"]) == [3, 4, 5]
    assert not list(store.rows_dir.glob(".*"))         # no temporary file left behind
    # the same directory with another spec is refused; with the same one it continues
    other = copy.deepcopy(spec.raw)
    other["campaign"]["runs"] = 201
    with pytest.raises(UserError, match="another spec"):
        Store.create_or_continue(tmp_path / "c", spec_from_mapping(other))
    assert Store.create_or_continue(tmp_path / "c", spec).done() == {3, 5}
    assert json.loads((tmp_path / "c" / "campaign.json").read_text())["runs"] == 200


def test_the_position_integral_example_draws_the_same_runs():
    posint = load_spec(EXAMPLE.with_name("gust_hover_mc_posint.yaml"))
    paper = load_spec(EXAMPLE)
    assert posint.flight == dict(paper.flight, position_integral=True)
    assert paper.flight["position_integral"] is False
    assert (posint.seed, posint.runs, posint.dispersions) == \
        (paper.seed, paper.runs, paper.dispersions)


def test_a_grid_flies_runs_at_every_point_and_draws_the_rest_per_run():
    data = example()
    data["campaign"]["runs"] = 2
    data["dispersions"] = {"gust_speed_m_s": {"grid": [2.0, 4.0, 6.0]},
                           "gust_toward_deg": {"grid": [0.0, 90.0]},
                           "vehicle.body.mass_kg": {"normal": [0.0, 0.05], "relative": True}}
    spec = spec_from_mapping(data, "grid.yaml")
    assert spec.runs == 2 * 3 * 2                        # runs per point × the grid's points
    d = [draws(spec, run_seed(spec.seed, i), i) for i in range(spec.runs)]
    points = [(x["gust_speed_m_s"], x["gust_toward_deg"]) for x in d]
    # every point twice, in order, the last grid name fastest
    assert points == [(s, t) for s in (2.0, 4.0, 6.0) for t in (0.0, 90.0) for _ in range(2)]
    masses = [x["vehicle.body.mass_kg"] for x in d]
    assert len(set(masses)) == len(masses)               # drawn per run, not per point
    # a grid spends no random number: the mass is what a spec without the grids draws
    plain = dict(data, dispersions={"vehicle.body.mass_kg": data["dispersions"][
        "vehicle.body.mass_kg"]})
    plain_spec = spec_from_mapping(plain, "plain.yaml")
    assert masses[5] == draws(plain_spec, run_seed(spec.seed, 5), 5)["vehicle.body.mass_kg"]
    for bad, key in [({"grid": []}, "dispersions.gust_speed_m_s.grid"),
                     ({"grid": [1.0, "x"]}, "dispersions.gust_speed_m_s.grid[1]"),
                     ({"grid": [1.0], "clip": [0, 1]}, "dispersions.gust_speed_m_s.clip")]:
        data["dispersions"] = {"gust_speed_m_s": bad}
        with pytest.raises(SpecError) as info:
            spec_from_mapping(data, "bad.yaml")
        assert info.value.key == key, str(info.value)


def test_the_mission_example_spec_loads_with_its_mission_file():
    spec = load_spec(EXAMPLE.parent / "mission_wind_mc.yaml")
    assert spec.flight["base"] == "mission" and spec.runs == 100
    assert Path(spec.flight["mission"]).name == "triangle.plan"
    assert Path(spec.flight["mission"]).is_absolute()      # resolved beside the spec
    assert spec.flight["gust_speed_m_s"] == 0.0            # no gust unless asked for
