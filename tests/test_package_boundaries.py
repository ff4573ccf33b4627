"""What each package may import (docs/architecture.md, "Packages and what each may import").

Read from the source with ``ast``, so an import inside a function counts as much as one
at the top of a module:

- ``sitl`` imports nothing of ``autopilot`` or ``gcs_tools``;
- ``autopilot`` imports nothing of ``gcs_tools``, and of ``sitl`` only ``sitl.model``
  (design: trim, linearise, the vehicle file) and ``sitl.errors`` (the model's user errors);
- ``gcs_tools`` imports ``sitl`` and ``autopilot`` only where :data:`GCS_ALLOWED` says,
  each with its reason: the two processes' entry points and ``quadsitl design`` in the
  command line's mapping, the model's public API, and the in-process loop
  (``gcs_tools.inprocess``), which composes the plant's and the autopilot's objects;
- so the packages' import graph has no loop, and ``python -m sitl`` / ``python -m
  autopilot`` run without loading ``gcs_tools`` (checked on real processes);
- and the autopilot process, its design cached, runs without the model's numba kernels.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sitl", "autopilot", "gcs_tools")

# gcs_tools module -> what of sitl / autopilot it may import, and why
GCS_ALLOWED = {
    "gcs_tools.cli": {
        "sitl.cli": "quadsitl plant: the plant's entry point",
        "autopilot.run": "quadsitl autopilot: the autopilot's entry point",
        "autopilot.cli": "quadsitl design registers itself",
        "sitl.model": "quadsitl trim",
        "sitl.errors": "ConfigError/TrimError printed as one line (without the kernels)",
    },
    "gcs_tools.launcher": {
        "sitl.plant": "the plant's default home, to space the vehicles of one launch",
    },
    "gcs_tools.inprocess": {
        # the in-process closed loop composes the two processes' objects on a memory
        # wire, as the launcher composes the processes on loopback UDP: a ground tool is
        # the only place allowed to hold both sides (sitl and autopilot share no code)
        "sitl.server": "the plant's HIL server, stepped frame by frame on the memory wire",
        "sitl.plant": "the plant object, its default home and rates (as quadsitl plant)",
        "sitl.model": "the vehicle file, as quadsitl plant loads it",
        "autopilot.app": "the autopilot object on the memory wire",
        "autopilot.gcs": "its ground-station face on the memory wire",
        "autopilot.schedule": "the gain schedule, as quadsitl autopilot designs it",
    },
    "gcs_tools.campaign.flight": {
        # a campaign's run flies on gcs_tools.inprocess; these are its inputs, read as the
        # processes read them
        "sitl.initial_state": "the base flight's initial state, parsed as quadsitl plant "
                              "--initial-state parses it",
        "sitl.model": "the vehicle file's default path, the base of a dispersed copy",
        "autopilot.schedule": "the design vehicle's gain schedule, designed (or loaded from "
                              "the cache) once per worker process, not once per run",
    },
    "gcs_tools.campaign.spec": {
        "sitl.model": "the default vehicle file, whose numbers a dispersion may name",
    },
    "gcs_tools.scenarios.session": {
        # a paper scenario in process (InProcessSession) flies on gcs_tools.inprocess with
        # the inputs quadsitl up would read
        "sitl.initial_state": "the scenario's initial state, parsed as quadsitl plant "
                              "--initial-state parses it",
        "autopilot.schedule": "the gain schedule (of a design variant), as quadsitl "
                              "autopilot --design-variant designs it",
    },
    "gcs_tools.scenarios.report": {
        "sitl.model": "the model's frames (E123 angles) for the scenario figures",
    },
    "gcs_tools.scenarios.robustness": {
        # the scenarios that are not the paper's fly on gcs_tools.inprocess; these are their
        # inputs and the linear margin of the nominal gains on a mismatched plant
        "sitl.plant": "the plant's default home, for the mission's waypoints",
        "sitl.model": "the vehicle file's default path, the base of a mismatched copy",
        "sitl.wind": "the Dryden σ and L the measured turbulence is checked against",
        "autopilot.schedule": "the nominal gains and the true plant's hover linearization",
        "autopilot.lqr": "a mode's augmented system (A_m, B_m), closed by the nominal K",
    },
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every import in ``path``, relative ones resolved;
    ``from a import b`` gives ``a.b``."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            out += [(node.lineno, f"{module}.{a.name}") for a in node.names]
    return out


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _all_imports(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, name in _imports(path):
            yield _module_name(path), f"{path.relative_to(ROOT)}:{line}", name


def test_the_reader_resolves_relative_and_lazy_imports():
    names = {n for _, _, n in _all_imports("sitl")}
    assert "sitl.cli.main" in names            # sitl/__main__.py: from .cli import main
    names = {n for _, _, n in _all_imports("gcs_tools")}
    assert "gcs_tools.lifeline.die_with_parent" in names     # inside a function of cli.py
    assert "gcs_tools.errors.UserError" in names             # from ..errors (scenarios)


def test_sitl_imports_neither_autopilot_nor_gcs_tools():
    bad = [f"{where}: {name}" for _, where, name in _all_imports("sitl")
           if _within(name, "autopilot") or _within(name, "gcs_tools")]
    assert not bad, bad


def test_autopilot_imports_no_gcs_tools_and_of_sitl_only_the_model():
    bad = [f"{where}: {name}" for _, where, name in _all_imports("autopilot")
           if _within(name, "gcs_tools")
           or (_within(name, "sitl") and not _within(name, "sitl.model")
               and not _within(name, "sitl.errors") and not _within(name, "sitl.spare_cpu"))]
    assert not bad, bad


def test_gcs_tools_uses_sitl_and_autopilot_only_where_allowed():
    bad = []
    for module, where, name in _all_imports("gcs_tools"):
        if not (_within(name, "sitl") or _within(name, "autopilot")):
            continue
        allowed = GCS_ALLOWED.get(module, {})
        if not any(_within(name, prefix) for prefix in allowed):
            bad.append(f"{where}: {name}")
    assert not bad, bad


def test_the_packages_import_graph_has_no_loop():
    edges = {p: set() for p in PACKAGES}
    for package in PACKAGES:
        for _, _, name in _all_imports(package):
            top = name.split(".")[0]
            if top in PACKAGES and top != package:
                edges[package].add(top)
    # a topological order exists: repeatedly remove a package nothing left depends on
    left = dict(edges)
    while left:
        leaves = [p for p, deps in left.items() if not deps & set(left)]
        assert leaves, f"import loop among {sorted(left)}: {left}"
        for p in leaves:
            del left[p]
    assert edges["sitl"] == set() and edges["autopilot"] == {"sitl"}


def _run_snippet(code: str) -> str:
    """``python -c code`` from the repository root; its standard output (it must succeed)."""
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return run.stdout


@pytest.mark.parametrize("package", ["sitl", "autopilot"])
def test_a_process_runs_its_own_command_line_without_gcs_tools(package):
    # `python -m <package> --help`, then the modules it loaded
    code = ("import runpy, sys\n"
            f"sys.argv = [{package!r}, '--help']\n"
            "try:\n"
            f"    runpy.run_module({package!r}, run_name='__main__')\n"
            "except SystemExit as exc:\n"
            "    status = exc.code\n"
            "print('STATUS', status)\n"
            "print('LOADED', sorted(m for m in sys.modules if m.split('.')[0] == 'gcs_tools'))\n")
    out = _run_snippet(code)
    assert f"usage: python -m {package}" in out and "--instance" in out
    assert "STATUS 0" in out and "LOADED []" in out, out


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux /proc")
def test_the_autopilot_process_runs_without_the_model_kernels(tmp_path):
    """With its design cached, the autopilot process loads no numba (0.25 s of CPU at every
    start): it reads the vehicle file for the cache's key, and only a design loads the
    kernels. The plant beside it does load them, which shows the check can see them."""
    from autopilot.schedule import design_schedule
    from gcs_tools.testing import SitlVehicle
    design_schedule()                       # the cache the autopilot process reads
    with SitlVehicle(tmp_path, estimator="truth") as v:
        pid = v.proc.pid
        kids = [int(k) for k in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
        maps = {}
        for k in kids:
            argv = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
            role = "plant" if b"plant" in argv else "autopilot" if b"autopilot" in argv else None
            maps[role] = Path(f"/proc/{k}/maps").read_text()
    assert set(maps) == {"plant", "autopilot"}, sorted(maps)
    assert "llvmlite" in maps["plant"]
    assert "llvmlite" not in maps["autopilot"]


def test_the_three_packages_map_geodetic_coordinates_on_one_sphere():
    # each package keeps its own constant (they share no code); a launch's vehicle spacing
    # (gcs_tools), the plant's GPS and the autopilot's NED mapping must agree exactly
    from autopilot.geo import EARTH_RADIUS_M as autopilot_r
    from gcs_tools.telemetry import EARTH_RADIUS_M as gcs_r
    from sitl.sensors import EARTH_RADIUS_M as plant_r
    assert autopilot_r == plant_r == gcs_r == 6371000.0


def test_the_flying_autopilot_does_not_import_the_design_libraries():
    """A vehicle start loads a cached gain schedule: python-control (with scipy.signal and
    matplotlib, ~1.3 s of imports) and scipy.optimize (the trim solver, ~0.45 s) are for
    the design only, so the modules an autopilot process flies with must not load them.
    Every test's vehicle start pays for what is imported here."""
    code = ("import sys\n"
            "import autopilot.app, autopilot.run, autopilot.gcs.face, autopilot.estimator\n"
            "heavy = ('control', 'scipy.optimize', 'scipy.signal', 'matplotlib')\n"
            "print('LOADED', sorted(m for m in sys.modules if m in heavy))\n")
    out = _run_snippet(code)
    assert "LOADED []" in out, out


def test_quadsitl_up_and_its_processes_parse_their_command_lines_without_the_kernels():
    """Parsing a ``quadsitl`` command line loads no numba (the design command's module and
    the model's errors used to bring it): the processes' command line is built alone,
    and the full one imports the model only when a command runs.  The launcher and the
    ground tools then never load it; the plant loads the kernels when it builds its
    model, and the autopilot when it loads its vehicle file for the gain schedule."""
    code = ("import sys\n"
            "from gcs_tools import cli\n"
            "assert cli._process_command(['-v', 'autopilot', '--instance', '3']) == 'autopilot'\n"
            "assert cli._process_command(['up', '--lockstep']) is None\n"
            "names = cli.build_parser('autopilot')._subparsers._group_actions[0].choices\n"
            "assert sorted(names) == ['autopilot'], sorted(names)\n"
            "assert 'numba' not in sys.modules\n"
            "cli.build_parser()\n"
            "print('NUMBA', 'numba' in sys.modules)\n")
    out = _run_snippet(code)
    assert "NUMBA False" in out, out
