"""QUADSITL_GCS_PORT: where the vehicles' ground-station links send (default 14550).

The test suite points it at a port of its own (tests/conftest.py), so that its vehicles
never reach a ground station the user has open, nor the tests that listen on 14550.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import all as mavlink

from autopilot.gcs import default_gcs_port
from gcs_sitl import Up
from gcs_tools import launcher
from gcs_tools.errors import UserError


def test_the_port_comes_from_the_environment_or_is_14550(monkeypatch):
    monkeypatch.delenv("QUADSITL_GCS_PORT", raising=False)
    assert launcher.gcs_remote_port() == default_gcs_port() == 14550
    assert "udpin:127.0.0.1:14550" in launcher.connect_text([0])
    monkeypatch.setenv("QUADSITL_GCS_PORT", "24550")
    assert launcher.gcs_remote_port() == default_gcs_port() == 24550
    assert "udpin:127.0.0.1:24550" in launcher.connect_text([0])
    for bad in ("fourteen", "0", "70000"):
        monkeypatch.setenv("QUADSITL_GCS_PORT", bad)
        with pytest.raises(UserError, match="QUADSITL_GCS_PORT"):
            launcher.gcs_remote_port()


@pytest.mark.slow
def test_a_vehicle_talks_to_the_port_the_environment_names(tmp_path, monkeypatch):
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(0.5)
    port = sink.getsockname()[1]
    monkeypatch.setenv("QUADSITL_GCS_PORT", str(port))
    up = Up(tmp_path / "run", "--instance", "17", "--estimator", "truth",
            state_dir=tmp_path / "state")
    try:
        text = up.wait_up()
        assert f"udpin:127.0.0.1:{port}" in text, text
        parser = mavlink.MAVLink(None)
        heartbeat = None
        deadline = time.monotonic() + 20.0
        while heartbeat is None and time.monotonic() < deadline:
            try:
                data = sink.recv(65535)
            except socket.timeout:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 18:
                    heartbeat = m
        assert heartbeat is not None, "no heartbeat of system 18 on the named port"
    finally:
        up.stop()
        sink.close()
