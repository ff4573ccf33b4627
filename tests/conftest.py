"""Test-session setup shared by every test directory."""

import os
import tempfile


def pytest_configure(config):
    # The autopilot persists its parameters per instance (issue 5); tests must neither
    # read a user's saved parameters nor leave theirs behind for the next run.
    os.environ.setdefault("QUADSITL_STATE_DIR", tempfile.mkdtemp(prefix="quadsitl-test-state-"))
