"""README.md's fenced code blocks and their ``readme-test`` markers.

A runnable block (```` ```python ````, ```` ```sh ````, ...) is preceded by an HTML
comment, which the rendered README does not show::

    <!-- readme-test: NAME -->                 run by the check NAME in test_readme.py
    <!-- readme-test: skip — REASON -->        not run in the test, for the reason given

``no-run`` is a synonym of ``skip``; the reason may follow an em dash, a hyphen or a
colon.  Blocks in other languages (diagrams, YAML shown as text) are not collected.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
RUNNABLE = {"python", "py", "sh", "bash", "shell", "console"}
_FENCE = re.compile(r"^(```+|~~~+)\s*([\w+-]*)\s*$")
_MARKER = re.compile(r"^<!--\s*readme-test:\s*(.*?)\s*-->\s*$")
_SKIP = re.compile(r"^(skip|no-run)\b\s*(?:[—–:-]\s*)?(.*)$")


@dataclass(frozen=True)
class Block:
    line: int            # 1-based line of the opening fence
    lang: str
    text: str            # the block's content, ending with a newline
    marker: str | None   # what follows "readme-test:", None without a marker

    @property
    def runnable(self) -> bool:
        return self.lang in RUNNABLE

    @property
    def skip_reason(self) -> str | None:
        """The reason of a skip marker ('' if it gives none), None if not a skip."""
        m = _SKIP.match(self.marker or "")
        return m.group(2).strip() if m else None

    @property
    def name(self) -> str | None:
        if self.marker is None or self.skip_reason is not None:
            return None
        return self.marker


def parse(text: str) -> list[Block]:
    """Every fenced block of a Markdown text, with the marker on the line before it."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start = m.group(1), m.group(2).lower(), i
        j = i + 1
        while j < len(lines) and not lines[j].startswith(fence[:3]):
            j += 1
        if j == len(lines):
            raise ValueError(f"README line {start + 1}: fence {fence!r} is never closed")
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        mm = _MARKER.match(lines[k]) if k >= 0 else None
        body = "\n".join(lines[start + 1:j]) + "\n"
        blocks.append(Block(start + 1, lang, body, mm.group(1) if mm else None))
        i = j + 1
    return blocks


def readme_blocks(path: Path = README) -> list[Block]:
    return parse(path.read_text(encoding="utf-8"))


def command_lines(block: Block) -> list[tuple[int, str]]:
    """A one-command-per-line block: (README line, command) for every line that is not
    blank or only a comment."""
    out = []
    for k, line in enumerate(block.text.splitlines()):
        if line.strip() and not line.lstrip().startswith("#"):
            out.append((block.line + 1 + k, line.split("  #")[0].rstrip()))
    return out
