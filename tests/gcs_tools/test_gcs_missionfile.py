"""Mission files: QGroundControl .plan and QGC WPL 110, read, checked and written."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from gcs_tools import planfile as mf
from gcs_tools.planfile import MissionFileError

FIXTURES = Path(__file__).parent / "fixtures"
SURVEY = FIXTURES / "survey_gliwice.plan"
SQUARE = FIXTURES / "square.waypoints"


def test_qgc_plan_mission_fence_and_rally_on_the_wire():
    plan = mf.read_plan_file(SURVEY)
    assert plan.kind == "plan"
    assert plan.home == (50.2885, 18.6773, 0.0)
    # mission: takeoff, waypoint, change speed, waypoint, loiter time, return
    assert [i.command for i in plan.mission] == [22, 16, 178, 16, 19, 20]
    takeoff, wp = plan.mission[0], plan.mission[1]
    assert (takeoff.frame, takeoff.x, takeoff.y, takeoff.z) == (3, 502885000, 186773000, 3.0)
    assert math.isnan(takeoff.param4)                 # null in the file is NaN on the wire
    assert (wp.x, wp.y) == (502885903, 186773002)     # degE7, rounded
    speed = plan.mission[2]
    assert (speed.frame, speed.param1, speed.param2, speed.param3) == (2, 1.0, 1.5, -1.0)
    # fence: a 4-vertex inclusion polygon, a 3-vertex exclusion, two circles
    cmds = [i.command for i in plan.fence]
    assert cmds == [5001] * 4 + [5002] * 3 + [5003, 5004]
    assert [i.param1 for i in plan.fence[:7]] == [4.0] * 4 + [3.0] * 3   # vertex counts
    assert plan.fence[7].param1 == 80.5 and plan.fence[8].param1 == 4.0    # radii
    assert all(i.frame == mf.FRAME_GLOBAL for i in plan.fence)
    # rally: two points, relative altitude
    assert [(i.command, i.frame, i.z) for i in plan.rally] == [(5100, 3, 10.0), (5100, 3, 12.5)]


def test_plan_written_back_reads_as_the_same_items():
    plan = mf.read_plan_file(SURVEY)
    text = mf.format_plan(plan)
    again = mf.parse_plan(text)
    assert again.same_content(plan) and again.home == plan.home
    doc = json.loads(text)
    # QGroundControl's layout: the keys it writes, the fence regrouped into shapes
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert doc["mission"]["version"] == 2 and doc["geoFence"]["version"] == 2
    assert [len(p["polygon"]) for p in doc["geoFence"]["polygons"]] == [4, 3]
    assert [p["inclusion"] for p in doc["geoFence"]["polygons"]] == [True, False]
    assert [c["circle"]["radius"] for c in doc["geoFence"]["circles"]] == [80.5, 4]
    first = doc["mission"]["items"][0]
    assert first["params"][3] is None and first["AltitudeMode"] == 1 and first["doJumpId"] == 1
    assert "Altitude" not in doc["mission"]["items"][2]          # DO_CHANGE_SPEED: no position
    # written twice: byte-identical
    assert mf.format_plan(again) == text


def test_wpl_reads_qgc_long_numbers_and_home_line():
    plan = mf.read_plan_file(SQUARE)
    assert plan.kind == "wpl"
    assert plan.home == pytest.approx((50.2885, 18.6773, 0.0))
    assert [i.command for i in plan.mission] == [22, 16, 16, 16]      # line 0 is home
    assert plan.mission[1].x == 502885450
    text = mf.format_wpl(plan)
    assert text.splitlines()[0] == "QGC WPL 110"
    assert text.splitlines()[2].split("\t")[:4] == ["1", "0", "3", "22"]
    again = mf.parse_wpl(text)
    assert again.same_content(plan)
    assert mf.format_wpl(again) == text


def test_float32_values_written_shortest():
    assert mf.shortest32(mf.f32(0.15)) == 0.15
    assert mf.shortest32(mf.f32(1.5)) == 1.5 and isinstance(mf.shortest32(3.0), int)
    assert mf.shortest32(float("nan")) is None
    item = mf.make_item(3, 16, [0.1, 0, 0, None, 50.1234567, 18.7654321, 12.3])
    params = mf.item_params(item)
    assert params == [0.1, 0, 0, None, 50.1234567, 18.7654321, 12.3]


def _plan_doc():
    return json.loads(SURVEY.read_text())


@pytest.mark.parametrize("edit, fault", [
    (lambda d: d.__setitem__("fileType", "Mission"), "fileType"),
    (lambda d: d["mission"]["items"][1]["params"].pop(), "mission.items[1].params"),
    (lambda d: d["mission"]["items"][3]["params"].__setitem__(4, 95.0),
     "mission.items[3].params[4]"),
    (lambda d: d["mission"]["items"][0].__setitem__("frame", 99), "mission.items[0].frame"),
    (lambda d: d["mission"]["items"][2].pop("command"), "mission.items[2].command: missing"),
    (lambda d: d["mission"]["items"][2].__setitem__("autoContinue", "yes"),
     "mission.items[2].autoContinue"),
    (lambda d: d["geoFence"]["polygons"][1]["polygon"].pop(), "geoFence.polygons[1].polygon"),
    (lambda d: d["geoFence"]["circles"][0]["circle"].__setitem__("radius", -3),
     "geoFence.circles[0].circle.radius"),
    (lambda d: d["rallyPoints"]["points"][1].pop(), "rallyPoints.points[1]"),
    (lambda d: d["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition: missing"),
    (lambda d: d["mission"].__setitem__("version", 1), "mission.version"),
])
def test_malformed_plan_names_the_key(edit, fault):
    doc = _plan_doc()
    edit(doc)
    with pytest.raises(MissionFileError) as err:
        mf.parse_plan(json.dumps(doc), "bad.plan")
    assert f"bad.plan: {fault}" in str(err.value)


def test_complex_item_rejected_by_name():
    doc = _plan_doc()
    doc["mission"]["items"].insert(2, {"type": "ComplexItem", "complexItemType": "survey",
                                       "version": 5})
    with pytest.raises(MissionFileError) as err:
        mf.parse_plan(json.dumps(doc), "survey.plan")
    msg = str(err.value)
    assert "mission.items[2]" in msg and "ComplexItem 'survey'" in msg


def test_plan_json_syntax_error_names_the_line():
    text = SURVEY.read_text().replace('"radius": 80.5', '"radius": 80.5,', 1)
    with pytest.raises(MissionFileError) as err:
        mf.parse_plan(text, "broken.plan")
    line = next(k for k, l in enumerate(text.splitlines(), 1) if '"radius": 80.5,' in l) + 1
    assert f"broken.plan: line {line} column" in str(err.value)


@pytest.mark.parametrize("mangle, fault", [
    (lambda ls: ls.__setitem__(0, "QGC WPL 120"), "line 1: expected the header"),
    (lambda ls: ls.__setitem__(4, ls[4].replace("\t0.5\t", "\tfast\t")),
     "line 5: field 5 (param1): 'fast' is not a number"),
    (lambda ls: ls.__setitem__(2, ls[2].rsplit("\t", 1)[0]), "line 3: expected 12"),
    (lambda ls: ls.__setitem__(4, "7" + ls[4][1:]), "line 5: item index 7 out of sequence"),
    (lambda ls: ls.__setitem__(3, ls[3].replace("50.288544999999999", "91.5")),
     "line 4: field 9 param5 (x / latitude)"),
    (lambda ls: ls.__setitem__(1, ls[1][:-1] + "2"), "line 2: field 12 (autocontinue)"),
])
def test_malformed_wpl_names_the_line(mangle, fault):
    lines = SQUARE.read_text().splitlines()
    mangle(lines)
    with pytest.raises(MissionFileError) as err:
        mf.parse_wpl("\n".join(lines) + "\n", "bad.waypoints")
    assert f"bad.waypoints: {fault}" in str(err.value)


def test_unknown_file_kind_and_missing_file(tmp_path):
    (tmp_path / "x.txt").write_text("hello\n")
    with pytest.raises(MissionFileError, match="neither"):
        mf.read_plan_file(tmp_path / "x.txt")
    with pytest.raises(MissionFileError, match="no such file"):
        mf.read_plan_file(tmp_path / "nope.plan")


def test_fence_from_vehicle_must_be_whole_polygons():
    plan = mf.read_plan_file(SURVEY)
    with pytest.raises(ValueError, match="fence item 0"):
        mf.fence_to_plan(plan.fence[1:4])          # a 4-vertex polygon missing a vertex
