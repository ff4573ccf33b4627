"""Keep numba's on-disk kernel cache consistent with the sources.

numba keys a cached kernel on its own source file only, but compiles the
kernels it calls (in other files) into it: after an edit to ``rotor.py`` the
cached ``dynamics.step`` would still run the old rotor.  Before the kernels
are imported we hash all kernel sources and drop the cache when they changed.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_KERNEL_SOURCES = ("frames.py", "rotor.py", "powertrain.py", "dynamics.py")


def ensure_fresh() -> None:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in _KERNEL_SOURCES:
        digest.update((here / name).read_bytes())
    stamp_text = digest.hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "kernels.stamp"
    try:
        if stamp.read_text() == stamp_text:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for path in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            path.unlink(missing_ok=True)
        stamp.write_text(stamp_text)
    except OSError:
        pass   # read-only install: numba falls back to its own cache locator
