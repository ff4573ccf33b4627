"""The paper's experiments (issue 8): each scenario flown through MAVLink only.

The claims are checked on the in-process loop (``quadsitl scenario --in-process``:
the plant, autopilot and face objects and their MAVLink bytes in one process,
reproducible bit for bit); that it is the two-process SITL's flight is shown by
``test_in_process_flies_what_two_processes_fly``, which flies hover-misalignment
both ways, and by ``tests/inprocess``.  These tests assert each of the paper's
claims with the tolerance the scenario states (gcs_tools/scenarios/paper.py).  A claim that does not hold on our model
is marked as such here, with the reason, and is never tuned away: the strict
xfail turns red the day it starts to hold.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs_tools.scenarios import run_one

pytestmark = pytest.mark.slow


def _claims(result) -> dict:
    return {c.text: c for c in result.claims}


def _run(tmp_path_factory, name, in_process=True):
    out = tmp_path_factory.mktemp(name.replace("-", "_"))
    result = run_one(name, out, "truth", None, in_process=in_process)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"] == name and len(doc["claims"]) == len(result.claims)
    for fig in result.figures:
        data = fig.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    return result


def assert_holds(result, *texts):
    claims = _claims(result)
    for text in texts:
        c = claims[text]
        assert c.holds, f"{result.name}: {c.text}: paper {c.paper}; ours {c.ours}"


# the sensors' columns: the plant's seed is the session's plus its instance, and the
# two-process session leases whichever instance is free, so their noise differs; the
# truth estimator reads none of them
SENSORS = ("accel_", "gyro_", "mag_", "baro_", "gps_")


@pytest.mark.parametrize("in_process", [True, False], ids=["in-process", "two-processes"])
def test_hover_misalignment(tmp_path_factory, in_process):
    r = _run(tmp_path_factory, "hover-misalignment", in_process)
    assert_holds(r, "attitude stabilized (within 1°)", "position stabilized, spot held at 6 s",
                 "largest excursion during recovery")
    assert r.metrics["attitude_within_1deg_s"] <= 2.0
    assert r.metrics["distance_at_6s_m"] < 0.05


def test_in_process_flies_what_two_processes_fly(tmp_path_factory):
    """hover-misalignment has no input after its start, so its flight does not depend on
    when the script's messages land: the in-process loop's truth is the two-process
    SITL's, bit for bit, over the scenario's 8 s (the processes' log runs on a little
    while the session closes).  Flown twice in process, it is the same run."""
    logs = []
    for k, in_process in enumerate((True, False, True)):
        out = tmp_path_factory.mktemp(f"misalignment_{k}")
        run_one("hover-misalignment", out, "truth", None, in_process=in_process)
        logs.append(np.load(out / "run" / "truth.npy"))
    inproc, procs, again = logs
    assert inproc.tobytes() == again.tobytes()
    assert inproc["t_s"][-1] > 7.9 and len(procs) >= len(inproc)     # 8 s, a row every 20 ms
    n = len(inproc)
    assert np.array_equal(inproc["t_s"], procs["t_s"][:n])
    compared = [c for c in inproc.dtype.names if not c.startswith(SENSORS)]
    assert len(compared) > 40                   # state, rotors, voltages, currents, wind
    for name in compared:
        assert np.array_equal(inproc[name], procs[name][:n]), name


def test_operator_forward(tmp_path_factory):
    r = _run(tmp_path_factory, "operator-forward")
    assert_holds(r, "sideways drift Y under cyclic-only flight", "distance travelled in the 6 s",
                 "excess-power climb at the transition", "stop: brakes to a hover after release",
                 "without the z integral Z rises in forward flight",
                 "the z integral removes the steady height error of forward flight")
    assert r.metrics["max_abs_y_m"] < 5e-3


def test_automatic_profile(tmp_path_factory):
    r = _run(tmp_path_factory, "automatic-profile")
    assert_holds(r, "1 m/s segment", "2 m/s segment with 1 m/s climb",
                 "stop at 30 m without significant overshoot")
    assert r.metrics["overshoot_m"] < 0.5


def test_spiral(tmp_path_factory):
    r = _run(tmp_path_factory, "spiral")
    assert_holds(r, "one working point serves every leg", "reference frame yawed in 60° steps",
                 "an alpha-helix approximated")


def test_actuators(tmp_path_factory):
    r = _run(tmp_path_factory, "actuators")
    assert_holds(r, "after transients voltages, speeds, currents constant",
                 "no bang-bang control")


def test_model_comparison(tmp_path_factory):
    r = _run(tmp_path_factory, "model-comparison")
    assert_holds(r, "no-gyro ≈ extended", "rotor speeds in the hover-to-forward transition")
    # the reference implementation's numbers (docs/model.md §8): Ω falls 361 → 350 (extended)
    # and rises to 362.3 (simple_thrust)
    assert r.metrics["extended: omega_at_6s"] == pytest.approx(350.0, abs=1.5)
    assert r.metrics["simple_thrust: omega_at_6s"] == pytest.approx(362.3, abs=1.0)


@pytest.fixture(scope="module")
def gust_hover(tmp_path_factory):
    return _run(tmp_path_factory, "gust-hover")


def test_gust_hover(gust_hover):
    assert_holds(gust_hover, "gust 3.5 m/s in X and 3 m/s in Y, 5 s rise",
                 "Z moves although the gust is horizontal")


@pytest.mark.xfail(strict=True, reason="the hover LQR has no position integral (docs/model.md §8): "
                   "the held 4.6 m/s gust leaves a steady ~1 m offset, beyond the 0.5 m we "
                   "take for 'spot held'")
def test_gust_hover_spot_held(gust_hover):
    assert_holds(gust_hover, "spot held")


def test_gust_hover_with_the_position_integral_holds_the_spot(gust_hover):
    """Not the paper's: the hold mode's ∫p (QS_POS_INT = 1) removes the offset."""
    assert_holds(gust_hover,
                 "spot held 10 s after the gust settled (extension, not the paper's: "
                 "position integral (QS_POS_INT = 1))",
                 "peak excursion below the paper design's (extension, not the paper's: "
                 "position integral (QS_POS_INT = 1))")


def test_gust_trajectory(tmp_path_factory):
    r = _run(tmp_path_factory, "gust-trajectory")
    assert_holds(r, "2 m/s segment with 1 m/s climb against the gust",
                 "the stop is followed against the gust")
