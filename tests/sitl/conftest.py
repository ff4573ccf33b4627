"""Fixtures shared by the plant-process tests (tests/sitl/test_plant_*.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from harness import REPO, Responder, feedback_policy, reference_plant


@pytest.fixture(scope="session")
def warm_kernels():
    """Compile (or load) the model's numba kernels once, here, before any plant process.

    After a change under sitl/model/ the first process to import it recompiles for tens
    of seconds; several plant processes starting cold would each do it within their
    responders' timeouts.  One frame of an in-process Plant fills the on-disk cache.
    """
    from sitl.model import load_vehicle
    from sitl.plant import InitialState, Plant
    for initial in (None, InitialState(p_ned=(0.0, 0.0, -10.0), airborne=True)):
        plant = Plant(load_vehicle(None), initial=initial)
        plant.frame()
        plant.set_commands([0.3] * 4, True)
        plant.advance()


@pytest.fixture(scope="session")
def hover_trim() -> dict:
    """The hover trim as ``quadsitl trim --json`` prints it (u_h = 4.46331 V per motor)."""
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "trim", "--json"],
                         capture_output=True, text=True, check=True, cwd=REPO,
                         env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=120)
    return json.loads(out.stdout)


@pytest.fixture(scope="session")
def u_hover(hover_trim) -> list:
    return list(hover_trim["voltage_V"])


@pytest.fixture(scope="session")
def vehicle():
    from sitl.model import load_vehicle
    return load_vehicle(None)


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory, u_hover, warm_kernels):
    """Lockstep, seed 3, airborne at 10 m, accelerometer-feedback hover, 1.5 s, lossless.

    Several tests (determinism, fuzz, lossy link, autopilot restart) must reproduce its
    truth log byte for byte.
    """
    run_dir = tmp_path_factory.mktemp("reference")
    with reference_plant(run_dir) as plant:
        r = Responder(plant.port, feedback_policy(u_hover), system_id=plant.system_id)
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
        assert plant.wait(10) == 0, plant.output()
    return {"dir": run_dir, "bytes": plant.truth_bytes(), "truth": plant.truth(),
            "frames": r.frames}
