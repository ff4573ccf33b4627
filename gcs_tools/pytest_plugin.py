"""pytest plugin: ``quadsitl_vehicle``, a simulated vehicle per test, on ports of its own
(and ``quadsitl_plant``, the plant alone, for a test that brings its own autopilot).

Installing quadsitl registers this plugin (a ``pytest11`` entry point), so a
user's tests need no conftest::

    def test_my_survey(quadsitl_vehicle):
        v = quadsitl_vehicle(seed=3, wind_m_s=(4, 0, 0))
        run_my_script(v.api_url)
        v.wait_until(lambda s: s.landed and not s.armed, sim_s=300)
        assert v.distance_from_home_m() < 1.0

``quadsitl_vehicle(**options)`` starts a lockstep vehicle and returns a
:class:`gcs_tools.testing.SitlVehicle` (its options are that class's). It may
be called more than once in a test, for several vehicles. Every vehicle is
stopped and its ports freed when the test ends, however it ends.

``quadsitl_plant(**options)`` starts the plant process alone (``python -m
sitl``, lockstep by default) and returns a :class:`gcs_tools.testing.SitlPlant`:
the autopilot under test talks to it on ``plant.port`` as system
``plant.system_id``. Plants are kept, reported and stopped as vehicles are.

Run directories go under ``--quadsitl-runs DIR`` (default: pytest's temporary
directory). A failed test keeps its vehicles' and plants' run directories, and
its report gets a section with the path and the last lines of each process
log; ``--quadsitl-keep`` keeps every run. With pytest-xdist each worker takes
instances of its own (see :class:`gcs_tools.testing.InstanceLease`).

Importing this module costs nothing at pytest start: the simulator's own
packages are imported only when a vehicle or a plant starts.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Protocol

import pytest

_FLEET = pytest.StashKey["_Fleet"]()
_FAILED = pytest.StashKey[bool]()


def pytest_addoption(parser) -> None:
    group = parser.getgroup("quadsitl", "quadsitl simulated vehicles")
    group.addoption("--quadsitl-keep", action="store_true", default=False,
                    help="keep every quadsitl run directory (by default only failed "
                         "tests' are kept)")
    group.addoption("--quadsitl-runs", metavar="DIR", default=None,
                    help="where quadsitl run directories go (default: under pytest's "
                         "temporary directory)")


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "quadsitl: the test flies a quadsitl simulated vehicle")


class _Run(Protocol):
    """What the fleet needs of a simulator (a SitlVehicle, a SitlPlant)."""

    run_dir: Path

    def start(self) -> "_Run": ...

    def log_tail(self) -> str: ...

    def close(self) -> None: ...


class _Fleet:
    """The simulators (vehicles and plants) one test started."""

    def __init__(self, base: Path, test_name: str):
        self.base = base
        self.name = re.sub(r"[^A-Za-z0-9_.-]+", "_", test_name)[:80]
        self.runs: list[_Run] = []

    def start(self, kind, **options):
        """``kind(run_dir, **options).start()`` in a run directory of its own."""
        run_dir = self.base / f"{self.name}-{len(self.runs) + 1}"
        k = 1
        while run_dir.exists():                      # a rerun of the same test name
            k += 1
            run_dir = self.base / f"{self.name}-{len(self.runs) + 1}.{k}"
        run = kind(run_dir, **options)
        self.runs.append(run)
        return run.start()

    def report_text(self) -> str:
        out = []
        for run in self.runs:
            out.append(f"quadsitl run directory kept: {run.run_dir}")
            out.append(run.log_tail())
        return "\n".join(out)

    def close(self, keep: bool) -> None:
        for run in self.runs:
            run.close()
            if not keep:
                shutil.rmtree(run.run_dir, ignore_errors=True)


@pytest.fixture
def _quadsitl_fleet(request, tmp_path_factory):
    """The test's simulators, whichever fixture started them: stopped when it ends, their
    run directories kept if it failed (or with ``--quadsitl-keep``)."""
    runs = request.config.getoption("--quadsitl-runs")
    base = Path(runs) if runs else tmp_path_factory.getbasetemp() / "quadsitl"
    base.mkdir(parents=True, exist_ok=True)
    fleet = _Fleet(base, request.node.name)
    request.node.stash[_FLEET] = fleet
    yield fleet
    failed = request.node.stash.get(_FAILED, False)
    keep = failed or request.config.getoption("--quadsitl-keep")
    fleet.close(keep)


@pytest.fixture
def quadsitl_vehicle(_quadsitl_fleet):
    """Start a simulated vehicle: ``quadsitl_vehicle(seed=..., wind_m_s=..., ...)``.

    Returns a :class:`gcs_tools.testing.SitlVehicle`; see it for the options.
    """
    def start(**options):
        from .testing import SitlVehicle
        return _quadsitl_fleet.start(SitlVehicle, **options)
    return start


@pytest.fixture
def quadsitl_plant(_quadsitl_fleet):
    """Start the plant alone: ``quadsitl_plant(seed=..., plant_args=("--duration", 2), ...)``.

    Returns a :class:`gcs_tools.testing.SitlPlant`, listening on ``port`` for the
    autopilot under test (system ``system_id``); see it for the options.
    """
    def start(**options):
        from .testing import SitlPlant
        return _quadsitl_fleet.start(SitlPlant, **options)
    return start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    fleet = item.stash.get(_FLEET, None)
    if fleet is not None and fleet.runs and report.failed:
        item.stash[_FAILED] = True
        # while the simulators still run, so the logs' last lines are the failure's
        report.sections.append(("quadsitl", fleet.report_text()))
