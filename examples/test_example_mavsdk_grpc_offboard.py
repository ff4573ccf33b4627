"""A user's offboard script on the gRPC MAVSDK API (``pip install mavsdk-grpc``), tested
against quadsitl.

Most existing MAVSDK-Python scripts are written for this API (``System()``,
``await drone.connect(...)``); since MAVSDK 4 it ships as ``mavsdk-grpc`` and is
imported as ``mavsdk_grpc``. ``fly_east`` is the code under test: take off, fly
east at 1 m/s in offboard velocity control until 5 m east, hold, land.
"""

import asyncio
import math
import socket

import numpy as np
import pytest

mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
from mavsdk_grpc import System  # noqa: E402
from mavsdk_grpc.offboard import VelocityNedYaw  # noqa: E402

EAST_M, SPEED_M_S = 5.0, 1.0


async def fly_east(system_address: str, grpc_port: int) -> None:
    drone = System(port=grpc_port)          # a port of its own: tests may run in parallel
    await drone.connect(system_address=system_address)
    async for health in drone.telemetry.health():
        if health.is_armable and health.is_global_position_ok and health.is_home_position_ok:
            break
    await drone.action.set_takeoff_altitude(3.0)
    await drone.action.arm()
    await drone.action.takeoff()
    async for pv in drone.telemetry.position_velocity_ned():
        if -pv.position.down_m > 2.7:
            break
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
    await drone.offboard.start()
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, SPEED_M_S, 0.0, 90.0))
    async for pv in drone.telemetry.position_velocity_ned():
        if pv.position.east_m >= EAST_M:
            break
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
    await drone.offboard.stop()
    await drone.action.land()
    async for in_air in drone.telemetry.in_air():
        if not in_air:
            break


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_offboard_velocity_leg_east_then_land(quadsitl_vehicle):
    # The script reacts to telemetry, which comes at MAVSDK's rates in wall-clock time:
    # pace the lockstep simulation at 4x real time so that a 10 Hz position stream is a
    # sample every 0.4 simulated seconds, not every 1-2 s as at full lockstep speed.
    v = quadsitl_vehicle(seed=5, speed=4.0)
    asyncio.run(asyncio.wait_for(fly_east(v.api_url, _free_tcp_port()), timeout=300))
    v.wait_until(lambda s: s.landed and not s.armed, sim_s=60, what="landed and disarmed")
    v.stop()
    truth = v.truth()
    n, e, ve = truth["p_n_m"], truth["p_e_m"], truth["v_e_m_s"]
    leg = (e > 1.0) & (e < EAST_M - 1.0)             # the middle of the leg, at speed
    assert leg.sum() > 50                           # > 1 s of truth samples at 50 Hz
    # The offboard velocity loop holds 1 m/s: the truth's median within 0.1 m/s (10 %),
    # the speed-hold error the trajectory tests allow for the automatic mode's ∫v design.
    assert abs(np.median(ve[leg]) - SPEED_M_S) < 0.1
    # It stopped where the script said: late by at most the age of the script's last
    # position sample (0.4 s at 1 m/s) plus the hold's braking distance (it brakes from
    # 1 m/s at 0.5 m/s² or harder: at most 1 m), and early or off its line by at most
    # the EKF's horizontal error with the default GPS (0.58 m at 1σ; 2σ allowed).
    assert EAST_M - 1.2 < e[-1] < EAST_M + 0.4 + 1.0 + 1.2
    assert abs(n[-1]) < 1.2
