"""The repository's references resolve inside the repository.

- Every "docs/model.md §N[.M]" citation in a tracked .py, .md or .yaml file names a
  section that docs/model.md has as a heading, so renumbering or deleting a section
  fails here instead of leaving a dangling citation.
- docs/model.md keeps the section layout the citations were written against
  (sections 1-9, 3.1-3.8, 4.1-4.5, 7.1-7.17).
- No tracked file points at the design brief the project was written from: it is not
  shipped, so a user's clone could not follow such a reference.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL_DOC = ROOT / "docs" / "model.md"
SUFFIXES = (".py", ".md", ".yaml")
SKIP_DIRS = {".git", "build", "dist", "__pycache__", ".pytest_cache", "node_modules", "runs"}

# "docs/model.md §8", "docs/model.md §3.6 step 5", and a citation split over two
# concatenated Python string literals ("... docs/model.md " "§8)").
CITATION = re.compile(r"docs/model\.md(?:[\"'\s])*§\s*(\d+(?:\.\d+)*)")
# "## 3. Rotor aerodynamics", "### 3.3 Vortex ring state", "### 7.15 Linearisation ..."
HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s")
# The brief's file names as separate words, case-sensitive: docs/model.md and
# docs/architecture.md do not match.  Spelled so that this file does not match itself.
BRIEF_NAME = re.compile(r"\b(?:MODEL|STYLE|ARCHITECTURE)\.md\b")
BRIEF_PATHS = ("/".join(("..", "shared")), "/".join(("shared", "design", "")))


def _is_venv(path: Path) -> bool:
    return (path / "pyvenv.cfg").exists()


def tracked_files() -> list[Path]:
    """The repository's .py/.md/.yaml files: tracked, or new and not ignored by git.

    Without git metadata (an unpacked source tree) the tree is walked instead.

    The walk skips version-control, build and cache directories, virtual
    environments and egg-info.
    """
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                              "--exclude-standard"], cwd=ROOT, capture_output=True,
                             check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        out = None
    if out:
        names = [n for n in out.decode().split("\0") if n]
        return sorted(ROOT / n for n in names
                      if n.endswith(SUFFIXES) and (ROOT / n).is_file())
    files = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        here = Path(dirpath)
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS
                       and not d.endswith(".egg-info") and not _is_venv(here / d)]
        files += [here / f for f in filenames if f.endswith(SUFFIXES)]
    return sorted(files)


def model_sections(text: str) -> set[str]:
    """Section numbers that are headings of docs/model.md (outside fenced code)."""
    sections, fenced = set(), False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m:
            sections.add(m.group(1))
    return sections


def citations(files) -> dict[str, list[str]]:
    """Cited section -> ["path:line", ...] over ``files``."""
    found: dict[str, list[str]] = {}
    for path in files:
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in CITATION.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            found.setdefault(m.group(1), []).append(f"{path.relative_to(ROOT)}:{line}")
    return found


def dangling(found: dict[str, list[str]], sections: set[str]) -> dict[str, list[str]]:
    return {sec: where for sec, where in found.items() if sec not in sections}


@pytest.fixture(scope="module")
def files():
    got = tracked_files()
    assert ROOT / "README.md" in got, "the file listing missed README.md"
    return got


@pytest.fixture(scope="module")
def sections():
    assert MODEL_DOC.is_file(), "docs/model.md is missing"
    return model_sections(MODEL_DOC.read_text(encoding="utf-8"))


def test_every_model_citation_names_an_existing_section(files, sections):
    found = citations(files)
    # The code cites the model reference in many places; none found means the
    # pattern broke, not that all is well.
    assert sum(len(v) for v in found.values()) >= 20, found
    bad = dangling(found, sections)
    assert not bad, "citations of docs/model.md sections that are not headings there: " + \
        "; ".join(f"§{sec} at {', '.join(where)}" for sec, where in sorted(bad.items()))


def test_model_reference_keeps_its_section_layout(sections):
    expected = ({str(n) for n in range(1, 10)} | {f"3.{k}" for k in range(1, 9)}
                | {f"4.{k}" for k in range(1, 6)} | {f"7.{k}" for k in range(1, 18)})
    assert not expected - sections, sorted(expected - sections, key=lambda s: [int(p) for p in
                                                                                 s.split(".")])


def test_checker_reports_a_broken_citation():
    """The checker itself can fail: a cited section missing from the headings is reported,
    and a citation split over two string literals is still read."""
    text = "## 1. One\n### 1.2 Two\n```\n## 9. not a heading: fenced\n```\n"
    secs = model_sections(text)
    assert secs == {"1", "1.2"}
    ref = "docs/model" + ".md"          # not a citation of this file's own
    sample = f'x = "see {ref} §1.2, {ref} §9 and ({ref} "\n    "§1)."\n'
    got = [m.group(1) for m in CITATION.finditer(sample)]
    assert got == ["1.2", "9", "1"]
    assert dangling({g: ["sample"] for g in got}, secs) == {"9": ["sample"]}


def test_no_file_refers_to_the_design_brief(files):
    hits = []
    for path in files:
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace")
                                 .splitlines(), 1):
            if BRIEF_NAME.search(line) or any(p in line for p in BRIEF_PATHS):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:120]}")
    assert not hits, "references to the design brief, which is not part of the project:\n" + \
        "\n".join(hits)


def test_brief_pattern_matches_only_the_brief_names():
    assert BRIEF_NAME.search("see " + "MODEL" + ".md §4") and BRIEF_NAME.search(
        "design/" + "STYLE" + ".md")
    for ok in ("docs/model.md §4.5", "docs/architecture.md, Config", "XMODEL.md"):
        assert not BRIEF_NAME.search(ok), ok
