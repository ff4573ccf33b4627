"""`quadsitl up --instances 3`: three vehicles, distinct system ids, each reachable and flyable."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from gcs_sitl import Up
from gcs_tools.cli import main
from gcs_tools.link import Link, LinkError, is_vehicle_heartbeat

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    base = tmp_path_factory.mktemp("gcs_fleet")
    up = Up(base / "run", "--instances", "3", "--estimator", "truth", state_dir=base / "state",
            ground_station_port=True)
    text = up.wait_up(timeout=300)
    yield up, text
    up.stop()


def test_one_summary_for_three_vehicles(fleet):
    up, text = fleet
    assert text.count("quadsitl is up") == 1 and "3 vehicles" in text
    assert "system ids 1..3" in text and "udpin:127.0.0.1:14550" in text
    for vid, port, hil in ((1, 14540, 4560), (2, 14541, 4561), (3, 14542, 4562)):
        row = next(line.split() for line in text.splitlines()
                   if line.strip().startswith(f"{vid} ") and str(port) in line)
        assert row[:4] == [str(vid), str(vid), str(port), str(hil)]
        assert (up.run_dir / f"vehicle{vid}" / "truth.npy").exists()


def heartbeats(url: str, seconds: float) -> set:
    with Link(url, heartbeat=False) as link:
        seen = set()
        end = link.clock() + seconds
        while link.clock() < end:
            for m in link.recv(0.1):
                if m.get_type() == "HEARTBEAT" and is_vehicle_heartbeat(m):
                    seen.add((m.get_srcSystem(), m.get_srcComponent()))
        return seen


def test_each_api_port_is_its_own_vehicle(fleet):
    for k in range(3):
        assert heartbeats(f"udpin:127.0.0.1:{14540 + k}", 1.5) == {(k + 1, 1)}


def test_spaced_3_m_apart_north_as_px4_sitl(fleet):
    """PX4's multi-vehicle SITL spawns vehicle N 3·N m along its world's y (north): the
    homes (HOME_POSITION, the truth estimate's NED origin) are 3 m apart north."""
    homes = {}
    for k in range(3):
        with Link(f"udpin:127.0.0.1:{14540 + k}", heartbeat=False) as link:
            end = link.clock() + 10.0
            while k not in homes and link.clock() < end:
                for m in link.recv(0.1):
                    if m.get_type() == "HOME_POSITION":
                        homes[k] = (m.latitude * 1e-7, m.longitude * 1e-7)
    assert set(homes) == {0, 1, 2}
    for k in (1, 2):
        dn = np.radians(homes[k][0] - homes[0][0]) * 6371000.0
        # degE7 is 1.1 cm of latitude: 0.02 m covers the rounding of both homes
        assert abs(dn - 3.0 * k) < 0.02, (k, dn)
        assert homes[k][1] == homes[0][1]


def test_all_three_on_the_ground_station_port(fleet):
    try:
        seen = heartbeats("udpin:127.0.0.1:14550", 2.5)
    except LinkError:
        pytest.skip("udp 14550 is taken (a ground station is open)")
    # (other simulators on this machine may send there too: ours are 1, 2 and 3)
    assert {1, 2, 3} <= {s for s, _ in seen}


def test_all_three_fly_at_once(fleet):            # last: it stops the fleet
    up, _ = fleet
    # vehicle 2 through the shared ground-station port, picked by system id; 1 and 3 on
    # their own API ports
    connects = {1: ["--connect", "udpin:127.0.0.1:14540"],
                2: ["--connect", "udpin:127.0.0.1:14550", "--sysid", "2"],
                3: ["--connect", "udpin:127.0.0.1:14542"]}
    try:
        Link("udpin:127.0.0.1:14550").close()
    except LinkError:
        connects[2] = ["--connect", "udpin:127.0.0.1:14541"]
    codes = {}

    def fly(vid):
        codes[vid] = main(["fly", "--takeoff", "1.5", "--hover", "1", "--timeout", "240",
                           "--wait", "30", *connects[vid]])

    threads = [threading.Thread(target=fly, args=(vid,)) for vid in (1, 2, 3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    assert codes == {1: 0, 2: 0, 3: 0}
    assert up.stop() == 0                 # the truth logs are complete once it has stopped
    for vid in (1, 2, 3):
        truth = np.load(up.run_dir / f"vehicle{vid}" / "truth.npy")
        assert -truth["p_d_m"].min() > 1.3, vid             # it climbed to ~1.5 m ...
        assert -truth["p_d_m"][-1] < 0.2, vid               # ... and is back on the ground
