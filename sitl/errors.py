"""The plant's user errors, importable without the model's numeric kernels.

``quadsitl`` reports these in one line for every subcommand, so its entry point
imports them; taking them from :mod:`sitl.model` would load numba into every
``quadsitl`` command, ``quadsitl up``'s launcher and the ground tools included
(``benchmarks/startup.py``: the launcher's CPU to ready went from 0.37 s to 0.18 s).
:mod:`sitl.model` re-exports both.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration file (vehicle, initial state, ...) is malformed."""

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        super().__init__(f"{source}: {key}: {message}")


class TrimError(RuntimeError):
    """A working point that does not exist or was not found."""
