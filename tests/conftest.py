"""Test-session setup shared by every test directory."""

import os
import socket
import tempfile

_GCS_SINK = None


def pytest_configure(config):
    global _GCS_SINK
    # The autopilot persists its parameters per instance (issue 5); tests must neither
    # read a user's saved parameters nor leave theirs behind for the next run.
    os.environ.setdefault("QUADSITL_STATE_DIR", tempfile.mkdtemp(prefix="quadsitl-test-state-"))
    # The vehicles the tests start send their ground-station link to a port of this test
    # process (bound, never read: the kernel drops what overflows), not to 14550: so they
    # never reach a ground station the user has open, nor the tests that listen on 14550
    # as a user's tools do (the README's, `--instances 3`), also under pytest-xdist.
    # Those tests take the variable out of their processes' environment.
    if "QUADSITL_GCS_PORT" not in os.environ:
        _GCS_SINK = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        _GCS_SINK.bind(("127.0.0.1", 0))
        os.environ["QUADSITL_GCS_PORT"] = str(_GCS_SINK.getsockname()[1])


def pytest_unconfigure(config):
    if _GCS_SINK is not None:
        _GCS_SINK.close()
