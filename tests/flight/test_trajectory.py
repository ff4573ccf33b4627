"""Trajectory generation: jerk-limited speed profiles, paths, corner blends, the helix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.trajectory import (Arc, Helix, Line, MotionLimits, Path, ProfileError, SpeedCaps,
                                  Trajectory, Zone, change_distance, change_time, heading_profile,
                                  helix_entry, plan_profile, polyline_path, wrap_pi)

LIM = MotionLimits(accel_m_s2=1.5, jerk_m_s3=3.0)


def sampled(prof, dt=0.001):
    t = np.arange(0.0, prof.duration_s + 0.5, dt)
    s, v, a = np.array([prof.sample(tt) for tt in t]).T
    return t, s, v, a


def test_s_curve_closed_form():
    # Δv = 2 ≥ A²/J = 0.75: trapezoidal acceleration, T = Δv/A + A/J
    assert change_time(0.0, 2.0, LIM) == pytest.approx(2.0 / 1.5 + 0.5)
    # Δv = 0.3 < 0.75: triangular acceleration, T = 2 sqrt(Δv/J)
    assert change_time(1.0, 1.3, LIM) == pytest.approx(2.0 * math.sqrt(0.1))
    # mean speed (v0 + v1)/2: the curve is point-symmetric
    assert change_distance(1.0, 2.0, LIM) == pytest.approx(1.5 * change_time(1.0, 2.0, LIM))
    assert change_distance(2.0, 2.0, LIM) == 0.0


@pytest.mark.parametrize("zones", [
    [Zone(30.0, 2.0)],                                  # long: reaches cruise
    [Zone(0.8, 2.0)],                                   # short: never reaches cruise
    [Zone(10.0, 1.0), Zone(20.0, 2.236)],               # the paper's §4.3 profile
    [Zone(5.0, 2.0), Zone(0.3, 0.4), Zone(5.0, 2.0)],   # a slow corner between fast legs
])
def test_profile_respects_limits_and_stops_exactly(zones):
    prof = plan_profile(zones, LIM)
    t, s, v, a = sampled(prof)
    L = sum(z.length_m for z in zones)
    assert prof.length_m == pytest.approx(L)
    assert abs(prof.end_error_m) < 1e-9
    assert s[-1] == pytest.approx(L) and v[-1] == 0.0
    assert np.all(np.diff(s) >= -1e-12)                        # never backwards
    assert np.max(np.abs(a)) <= LIM.accel_m_s2 + 1e-9
    jerk = np.diff(a) / np.diff(t)
    assert np.max(np.abs(jerk)) <= LIM.jerk_m_s3 + 1e-6
    assert np.max(np.abs(np.diff(v))) < 2e-3                   # continuous speed
    assert np.max(np.abs(np.diff(a))) < 4e-3                   # and acceleration
    # every zone's limit holds inside the zone
    starts = np.cumsum([0.0] + [z.length_m for z in zones])
    for k, z in enumerate(zones):
        inside = (s > starts[k] + 1e-9) & (s < starts[k + 1] - 1e-9)
        assert np.all(v[inside] <= z.v_max_m_s + 1e-9)


def test_paper_profile_cruises_at_each_speed():
    prof = plan_profile([Zone(10.0, 1.0), Zone(20.0, 2.236)], LIM)
    assert prof.junction_speeds == pytest.approx([0.0, 1.0, 0.0])
    t, s, v, a = sampled(prof)
    assert v[(s > 3) & (s < 9.9)] == pytest.approx(1.0)
    assert v[(s > 15) & (s < 25)] == pytest.approx(2.236)


def test_short_zone_peak_below_limit():
    prof = plan_profile([Zone(0.8, 2.0)], LIM)
    assert 0.0 < prof.peak_speed_m_s < 2.0
    # accelerate and brake back to back: twice the S-curve to the peak
    assert 2.0 * change_distance(0.0, prof.peak_speed_m_s, LIM) == pytest.approx(0.8, abs=1e-6)


def test_brake_from_speed_and_infeasible_start():
    v0 = 2.5
    d = change_distance(v0, 0.0, LIM)
    prof = plan_profile([Zone(d * 1.0001, v0)], LIM, v_start=v0)
    t, s, v, a = sampled(prof)
    assert v[0] == v0 and s[-1] == pytest.approx(d * 1.0001)
    assert np.all(np.diff(v) <= 1e-12)
    with pytest.raises(ProfileError):
        plan_profile([Zone(0.5 * d, v0)], LIM, v_start=v0)


def test_stop_junction_forces_rest():
    prof = plan_profile([Zone(5.0, 2.0), Zone(5.0, 2.0)], LIM, stops={1})
    assert prof.junction_speeds[1] == 0.0
    t, s, v, a = sampled(prof)
    k = np.argmin(np.abs(s - 5.0))
    assert v[k] < 0.05


def test_polyline_corner_blend_is_tangent_and_inside_acceptance():
    pts = [[0, 0, -5], [10, 0, -5], [10, 10, -5]]
    path, piece_leg, stops = polyline_path(pts, [0, 2.0, 0])
    assert [type(p).__name__ for p in path.pieces] == ["Line", "Arc", "Line"]
    assert stops == [] and piece_leg == [0, 0, 1]
    arc = path.pieces[1]
    assert arc.radius_m == pytest.approx(2.0)                 # d / tan(45°)
    # position and tangent continuous at both ends of the arc
    for s_join in (path.starts[1], path.starts[2]):
        p_a, t_a, _ = path.sample(s_join - 1e-9)
        p_b, t_b, _ = path.sample(s_join + 1e-9)
        assert np.linalg.norm(p_a - p_b) < 1e-6
        assert np.linalg.norm(t_a - t_b) < 1e-6
    # the mark of the corner is the arc's nearest point: within the acceptance radius
    p_mark, _, k = path.sample(path.marks[0])
    assert np.linalg.norm(p_mark - np.array(pts[1])) == pytest.approx(2.0 * (math.sqrt(2) - 1))
    assert np.linalg.norm(k) == pytest.approx(1.0 / arc.radius_m)
    assert path.marks[-1] == pytest.approx(path.length_m)


def test_polyline_stops_at_sharp_and_vertical_corners():
    path, _, stops = polyline_path([[0, 0, 0], [10, 0, 0], [0, 0.5, 0]], [0, 2, 0])
    assert stops == [1]                                        # ~177° turn
    path, _, stops = polyline_path([[0, 0, 0], [0, 0, -5], [10, 0, -5]], [0, 2, 0])
    assert stops == [1]                                        # out of a vertical leg
    path, _, stops = polyline_path([[0, 0, 0], [5, 0, 0], [10, 0, 0]], [0, 2, 0])
    assert stops == [] and len(path.pieces) == 2               # collinear: straight through


def test_zones_take_per_leg_speeds_and_climb_caps():
    pts = [[0, 0, -10], [10, 0, -10], [30, 0, -20]]
    path, piece_leg, stops = polyline_path(pts, [0, 2, 0])
    caps = [SpeedCaps(cruise_m_s=1.0), SpeedCaps(cruise_m_s=2.0)]
    zones = path.zones([caps[piece_leg[k]] for k in range(len(path.pieces))])
    # climbing leg: 2 m/s horizontal, 1 m/s up is both caps at once: 3D speed √5
    assert zones[2].v_max_m_s == pytest.approx(math.sqrt(5.0))
    assert zones[1].v_max_m_s == pytest.approx(1.0)            # the blend: the slower leg
    assert zones[0].v_max_m_s == pytest.approx(1.0)


def test_descent_cap_keeps_far_from_vortex_ring():
    caps = SpeedCaps(cruise_m_s=3.0, climb_m_s=1.0, descent_m_s=1.0)
    down = np.array([0.0, 0.0, 1.0])
    assert caps.along(down) == pytest.approx(1.0)
    steep = np.array([0.6, 0.0, 0.8])
    assert caps.along(steep) * 0.8 == pytest.approx(1.0)       # vertical part 1 m/s


def test_helix_geometry():
    h = Helix((10.0, 0.0), 5.0, math.pi, 2 * 2 * math.pi, -10.0, -16.0, clockwise=True)
    assert h.length_m == pytest.approx(math.hypot(2 * 2 * math.pi * 5.0, 6.0))
    ss = np.linspace(0.0, h.length_m, 400)
    for s in ss:
        p, t, k = h.sample(s)
        assert math.hypot(p[0] - 10.0, p[1]) == pytest.approx(5.0)
        assert np.linalg.norm(t) == pytest.approx(1.0)
        # numerical tangent and curvature agree with the closed forms
        p2, t2, _ = h.sample(min(s + 1e-5, h.length_m))
        if s + 1e-5 <= h.length_m:
            assert np.allclose((p2 - p) / 1e-5, t, atol=1e-4)
            assert np.allclose((t2 - t) / 1e-5, k, atol=1e-4)
    # height linear in arc length, from z0 to z1
    assert h.sample(0.0)[0][2] == pytest.approx(-10.0)
    assert h.sample(h.length_m / 2)[0][2] == pytest.approx(-13.0)
    assert h.sample(h.length_m)[0][2] == pytest.approx(-16.0)
    # clockwise seen from above: from south of the centre, next comes west
    p, t, _ = h.sample(0.0)
    assert p[:2] == pytest.approx([5.0, 0.0]) and t[1] < 0
    # 2 full turns end where they started
    assert h.sample(h.length_m)[0][:2] == pytest.approx([5.0, 0.0], abs=1e-9)
    ccw = Helix((0.0, 0.0), 5.0, 0.0, math.pi, 0.0, 0.0, clockwise=False)
    assert ccw.sample(0.0)[1][1] < 0                           # from north, heading west


def test_helix_speed_cap_is_the_lateral_acceleration():
    h = Helix((0.0, 0.0), 5.0, 0.0, 2 * math.pi, 0.0, 0.0)
    caps = SpeedCaps(cruise_m_s=10.0, lateral_accel_m_s2=1.5)
    assert h.v_max(caps) == pytest.approx(math.sqrt(1.5 * 5.0))


def test_helix_entry_point():
    p, phi = helix_entry((10.0, 0.0), 5.0, np.array([0.0, 0.0, -3.0]))
    assert p == pytest.approx([5.0, 0.0, -3.0]) and phi == pytest.approx(math.pi)


def test_trajectory_sample_velocity_and_acceleration_are_derivatives():
    path, _, stops = polyline_path([[0, 0, -5], [10, 0, -5], [10, 10, -6]], [0, 2, 0])
    zones = path.zones(SpeedCaps(2.0, 1.0, 1.0, 1.5))
    traj = Trajectory(path, plan_profile(zones, LIM, 0.0, set(stops)), 3.0, 0.0, zones)
    dt = 1e-4
    for t in np.linspace(3.0, traj.t_end_s - 0.01, 60):
        a, b = traj.sample(t), traj.sample(t + dt)
        assert np.allclose((b.p_ned - a.p_ned) / dt, a.v_ned, atol=2e-3)
        assert np.allclose((b.v_ned - a.v_ned) / dt, a.a_ned, atol=5e-2)
    assert traj.sample(traj.t_end_s + 1).done
    assert traj.sample(traj.t_end_s + 1).p_ned == pytest.approx([10, 10, -6])


def test_vertical_piece_keeps_the_heading_ahead():
    path = Path([Line([0, 0, 0], [0, 0, -5]), Line([0, 0, -5], [0, 10, -5])])
    zones = path.zones(SpeedCaps())
    traj = Trajectory(path, plan_profile(zones, LIM, 0.0, {1}), 0.0, 1.0, zones)
    assert traj.sample(0.5).heading_rad == pytest.approx(math.pi / 2)   # east, the next leg
    assert traj.first_heading() == pytest.approx(math.pi / 2)


def test_heading_profile_turns_the_short_way():
    prof, sign = heading_profile(math.radians(170), math.radians(-170), math.radians(45),
                                 math.radians(90), math.radians(360))
    assert sign > 0 and prof.length_m == pytest.approx(math.radians(20))
    assert wrap_pi(math.radians(170) + sign * prof.sample(1e9)[0]) == pytest.approx(
        math.radians(-170))


def test_arc_rejects_nothing_silently():
    with pytest.raises(ValueError):
        Helix((0, 0), 0.0, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        MotionLimits(accel_m_s2=0.0)
    arc = Arc([10, 0, 0], np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 2.0)
    assert arc.length_m == pytest.approx(2.0 * math.pi / 2)


def test_a_stop_where_the_path_doubles_back_turns_r_on_the_spot_before_going_on():
    # 10 m north and back: the corner is too sharp to blend, the profile stops there, and
    # the path's heading changes by 180°. r turns at the yaw rate, the reference at rest.
    rate = math.radians(45.0)
    path, _, stops = polyline_path([[0, 0, -5], [10, 0, -5], [0, 0, -5]], [0, 2, 0])
    assert stops == [1]
    zones = path.zones(SpeedCaps(2.0, 1.0, 1.0, 1.5))
    prof = plan_profile(zones, LIM, 0.0, set(stops))
    plain = Trajectory(path, prof, 0.0, 0.0, zones)
    traj = Trajectory(path, prof, 0.0, 0.0, zones, turn_rate_rad_s=rate)
    (turn,) = traj.turns
    assert turn.s_m == pytest.approx(10.0) and abs(turn.psi0) < 1e-9
    # the turn's time is the jerk-limited heading profile's (rate, 2 rate/s, 8 rate/s²)
    expect, _ = heading_profile(0.0, math.pi, rate, 2 * rate, 8 * rate)
    assert traj.t_end_s - plain.t_end_s == pytest.approx(expect.duration_s)
    assert expect.duration_s > math.pi / rate            # at least 4 s at 45°/s
    t = np.arange(0.0, traj.t_end_s + 0.5, 0.01)
    pts = [traj.sample(x) for x in t]
    heading = np.unwrap([p.heading_rad for p in pts])
    rates = np.abs(np.diff(heading)) / 0.01
    # the heading never steps: at most the yaw rate (1 % for the sampling)
    assert rates.max() <= rate * 1.01
    assert abs(heading[-1] - heading[0]) == pytest.approx(math.pi, abs=1e-6)
    # during the turn the reference rests at the corner
    turning = np.flatnonzero((rates > 1e-3))
    for k in turning:
        assert np.allclose(pts[k].p_ned, [10, 0, -5], atol=1e-6)
        assert np.allclose(pts[k].v_ned, 0.0)
    assert pts[-1].done and np.allclose(pts[-1].p_ned, [0, 0, -5], atol=1e-6)
    # without a turn rate the heading steps by 180° at the corner (the old reference)
    old = np.unwrap([plain.sample(x).heading_rad for x in t])
    assert np.abs(np.diff(old)).max() == pytest.approx(math.pi, abs=1e-6)


def test_a_fixed_heading_has_no_turns_at_its_stops():
    path, _, stops = polyline_path([[0, 0, -5], [10, 0, -5], [0, 0, -5]], [0, 2, 0])
    zones = path.zones(SpeedCaps(2.0, 1.0, 1.0, 1.5))
    prof = plan_profile(zones, LIM, 0.0, set(stops))
    traj = Trajectory(path, prof, 0.0, 0.0, zones, turn_rate_rad_s=math.radians(45.0))
    traj.fixed_heading = 0.3
    assert traj.t_end_s == pytest.approx(prof.duration_s)
    assert {traj.sample(x).heading_rad for x in np.linspace(0, traj.t_end_s, 50)} == {0.3}
