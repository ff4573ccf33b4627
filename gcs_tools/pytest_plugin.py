"""pytest plugin: ``quadsitl_vehicle``, a simulated vehicle per test, on ports of its own.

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

Run directories go under ``--quadsitl-runs DIR`` (default: pytest's temporary
directory). A failed test keeps its vehicles' run directories, and its report
gets a section per vehicle with the path and the last lines of each process
log; ``--quadsitl-keep`` keeps every run. With pytest-xdist each worker takes
instances of its own (see :class:`gcs_tools.testing.InstanceLease`).

Importing this module costs nothing at pytest start: the simulator's own
packages are imported only when a vehicle starts.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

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


class _Fleet:
    """The vehicles one test started."""

    def __init__(self, base: Path, test_name: str):
        self.base = base
        self.name = re.sub(r"[^A-Za-z0-9_.-]+", "_", test_name)[:80]
        self.vehicles: list = []

    def start(self, **options):
        from .testing import SitlVehicle
        run_dir = self.base / f"{self.name}-{len(self.vehicles) + 1}"
        k = 1
        while run_dir.exists():                      # a rerun of the same test name
            k += 1
            run_dir = self.base / f"{self.name}-{len(self.vehicles) + 1}.{k}"
        vehicle = SitlVehicle(run_dir, **options)
        self.vehicles.append(vehicle)
        return vehicle.start()

    def report_text(self) -> str:
        out = []
        for v in self.vehicles:
            out.append(f"quadsitl run directory kept: {v.run_dir}")
            out.append(v.log_tail())
        return "\n".join(out)

    def close(self, keep: bool) -> None:
        for v in self.vehicles:
            v.close()
            if not keep:
                shutil.rmtree(v.run_dir, ignore_errors=True)


@pytest.fixture
def quadsitl_vehicle(request, tmp_path_factory):
    """Start a simulated vehicle: ``quadsitl_vehicle(seed=..., wind_m_s=..., ...)``.

    Returns a :class:`gcs_tools.testing.SitlVehicle`; see it for the options.
    """
    runs = request.config.getoption("--quadsitl-runs")
    base = Path(runs) if runs else tmp_path_factory.getbasetemp() / "quadsitl"
    base.mkdir(parents=True, exist_ok=True)
    fleet = _Fleet(base, request.node.name)
    request.node.stash[_FLEET] = fleet
    yield fleet.start
    failed = request.node.stash.get(_FAILED, False)
    keep = failed or request.config.getoption("--quadsitl-keep")
    fleet.close(keep)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    fleet = item.stash.get(_FLEET, None)
    if fleet is not None and fleet.vehicles and report.failed:
        item.stash[_FAILED] = True
        # while the vehicles still run, so the logs' last lines are the failure's
        report.sections.append(("quadsitl", fleet.report_text()))
