"""The paper's experiments (Zawiski & Błachuta 2014, §4), flown through MAVLink only.

Each scenario starts the full SITL (two processes, lockstep, fixed seed), flies
it as a user would — MANUAL_CONTROL for operator mode, missions for automatic
mode, the plant's SIM_* parameters for gusts — and checks the paper's claims
against the plant's truth log.  The paper's numbers come from its figures and
text; where the independent reference implementation quoted in docs/model.md gives a sharper number (same
assumed blade data as ours), it is quoted beside it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import all as mavlink

from ..mission_transfer import WireItem
from .report import Result, e123_relative, panels, path3d
from .session import InProcessSession, ScenarioError, Session, VehicleSession

HOVER_10M = {"position_ned_m": [0.0, 0.0, -10.0], "airborne": True}
EXTENSION = "extension, not the paper's: position integral (QS_POS_INT = 1)"


def _session(run_dir, *, pos_int: bool = False, in_process: bool = False,
             **kw) -> VehicleSession:
    """A scenario's vehicle, flying the paper's design unless ``pos_int`` asks for the
    position integral of the hold mode (``QS_POS_INT``, on by default for users): two
    processes (``quadsitl up --lockstep``), or the in-process loop."""
    cls = InProcessSession if in_process else Session
    return cls(run_dir, params={"QS_POS_INT": int(pos_int), "QS_MIX_PRIO": 0}, **kw)


MANUAL_PERIOD_S = 0.02          # MANUAL_CONTROL every 20 ms of the session's clock


class _Sticks:
    """A MANUAL_CONTROL stream (every 20 ms of the session's clock: wall time over two
    processes, simulated time in process) with the current stick values."""

    def __init__(self, s: VehicleSession):
        self.s = s
        self.x = 0.0
        self._last = 0.0

    def __call__(self) -> None:
        now = self.s.clock()
        if now - self._last >= MANUAL_PERIOD_S:
            self.s.manual(x=self.x, z=500)
            self._last = now

    def move(self, x: float) -> None:
        self.x = x
        for _ in range(3):
            self.s.manual(x=x, z=500)


def _home(s: VehicleSession) -> tuple[float, float, float]:
    deadline = s.clock() + 30
    s.link.send(s.link.mav.command_long_encode(s.target.system, s.target.component,
                                               mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                                               0, 0, 0, 0, 0, 0), s.target.system)
    while s.clock() < deadline:
        s.pump(0.05)
        hp = s.latest.get("HOME_POSITION")
        if hp is not None:
            return hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3
    raise ScenarioError("no HOME_POSITION from the vehicle")


def _ned_to_item(home, n: float, e: float, up: float, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                 p1=0.0, p2=0.0, p3=0.0, p4=math.nan) -> WireItem:
    return WireItem.at_offset(home, n, e, up, command, p1, p2, p3, p4)


def _speed_item(speed_m_s: float) -> WireItem:
    return WireItem(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, speed_m_s,
                    -1.0, 0.0)


def _fly_mission(s: VehicleSession, items, settle_s: float = 5.0, timeout_s: float = 200.0,
                 release: bool = False) -> float:
    """Upload, start in Mission mode, wait until the last item is reached; returns its time.

    ``release``: the simulation is held (:meth:`Session.hold`); let it go once the
    mission has started, so the start is on an exact frame.
    """
    s.upload_mission(items)
    s.set_mode("mission")
    if release:
        s.release()
    t_start = s.t_s
    last = len(items) - 1
    reached_at = None
    deadline = t_start + timeout_s
    while reached_at is None:
        for m in s.pump(0.05):
            if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == last:
                reached_at = s.t_s
        if s.t_s > deadline:
            raise ScenarioError(f"mission not finished after {timeout_s:.0f} s of flight")
    s.wait_until(reached_at + settle_s)
    return reached_at


def _speed(log) -> np.ndarray:
    return np.hypot(log["v_n_m_s"], log["v_e_m_s"])


# --- §4.1 ------------------------------------------------------------------------------------
def hover_misalignment(out: Path, estimator: str = "truth", variant: str | None = None,
                       in_process: bool = False) -> Result:
    r = Result("hover-misalignment", "§4.1, Figs. 6-7")
    init = dict(HOVER_10M, attitude_e123_deg=[20.0, 20.0, 20.0])
    with _session(out / "run", estimator=estimator, variant=variant, initial_state=init,
                  in_process=in_process) as s:
        s.wait_until(8.0)
    log = s.truth()
    t = log["t_s"]
    ang = e123_relative(log)
    err = np.max(np.abs(ang), axis=1)
    settle = float(t[np.flatnonzero(err > 1.0)[-1] + 1]) if np.any(err > 1.0) else 0.0
    dist = np.sqrt(log["p_n_m"] ** 2 + log["p_e_m"] ** 2 + (log["p_d_m"] + 10.0) ** 2)
    k6 = np.searchsorted(t, 6.0)
    r.metrics.update(attitude_within_1deg_s=settle, distance_at_6s_m=float(dist[k6]),
                     max_excursion_n_m=float(np.max(np.abs(log["p_n_m"]))),
                     max_excursion_e_m=float(np.max(np.abs(log["p_e_m"]))),
                     max_horizontal_m=float(np.max(np.hypot(log["p_n_m"], log["p_e_m"]))))
    r.claim("attitude stabilized (within 1°)", "≈1.5 s (Fig. 6; docs/model.md: 1.5 s)",
            f"{settle:.2f} s", settle <= 2.0)
    r.claim("position stabilized, spot held at 6 s", "returns to the spot (Fig. 7; docs/model.md: "
            "2 mm)", f"{dist[k6] * 1000:.1f} mm from the spot", dist[k6] < 0.05)
    r.claim("largest excursion during recovery", "docs/model.md: 0.32 m (y), 0.37 m horizontal",
            f"{r.metrics['max_excursion_e_m']:.3f} m (y), "
            f"{r.metrics['max_horizontal_m']:.3f} m horizontal",
            0.2 < r.metrics["max_excursion_e_m"] < 0.45)
    r.figures.append(panels(out / "fig6_attitude.png",
                            "Fig. 6 — attitude of b relative to r (E123)", t,
                            [("roll_r (deg)", [("roll", ang[:, 0])]),
                             ("pitch_r (deg)", [("pitch", ang[:, 1])]),
                             ("yaw_r (deg)", [("yaw", ang[:, 2])])]))
    r.figures.append(panels(out / "fig7_position.png", "Fig. 7 — position (NED)", t,
                            [("X north (m)", [("x", log["p_n_m"])]),
                             ("Y east (m)", [("y", log["p_e_m"])]),
                             ("Z down (m)", [("z", log["p_d_m"])])]))
    return r


# --- §4.2 ------------------------------------------------------------------------------------
def _operator_run(run_dir: Path, estimator: str, variant: str | None,
                  z_integral: bool = True, in_process: bool = False) -> dict:
    """Cyclic stick forward (r pitched −5°) for 6 s, then released; Position mode brakes."""
    with _session(run_dir, estimator=estimator, variant=variant, initial_state=HOVER_10M,
                  design_variant=variant, in_process=in_process) as s:
        s.set_param("MPC_MAN_TILT_MAX", 5.0)        # full stick = the paper's 5° of r
        s.set_param("COM_RC_LOSS_T", 5.0)
        if not z_integral:
            s.set_param("QS_OP_ZINT", 0.0)
        sticks = _Sticks(s)
        t_held = s.hold()                           # every input below acts on an exact frame
        sticks.move(0.0)
        s.set_mode("position")
        t0 = math.ceil(t_held) + 1.0
        s.run_to(t0, keep_alive=sticks)
        sticks.move(1000.0)                         # cyclic forward at exactly t0 ...
        s.run_to(t0 + 6.0, keep_alive=sticks)
        sticks.move(0.0)                            # ... released ("stop") 6 s later
        s.run_to(t0 + 14.0, keep_alive=sticks)
        s.release()
    return {"truth": s.truth(), "control": s.control(), "t0": t0}


def operator_forward(out: Path, estimator: str = "truth", variant: str | None = None,
                     in_process: bool = False) -> Result:
    r = Result("operator-forward", "§4.2, Figs. 8-9")
    run = _operator_run(out / "run", estimator, variant, in_process=in_process)
    log, t0 = run["truth"], run["t0"]
    t = log["t_s"] - t0
    x0, z0 = np.interp(0.0, t, log["p_n_m"]), np.interp(0.0, t, log["p_d_m"])
    x = log["p_n_m"] - x0
    y = log["p_e_m"] - np.interp(0.0, t, log["p_e_m"])
    rise = -(log["p_d_m"] - z0)
    k6 = np.searchsorted(t, 6.0)
    after = t >= 0
    speed = _speed(log)
    end = t >= 12.0
    omega = np.mean([log[f"omega{j}_rad_s"] for j in range(1, 5)], axis=0)
    r.metrics.update(distance_at_6s_m=float(x[k6]), speed_at_6s_m_s=float(speed[k6]),
                     final_distance_m=float(x[-1]), max_abs_y_m=float(np.max(np.abs(y[after]))),
                     max_rise_m=float(np.max(rise[after])), final_rise_m=float(rise[-1]),
                     final_speed_m_s=float(np.max(speed[end])),
                     mean_omega_hover=float(np.interp(0.0, t, omega)),
                     mean_omega_at_6s=float(omega[k6]))
    m = r.metrics
    r.claim("sideways drift Y under cyclic-only flight", "< 5e-3 m after ≈7 m",
            f"{m['max_abs_y_m'] * 1000:.2f} mm after {m['final_distance_m']:.1f} m",
            m["max_abs_y_m"] < 5e-3)
    r.claim("distance travelled in the 6 s", "≈7 m (Fig. 8; docs/model.md: 9.4 m)",
            f"{m['distance_at_6s_m']:.2f} m at {m['speed_at_6s_m_s']:.2f} m/s",
            5.0 < m["distance_at_6s_m"] < 12.0,
            "blade data assumed (docs/model.md §6)")
    r.claim("excess-power climb at the transition", "Z rises (Fig. 9; docs/model.md: 4 cm with the "
            "z integral)", f"rises {m['max_rise_m'] * 100:.1f} cm", m["max_rise_m"] > 0.01)
    m["rise_at_6s_m"] = float(rise[k6])
    r.claim("stop: brakes to a hover after release", "stops",
            f"{m['final_speed_m_s']:.3f} m/s 6 s after release",
            m["final_speed_m_s"] < 0.05)
    # Without the z integral (the paper's first design): the height error stays.
    try:
        noint = _operator_run(out / "run_no_z_integral", estimator, variant, z_integral=False,
                              in_process=in_process)
    except ScenarioError as exc:
        r.claim("without the z integral Z rises ≈0.1 m", "≈0.1 m", "not run", False, str(exc))
    else:
        L2, t02 = noint["truth"], noint["t0"]
        t2 = L2["t_s"] - t02
        rise2 = -(L2["p_d_m"] - np.interp(0.0, t2, L2["p_d_m"]))
        k62 = np.searchsorted(t2, 6.0)
        m["no_z_integral_max_rise_m"] = float(np.max(rise2[(t2 >= 0) & (t2 <= 6.0)]))
        m["no_z_integral_rise_at_6s_m"] = float(rise2[k62])
        r.claim("without the z integral Z rises in forward flight", "≈0.1 m (Fig. 9)",
                f"{m['no_z_integral_max_rise_m'] * 100:.1f} cm",
                0.05 < m["no_z_integral_max_rise_m"] < 0.2)
        r.claim("the z integral removes the steady height error of forward flight",
                "error goes (Fig. 9)", f"with it {m['rise_at_6s_m'] * 100:.1f} cm at 6 s and "
                f"falling (peak {m['max_rise_m'] * 100:.1f} cm); without it "
                f"{m['no_z_integral_rise_at_6s_m'] * 100:.1f} cm, held",
                m["rise_at_6s_m"] < 0.9 * m["max_rise_m"]
                and m["rise_at_6s_m"] < 0.75 * m["no_z_integral_rise_at_6s_m"],
                "the slowest integrator pole is 1.01 rad/s: in 6 s the error is decaying, "
                "not yet gone")
    r.figures.append(panels(out / "fig8_position.png", "Fig. 8 — operator mode: position", t,
                            [("X (m)", [("x", x)]), ("Y (m)", [("y", y)]),
                             ("height change (m)", [("with z integral", rise)]
                              + ([("without", rise2, "--", t2)] if "no_z_integral_max_rise_m"
                                 in m else []))]))
    r.figures.append(panels(out / "fig9_velocity.png", "Fig. 9 — operator mode: velocity", t,
                            [("v_x (m/s)", [("v_x", log["v_n_m_s"])]),
                             ("v_y (m/s)", [("v_y", log["v_e_m_s"])]),
                             ("v_z (m/s)", [("v_z", log["v_d_m_s"])])]))
    return r


# --- §4.3 ------------------------------------------------------------------------------------
def _profile_items(home) -> list:
    return [_speed_item(1.0), _ned_to_item(home, 10.0, 0.0, 10.0, p2=0.5),
            _speed_item(2.0), _ned_to_item(home, 30.0, 0.0, 20.0, p2=0.5)]


def _profile_run(run_dir: Path, estimator: str, variant, gust: dict | None = None,
                 pos_int: bool = False, in_process: bool = False) -> dict:
    with _session(run_dir, estimator=estimator, variant=variant, initial_state=HOVER_10M,
                  pos_int=pos_int, in_process=in_process) as s:
        s.wait_until(1.0)
        home = _home(s)
        held = False
        if gust:                        # the gust and the mission start on the same frame
            t_held = s.hold()
            for name, value in gust.items():
                s.set_sim(name, value)
            s.set_sim("SIM_GUST_START", t_held)
            held = True
        reached = _fly_mission(s, _profile_items(home), release=held)
    return {"truth": s.truth(), "control": s.control(), "reached": reached}


def _profile_claims(r: Result, log, ctl, tag: str = "") -> None:
    t = log["t_s"]
    x, up = log["p_n_m"], -(log["p_d_m"] + 10.0)
    sp = _speed(log)
    # segment windows by position along the path (after the transitions)
    seg1 = (x > 3.0) & (x < 8.0)
    seg2 = (x > 16.0) & (x < 25.0)
    v1 = float(np.mean(sp[seg1])) if np.any(seg1) else math.nan
    v2 = float(np.mean(sp[seg2])) if np.any(seg2) else math.nan
    vz2 = float(-np.mean(log["v_d_m_s"][seg2])) if np.any(seg2) else math.nan
    # the reference the automatic mode flies (control log), in the same windows
    cx = ctl["p_ref_n_m"]
    cs = np.hypot(ctl["v_ref_n_m_s"], ctl["v_ref_e_m_s"])
    ref2 = float(np.mean(cs[(cx > 16.0) & (cx < 25.0)])) if np.any((cx > 16) & (cx < 25)) \
        else math.nan
    overshoot = float(np.max(x) - 30.0)
    final_err = float(math.hypot(x[-1] - 30.0, log["p_e_m"][-1]))
    m = {f"speed_segment1{tag}_m_s": v1, f"speed_segment2{tag}_m_s": v2,
         f"climb_segment2{tag}_m_s": vz2, f"ref_speed_segment2{tag}_m_s": ref2,
         f"overshoot{tag}_m": overshoot, f"final_error{tag}_m": final_err,
         f"final_height{tag}_m": float(up[-1])}
    final_speed = float(np.max(np.hypot(sp, log["v_d_m_s"])[t > t[-1] - 2.0]))
    m[f"final_speed{tag}_m_s"] = final_speed
    r.metrics.update(m)
    if not tag:
        r.claim("1 m/s segment", "1 m/s", f"{v1:.3f} m/s", abs(v1 - 1.0) < 0.05)
    r.claim(f"2 m/s segment with 1 m/s climb{tag}", "2 m/s, climb 1 m/s",
            f"{v2:.3f} m/s horizontal (reference {ref2:.3f}), climb {vz2:.3f} m/s",
            abs(v2 - 2.0) < 0.1 and abs(v2 - ref2) < 0.05 * ref2 and abs(vz2 - 1.0) < 0.1)
    if not tag:
        r.claim("stop at 30 m without significant overshoot", "no significant overshoot",
                f"overshoot {overshoot:.3f} m, final error {final_err:.3f} m",
                overshoot < 0.5 and final_err < 0.5)
    else:
        r.claim(f"the stop is followed{tag}", "velocity profile followed to the stop "
                "(Fig. 16)", f"{final_speed:.3f} m/s at the end, {overshoot:+.2f} m past 30 m",
                final_speed < 0.05 and overshoot < 0.5,
                f"the 1 m/s leg flew {v1:.3f} m/s while the gust rose; the held gust leaves "
                f"the stop {final_err:.2f} m short (no position integral in automatic mode)")


def automatic_profile(out: Path, estimator: str = "truth", variant: str | None = None,
                      in_process: bool = False) -> Result:
    r = Result("automatic-profile", "§4.3, Figs. 10-11")
    run = _profile_run(out / "run", estimator, variant, in_process=in_process)
    log, ctl = run["truth"], run["control"]
    _profile_claims(r, log, ctl)
    t = log["t_s"]
    r.figures.append(panels(out / "fig10_velocity.png", "Fig. 10 — automatic mode: velocity",
                            t, [("v_x (m/s)", [("v_x", log["v_n_m_s"]),
                                               ("reference", ctl["v_ref_n_m_s"], "--",
                                                ctl["t_s"])]),
                                ("v_y (m/s)", [("v_y", log["v_e_m_s"])]),
                                ("climb (m/s)", [("-v_z", -log["v_d_m_s"]),
                                                 ("reference", -ctl["v_ref_d_m_s"], "--",
                                                  ctl["t_s"])])]))
    r.figures.append(panels(out / "fig11_position.png", "Fig. 11 — automatic mode: position",
                            t, [("X (m)", [("x", log["p_n_m"]),
                                           ("reference", ctl["p_ref_n_m"], "--", ctl["t_s"])]),
                                ("Y (m)", [("y", log["p_e_m"])]),
                                ("height (m)", [("h", -log["p_d_m"]),
                                                ("reference", -ctl["p_ref_d_m"], "--",
                                                 ctl["t_s"])])]))
    (out / "run").joinpath("profile.done").touch()
    return r


# --- Fig. 12 ---------------------------------------------------------------------------------
def spiral(out: Path, estimator: str = "truth", variant: str | None = None,
           in_process: bool = False) -> Result:
    """Six straight legs per turn, r yawed 60° at each corner, one working point (1 m/s)."""
    r = Result("spiral", "Fig. 12")
    radius, turns, climb_per_leg, speed = 4.0, 2, 0.5, 1.0
    with _session(out / "run", estimator=estimator, variant=variant,
                  initial_state=HOVER_10M, in_process=in_process) as s:
        s.wait_until(1.0)
        home = _home(s)
        items = [_speed_item(speed)]
        legs = 6 * turns
        for k in range(1, legs + 1):
            a = math.radians(60.0 * k)
            items.append(_ned_to_item(home, radius * (math.cos(a) - 1.0), radius * math.sin(a),
                                      10.0 + climb_per_leg * k, p2=0.3))
        _fly_mission(s, items, settle_s=3.0)
    log, ctl = s.truth(), s.control()
    flying = ctl["mode"] == 2                         # automatic mode rows
    speeds = ctl["wp_speed_m_s"][flying]
    cruise = speeds >= 0.95 * speed                   # mid-leg, off the corner ramps
    headings = np.degrees(ctl["ref_heading_rad"][flying][cruise])
    # the reference heading in cruise takes six values 60° apart
    distinct = np.unique(np.round(((headings + 360.0) % 360.0) / 60.0) % 6)
    off_grid = np.abs(((headings + 360.0) % 60.0 + 30.0) % 60.0 - 30.0)
    up = -log["p_d_m"]
    cx, cy = -radius, 0.0
    rad = np.hypot(log["p_n_m"] - cx, log["p_e_m"] - cy)
    in_spiral = up > 10.2
    inner = radius * math.cos(math.radians(30))          # a hexagon's apothem
    rise = float(up[-1] - 10.0)
    r.metrics.update(distinct_headings=int(len(distinct)),
                     cruise_working_point_m_s=[float(np.min(speeds[cruise])),
                                               float(np.max(speeds[cruise]))],
                     cruise_fraction=float(np.mean(cruise)),
                     heading_off_60deg_grid_deg=float(np.max(off_grid)),
                     radius_min_m=float(np.min(rad[in_spiral])), radius_max_m=float(np.max(rad[in_spiral])),
                     rise_m=rise)
    bins = np.round(((headings + 360.0) % 360.0) / 60.0) % 6
    per_heading = [float(np.median(speeds[cruise][bins == b])) for b in distinct]
    r.metrics["cruise_working_point_per_heading_m_s"] = per_heading
    r.claim("one working point serves every leg", "one working point",
            f"V = {min(per_heading):.3f}–{max(per_heading):.3f} m/s (median per heading) on "
            f"all {len(per_heading)} headings; ramps only at the corners",
            len(per_heading) == 6 and max(abs(v - speed) for v in per_heading) < 0.01)
    r.claim("reference frame yawed in 60° steps", "60° at intervals",
            f"{len(distinct)} headings, within {r.metrics['heading_off_60deg_grid_deg']:.2f}° "
            f"of the 60° grid", len(distinct) == 6
            and r.metrics["heading_off_60deg_grid_deg"] < 1.0)
    r.claim("an alpha-helix approximated", "helix", f"distance from the axis "
            f"{r.metrics['radius_min_m']:.2f}–{r.metrics['radius_max_m']:.2f} m (hexagon "
            f"{inner:.2f}–{radius:.2f} m), rises {rise:.2f} m in {turns} turns",
            r.metrics["radius_min_m"] > inner - 0.5 and r.metrics["radius_max_m"] < radius + 0.5
            and abs(rise - climb_per_leg * legs) < 0.5)
    r.figures.append(path3d(out / "fig12_spiral.png", "Fig. 12 — spiral (hexagonal helix)",
                            [("path", log["p_n_m"], log["p_e_m"], up, "-"),
                             ("reference", ctl["p_ref_n_m"], ctl["p_ref_e_m"],
                              -ctl["p_ref_d_m"], "--")]))
    return r


# --- §4.4 ------------------------------------------------------------------------------------
def actuators(out: Path, estimator: str = "truth", variant: str | None = None,
              in_process: bool = False) -> Result:
    """Fig. 13 on the §4.3 flight: voltages, speeds, currents, power steady after transients."""
    r = Result("actuators", "§4.4, Fig. 13")
    run = _profile_run(out / "run", estimator, variant, in_process=in_process)
    log, ctl = run["truth"], run["control"]
    t = log["t_s"]
    x = log["p_n_m"]
    windows = {"1 m/s cruise": (x > 4.0) & (x < 8.0), "2 m/s climb": (x > 18.0) & (x < 25.0),
               "final hover": t > run["reached"] + 3.0}
    worst = 0.0
    for name, w in windows.items():
        for j in range(1, 5):
            for sig in (f"u{j}_V", f"omega{j}_rad_s", f"i{j}_A"):
                y = log[sig][w]
                spread = float(np.ptp(y) / np.mean(y)) if len(y) else math.nan
                worst = max(worst, spread)
                r.metrics[f"{name}: {sig} spread"] = spread
    sat_after = float(np.max(ctl["saturated"][ctl["t_s"] > 1.0]))
    r.metrics.update(worst_spread=worst, saturated_after_1s=sat_after)
    r.claim("after transients voltages, speeds, currents constant", "constant (Fig. 13)",
            f"largest spread in steady windows {worst * 100:.2f} %", worst < 0.03)
    r.claim("no bang-bang control", "no bang-bang",
            "no saturation after 1 s" if sat_after == 0 else "saturates", sat_after == 0)
    power = [log[f"u{j}_V"] * log[f"i{j}_A"] for j in range(1, 5)]
    r.figures.append(panels(out / "fig13_actuators.png", "Fig. 13 — actuators", t,
                            [("voltage (V)", [(f"motor {j}", log[f"u{j}_V"]) for j in range(1, 5)]),
                             ("rotor speed (rad/s)", [(f"rotor {j}", log[f"omega{j}_rad_s"])
                                                      for j in range(1, 5)]),
                             ("current (A)", [(f"motor {j}", log[f"i{j}_A"]) for j in range(1, 5)]),
                             ("power (W)", [(f"motor {j}", power[j - 1]) for j in range(1, 5)])]))
    return r


def model_comparison(out: Path, estimator: str = "truth", variant: str | None = None,
                     in_process: bool = False) -> Result:
    """Fig. 14: the operator manoeuvre on the three models, each designed with the same Q, R."""
    r = Result("model-comparison", "§4.4, Fig. 14")
    runs = {v: _operator_run(out / f"run_{v}", estimator, v, in_process=in_process)
            for v in ("extended", "no_gyro", "simple_thrust")}
    curves = {}
    for v, run in runs.items():
        log, t0 = run["truth"], run["t0"]
        t = log["t_s"] - t0
        om = np.mean([log[f"omega{j}_rad_s"] for j in range(1, 5)], axis=0)
        k6 = np.searchsorted(t, 6.0)
        r.metrics[f"{v}: distance_at_6s_m"] = float(log["p_n_m"][k6] - np.interp(0, t,
                                                                                 log["p_n_m"]))
        r.metrics[f"{v}: omega_hover"] = float(np.interp(0.0, t, om))
        r.metrics[f"{v}: omega_at_6s"] = float(om[k6])
        curves[v] = (t, om)
    m = r.metrics
    d_e, d_n = m["extended: distance_at_6s_m"], m["no_gyro: distance_at_6s_m"]
    r.claim("no-gyro ≈ extended", "same response (Fig. 14)",
            f"distance {d_n:.3f} m vs {d_e:.3f} m", abs(d_n - d_e) < 0.01 * abs(d_e))
    de = m["extended: omega_at_6s"] - m["extended: omega_hover"]
    ds = m["simple_thrust: omega_at_6s"] - m["simple_thrust: omega_hover"]
    r.claim("rotor speeds in the hover-to-forward transition", "fall (extended), rise (T ∝ Ω²)",
            f"extended {de:+.1f} rad/s, simple_thrust {ds:+.1f} rad/s (docs/model.md: −11, +1.2)",
            de < 0 < ds)
    r.figures.append(panels(out / "fig14_rotor_speeds.png",
                            "Fig. 14 — mean rotor speed, three models", curves["extended"][0],
                            [("mean Ω (rad/s)", [(v, om, "-", t) for v, (t, om)
                                                 in curves.items()])]))
    return r


# --- §4.5 ------------------------------------------------------------------------------------
def _gust_from_components(north: float, east: float, rise_s: float) -> dict:
    """SIM_GUST_* for a gust blowing toward (north, east) m/s."""
    amp = math.hypot(north, east)
    toward = math.degrees(math.atan2(east, north))
    return {"SIM_GUST_SPD": amp, "SIM_GUST_DIR": (toward + 180.0) % 360.0, "SIM_GUST_RISE": rise_s,
            "SIM_GUST_HOLD": 1e4, "SIM_GUST_REL": 0.0}


def _gust_hover_run(run_dir: Path, estimator: str, variant, pos_int: bool,
                    in_process: bool = False):
    """The held Fig. 15 gust in hover: the truth log from 2 s before the gust to 15 s after."""
    with _session(run_dir, estimator=estimator, variant=variant, initial_state=HOVER_10M,
                  pos_int=pos_int, in_process=in_process) as s:
        # held while the gust is set up, so it starts on an exact frame however fast the
        # lockstep pair runs: on the second after the hold, which the figure calls 2 s.
        # Not before the simulation runs: a plant's first start after an install compiles
        # its kernels in its first frame (tens of seconds), and the hold's parameter
        # reads, which wait seconds, timed out meanwhile.
        s.wait_until(0.1)
        t_gust = math.ceil(s.hold()) + 1.0
        for name, value in _gust_from_components(3.5, 3.0, 5.0).items():
            s.set_sim(name, value)
        s.set_sim("SIM_GUST_START", t_gust)
        s.run_to(t_gust + 15.0)
        s.release()
    full = s.truth()
    keep = (full["t_s"] >= t_gust - 2.0) & (full["t_s"] <= t_gust + 15.0 + 1e-9)
    return full[keep], t_gust


def gust_hover(out: Path, estimator: str = "truth", variant: str | None = None,
               in_process: bool = False) -> Result:
    r = Result("gust-hover", "§4.5, Fig. 15")
    log, t_gust = _gust_hover_run(out / "run", estimator, variant, pos_int=False,
                                  in_process=in_process)
    ext, _ = _gust_hover_run(out / "run-posint", estimator, variant, pos_int=True,
                             in_process=in_process)
    t = log["t_s"] - (t_gust - 2.0)
    horiz = np.hypot(log["p_n_m"], log["p_e_m"])
    dz = log["p_d_m"] + 10.0
    wind = np.hypot(log["wind_n_m_s"], log["wind_e_m_s"])
    ext_h = np.hypot(ext["p_n_m"], ext["p_e_m"])
    ext_dz = ext["p_d_m"] + 10.0
    r.metrics.update(max_horizontal_m=float(np.max(horiz)), final_horizontal_m=float(horiz[-1]),
                     max_abs_dz_m=float(np.max(np.abs(dz))), gust_peak_m_s=float(np.max(wind)),
                     gust_north_m_s=float(log["wind_n_m_s"][-1]),
                     gust_east_m_s=float(log["wind_e_m_s"][-1]), gust_start_s=t_gust,
                     posint_max_horizontal_m=float(np.max(ext_h)),
                     posint_final_horizontal_m=float(ext_h[-1]),
                     posint_final_abs_dz_m=float(abs(ext_dz[-1])),
                     posint_max_abs_dz_m=float(np.max(np.abs(ext_dz))))
    m = r.metrics
    r.claim("gust 3.5 m/s in X and 3 m/s in Y, 5 s rise", "as applied",
            f"{m['gust_north_m_s']:.2f} / {m['gust_east_m_s']:.2f} m/s", abs(
                m["gust_north_m_s"] - 3.5) < 0.05 and abs(m["gust_east_m_s"] - 3.0) < 0.05)
    r.claim("spot held", "held (Fig. 15)", f"largest distance {m['max_horizontal_m']:.3f} m, "
            f"{m['final_horizontal_m']:.3f} m at the end", m["max_horizontal_m"] < 0.5,
            "hover mode has no integral: a steady offset remains under a held gust")
    r.claim("Z moves although the gust is horizontal", "Z moves (Fig. 15)",
            f"Z moves by up to {m['max_abs_dz_m'] * 100:.1f} cm", m["max_abs_dz_m"] > 0.005)
    # the gust has settled 5 s after its start; the run ends 10 s after that
    r.claim(f"spot held 10 s after the gust settled ({EXTENSION})", "not in the paper",
            f"{m['posint_final_horizontal_m'] * 100:.1f} cm horizontally, "
            f"{m['posint_final_abs_dz_m'] * 100:.1f} cm in height (goal: within 5 cm)",
            m["posint_final_horizontal_m"] < 0.05 and m["posint_final_abs_dz_m"] < 0.05)
    r.claim(f"peak excursion below the paper design's ({EXTENSION})", "not in the paper",
            f"{m['posint_max_horizontal_m']:.3f} m against {m['max_horizontal_m']:.3f} m",
            m["posint_max_horizontal_m"] < m["max_horizontal_m"])
    te = ext["t_s"] - (t_gust - 2.0)
    r.figures.append(panels(out / "fig15_gust_hover.png", "Fig. 15 — hover in a gust", t,
                            [("X (m)", [("x (paper)", log["p_n_m"]),
                                        ("x (∫p, not the paper's)", ext["p_n_m"], "--", te)]),
                             ("Y (m)", [("y (paper)", log["p_e_m"]),
                                        ("y (∫p)", ext["p_e_m"], "--", te)]),
                             ("Z (m)", [("z (paper)", log["p_d_m"]),
                                        ("z (∫p)", ext["p_d_m"], "--", te)]),
                             ("wind (m/s)", [("north", log["wind_n_m_s"]),
                                             ("east", log["wind_e_m_s"])])]))
    return r


def gust_trajectory(out: Path, estimator: str = "truth", variant: str | None = None,
                    in_process: bool = False) -> Result:
    r = Result("gust-trajectory", "§4.5, Fig. 16")
    gust = _gust_from_components(-4.0, 0.0, 5.0)      # against the northward motion, 2 × 2 m/s
    run = _profile_run(out / "run", estimator, variant, gust=gust, in_process=in_process)
    ext = _profile_run(out / "run-posint", estimator, variant, gust=gust, pos_int=True,
                       in_process=in_process)
    log, ctl = run["truth"], run["control"]
    _profile_claims(r, log, ctl, tag=" against the gust")
    r.metrics["gust_north_m_s"] = float(np.min(log["wind_n_m_s"]))
    e = ext["truth"]
    ext_err = float(math.hypot(e["p_n_m"][-1] - 30.0, e["p_e_m"][-1]))
    r.metrics["posint_final_error_m"] = ext_err
    # the mission ends in Hold at 30 m; the run ends when the mission's last item is done
    r.claim(f"the stop at 30 m is reached against the held gust ({EXTENSION})",
            "not in the paper", f"{ext_err * 100:.1f} cm from the stop at the end "
            f"(paper design: {r.metrics['final_error against the gust_m']:.2f} m)",
            ext_err < 0.1)
    r.figures.append(panels(out / "fig16_gust_trajectory.png",
                            "Fig. 16 — automatic profile against a gust", log["t_s"],
                            [("v_x (m/s)", [("v_x (paper)", log["v_n_m_s"]),
                                            ("v_x (∫p, not the paper's)", e["v_n_m_s"], "--",
                                             e["t_s"]),
                                            ("reference", ctl["v_ref_n_m_s"], ":", ctl["t_s"])]),
                             ("X (m)", [("x (paper)", log["p_n_m"]),
                                        ("x (∫p)", e["p_n_m"], "--", e["t_s"])]),
                             ("wind north (m/s)", [("wind", log["wind_n_m_s"])])]))
    return r


SCENARIOS = {
    "hover-misalignment": hover_misalignment,
    "operator-forward": operator_forward,
    "automatic-profile": automatic_profile,
    "spiral": spiral,
    "actuators": actuators,
    "model-comparison": model_comparison,
    "gust-hover": gust_hover,
    "gust-trajectory": gust_trajectory,
}
