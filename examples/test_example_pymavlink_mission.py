"""A user's pymavlink mission script, tested against quadsitl with the pytest plugin.

``fly_square`` is the code under test: plain pymavlink, as a user writes it. It
uploads a mission by the mission protocol, arms, starts it and returns. The test
then judges the flight on the vehicle's simulated clock and on the plant's truth.
"""

import math

from pymavlink import mavutil

LEGS_NED_M = [(10.0, 0.0), (10.0, 10.0)]      # waypoints, north/east of home
ALT_M = 5.0


def fly_square(url: str, home_lat: float, home_lon: float) -> None:
    """Upload takeoff, two waypoints and a land, arm, start the mission."""
    m = mavutil.mavlink_connection(url, source_system=245)
    m.wait_heartbeat(timeout=30)
    per_m = 1.0 / 111_319.49                   # degrees of latitude per metre
    items = [(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, home_lat, home_lon)]
    for n, e in LEGS_NED_M:
        items.append((mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, home_lat + n * per_m,
                      home_lon + e * per_m / math.cos(math.radians(home_lat))))
    items.append((mavutil.mavlink.MAV_CMD_NAV_LAND, items[-1][1], items[-1][2]))
    m.mav.mission_count_send(m.target_system, m.target_component, len(items))
    while True:
        req = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                           blocking=True, timeout=10)
        assert req is not None, "the vehicle stopped asking for mission items"
        if req.get_type() == "MISSION_ACK":
            assert req.type == mavutil.mavlink.MAV_MISSION_ACCEPTED, req
            break
        cmd, lat, lon = items[req.seq]
        m.mav.mission_item_int_send(
            m.target_system, m.target_component, req.seq,
            mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
            0, 0, 0, math.nan, int(lat * 1e7), int(lon * 1e7), ALT_M)
    for command, params in ((mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                            (mavutil.mavlink.MAV_CMD_MISSION_START, (0, 0))):
        for _ in range(60):                    # arming waits for the estimator
            m.mav.command_long_send(m.target_system, m.target_component, command, 0,
                                    *params, *([0] * (7 - len(params))))
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            if ack is not None and ack.command == command and ack.result == 0:
                break
        else:
            raise AssertionError(f"command {command} refused: {ack}")
    m.close()


def test_square_mission_reaches_every_waypoint_and_lands_on_the_last(quadsitl_vehicle):
    v = quadsitl_vehicle(seed=1)
    v.wait_until(lambda s: not math.isnan(s.lat_deg), sim_s=30, what="a global position")
    fly_square(v.pymavlink_url, v.state.lat_deg, v.state.lon_deg)
    # the script's last ACK came on the API link; the harness hears the arming on its
    # own link a moment later: wait for it, or "landed and disarmed" is the old state
    v.wait_until(lambda s: s.armed, sim_s=10, what="armed by the script")
    v.wait_until(lambda s: s.landed and not s.armed, sim_s=120,
                 what="landed and disarmed at the end of the mission")
    # every item after the takeoff reported reached, in order
    assert v.state.mission_reached[-len(LEGS_NED_M) - 1:] == [1, 2, 3]
    v.stop()                                    # the truth log is complete once stopped
    truth = v.truth()
    n, e = truth["p_n_m"][-1], truth["p_e_m"][-1]
    # Touchdown where the land item is, to within 1.5 m: the EKF's horizontal error
    # with the default GPS (0.3 m white noise plus 0.5 m slow wander, so about 0.6 m
    # at 1σ... taken twice, and a 0.3 m allowance for the landing controller).
    assert math.hypot(n - LEGS_NED_M[-1][0], e - LEGS_NED_M[-1][1]) < 1.5
    # and it flew the legs at the mission's height: truth reached 5 m ± 1 m
    assert -truth["p_d_m"].min() > ALT_M - 1.0
