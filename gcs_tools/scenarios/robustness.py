"""Two scenarios that are not the paper's.

The paper flies its design in still air or one held 1−cos gust, on the plant it
was designed on.  These two ask what a user asks next:

``turbulence``
    Take off to 10 m, hover 60 s, then a 20 m out-and-back leg north at 2 m/s and Land,
    in a 5 m/s steady wind from the west with Dryden turbulence of *moderate*
    intensity (MIL-F-8785C / MIL-HDBK-1797 low altitude: W20 = 30 kn =
    15.4 m/s, the wind 20 ft above ground, which is what ``sitl.wind`` takes;
    docs/model.md §9).  Flown with the truth estimator and with the EKF, the
    position integral on (``QS_POS_INT`` = 1, the users' default).
``mismatch``
    The controller designed on the nominal vehicle file, flown against plants
    with mass +20 %, inertia +20 %, inertia −20 % and motor K_V −10 % (and the
    nominal plant): the same hover and leg in the 5 m/s steady wind, truth
    estimator.  Beside the flights, a linear margin: the smallest damping ratio
    of the *true* plant's hover linearization closed by the *nominal* gains
    (:func:`closed_loop_damping`).

Both run on the in-process loop (:class:`gcs_tools.inprocess.InProcessLoop`):
one process, deterministic, several times faster than the two-process
session, and flown only through MAVLink on its ground link (mission upload,
DO_SET_MODE, PARAM_SET), as a user would.  The wind is set on the plant object
before the first frame.  Their goals are ours, not the paper's: each claim says
so (``NOT_PAPER``), and a goal that is missed is reported, never tuned away.
They are not part of ``quadsitl scenario all`` (the paper's eight): they take 26 s
and 57 s of CPU.  docs/robustness.md gives what they report and what they measured.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pymavlink.dialects.v20 import all as mavlink

from ..mission_transfer import Status, Upload, WireItem, run_transfer
from ..params import ParamClient
from ..vehicle import Target, run_command, set_mode_command
from .report import Result, panels
from .session import ScenarioError

NOT_PAPER = "not in the paper (our goal)"
ALT_M = 10.0
HOVER_S = 60.0
TAKEOFF_S = 15.0                 # the auto takeoff to 10 m is done (13 s); the hover starts
LEG_M = 20.0                     # out north and back
SPEED_M_S = 2.0
MEAN_WIND_M_S = 5.0
MEAN_WIND_FROM_DEG = 270.0       # from the west: blows east, across the leg
W20_MODERATE_M_S = 30.0 * 0.514444   # MIL-F-8785C "moderate": W20 = 30 kn
SEED = 7
HOVER_RMS_GOAL_M = 0.3
SATURATION_GOAL_S = 0.5
TOUCHDOWN_M = 0.3                # touchdown: this near the height rested at before takeoff
                                 # (the arm: a tilted vehicle meets the ground with a hub)
AFTER_DISARM_S = 3.0             # the plant runs on after a disarm: a fall from 10 m takes 1.4 s
MISMATCH_CASES = {               # name -> (vehicle file key path, factor)
    "nominal": None,
    "mass +20 %": (("body", "mass_kg"), 1.2),
    "inertia +20 %": (("body", "inertia_kg_m2"), 1.2),
    "inertia −20 %": (("body", "inertia_kg_m2"), 0.8),
    "motor K_V −10 %": (("motor", "kv_rad_s_V"), 0.9),
}


# --- analysis that needs no flight -----------------------------------------------------------
def damping_ratio(M: np.ndarray) -> float:
    """Smallest damping ratio ζ = −Re(λ)/|λ| over the eigenvalues λ of ``M`` (1 for a real
    stable pole, negative for an unstable one)."""
    lam = np.linalg.eigvals(np.asarray(M, float))
    if np.any(lam == 0):
        raise ValueError("a zero eigenvalue has no damping ratio (a pure integrator)")
    return float(np.min(-lam.real / np.abs(lam)))


def closed_loop_damping(A: np.ndarray, B: np.ndarray, K: np.ndarray, mode: str) -> float:
    """ζ_min of A_m − B_m K: the plant (A, B) in ``mode``'s augmented form
    (:func:`autopilot.lqr.mode_system`) closed by the gains K of that mode."""
    from autopilot.lqr import mode_system
    Am, Bm = mode_system(A, B, mode)
    if K.shape != (Bm.shape[1], Am.shape[0]):
        raise ValueError(f"K is {K.shape}, mode {mode!r} needs {(Bm.shape[1], Am.shape[0])}")
    return damping_ratio(Am - Bm @ K)


def hover_margins(true_vehicle, nominal_vehicle=None, modes=("hold", "hover")) -> dict:
    """ζ_min of the true vehicle's hover linearization under the nominal design's hover
    gains, per mode (vehicle files or None for the paper's)."""
    from autopilot.schedule import design_schedule
    nominal = design_schedule(nominal_vehicle)
    i, j = _hover_index(nominal)
    true = design_schedule(true_vehicle, cache=False, speeds=(0.0,), climbs=(0.0,))
    return {mode: closed_loop_damping(true.A[0, 0], true.B[0, 0], nominal.K[mode][i, j], mode)
            for mode in modes}


def _hover_index(schedule) -> tuple[int, int]:
    i, j = np.flatnonzero(schedule.speeds == 0.0), np.flatnonzero(schedule.climbs == 0.0)
    if not (len(i) and len(j)):
        raise ValueError("the schedule's grid has no hover point (V = 0, V_z = 0)")
    return int(i[0]), int(j[0])


def sigma_tolerance(sigma: float, L_m: float, V_m_s: float, duration_s: float,
                    transverse: bool, n_sd: float = 3.0) -> float:
    """``n_sd`` standard deviations of a sample RMS of Dryden turbulence over ``duration_s``.

    A stationary process with autocorrelation σ² ρ(τ), sampled for D ≫ T, has a
    sample variance of relative variance (2/D) ∫ρ² dτ.  With T = L/V:
    longitudinal ρ = e^(−|τ|/T), ∫ρ² = T; transverse ρ = e^(−|τ|/T)(1 − |τ|/(2T)),
    ∫ρ² = 5T/8.  The RMS's relative standard deviation is half the variance's."""
    T = L_m / V_m_s
    integral = 5.0 * T / 8.0 if transverse else T
    return n_sd * sigma * 0.5 * math.sqrt(2.0 * integral / duration_s)


def longest_run_s(flags: np.ndarray, t_s: np.ndarray) -> float:
    """The longest run of consecutive true ``flags``, in seconds (frames × frame period)."""
    flags = np.asarray(flags, bool)
    if not flags.any():
        return 0.0
    edges = np.diff(np.concatenate(([0], flags.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    frame = float(np.median(np.diff(t_s)))
    return float(np.max(ends - starts)) * frame


def cross_track(n: np.ndarray, e: np.ndarray, path_ne) -> np.ndarray:
    """Horizontal distance of each (n, e) from the polyline ``path_ne`` [(n, e), ...]."""
    p = np.stack([n, e], axis=1)
    best = np.full(len(p), np.inf)
    for a, b in zip(path_ne[:-1], path_ne[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        ab = b - a
        s = np.clip((p - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + s[:, None] * ab), axis=1))
    return best


def scaled_vehicle(key_path, factor: float, out: Path, base=None) -> Path:
    """A copy of the vehicle file (``base`` or the paper's) with one number (or list of
    numbers) at ``key_path`` multiplied by ``factor``."""
    from sitl.model import DEFAULT_VEHICLE
    data = yaml.safe_load(Path(base or DEFAULT_VEHICLE).read_text())
    node = data
    for k in key_path[:-1]:
        node = node[k]
    value = node[key_path[-1]]
    node[key_path[-1]] = ([float(v) * factor for v in value] if isinstance(value, list)
                          else float(value) * factor)
    data["name"] = f"{data['name']}-{'.'.join(key_path)}x{factor:g}"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


# --- one flight ------------------------------------------------------------------------------
@dataclass
class Flight:
    truth: np.ndarray
    control: np.ndarray
    mission_start_s: float
    reached_s: dict              # mission seq -> simulated time it was reached
    disarmed_s: float            # nan: never disarmed
    cpu_s: float
    path_ne: tuple               # the horizontal waypoints flown, from the hover spot


def fly(run_dir: Path, *, estimator: str = "truth", vehicle=None, schedule=None,
        wind_m_s: float = MEAN_WIND_M_S, w20_m_s: float = 0.0, hover_s: float = HOVER_S,
        leg_m: float = LEG_M, variant: str | None = None, seed: int = SEED,
        timeout_s: float = 120.0) -> Flight:
    """Take off to 10 m, hover until ``TAKEOFF_S + hover_s``, then out ``leg_m`` north and
    back at 2 m/s and Land, in the steady wind (from the west) and turbulence given; the
    controller is ``schedule`` (default: designed on the plant's own vehicle file).

    From the ground, not airborne: with the EKF an airborne start sets home where the
    vehicle is, 10 m up, and Land aims for that height."""
    from sitl.plant import DEFAULT_HOME
    from ..inprocess import InProcessLoop
    cpu0 = time.process_time()
    reached: dict = {}
    disarmed = math.nan
    loop = InProcessLoop.build(seed=seed, estimator=estimator, vehicle=vehicle,
                               schedule=schedule, variant=variant, takeoff_alt_m=ALT_M,
                               run_dir=run_dir)
    with loop:
        loop.plant.wind.set_steady(wind_m_s, MEAN_WIND_FROM_DEG)
        loop.plant.wind.set_turbulence(w20_m_s)
        link = loop.ground()
        hb = link.wait_vehicle(1, 30.0)
        if hb is None:
            raise ScenarioError("no heartbeat from the autopilot on the ground link")
        target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        ok, got = ParamClient(link, target).set("QS_POS_INT", 1.0,
                                                mavlink.MAV_PARAM_TYPE_REAL32)
        if not ok:
            raise ScenarioError(f"QS_POS_INT = 1 not taken by the autopilot (it says {got})")
        loop.run_to(TAKEOFF_S + hover_s)
        items = [WireItem(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0,
                          SPEED_M_S, -1.0, 0.0),
                 WireItem.at_offset(DEFAULT_HOME, leg_m, 0.0, ALT_M),
                 WireItem.at_offset(DEFAULT_HOME, 0.0, 0.0, ALT_M),
                 WireItem.at_offset(DEFAULT_HOME, 0.0, 0.0, 0.0, command=mavlink.MAV_CMD_NAV_LAND)]
        transfer = run_transfer(link, Upload(target.system, target.component,
                                             mavlink.MAV_MISSION_TYPE_MISSION, items))
        if transfer.status is not Status.SUCCESS:
            raise ScenarioError(f"mission upload: {transfer.status.value}")
        command, params = set_mode_command(target, "mission")
        if not run_command(link, target, command, params).accepted:
            raise ScenarioError("Mission mode refused")
        start = loop.time_s
        while loop.time_s < start + timeout_s:
            loop.run_to(loop.time_s + 0.2)
            for m in link.recv():
                if m.get_type() == "MISSION_ITEM_REACHED":
                    reached.setdefault(int(m.seq), loop.time_s)
            if not loop.ap.flight.armed and math.isnan(disarmed):
                disarmed = loop.time_s
            if loop.time_s >= disarmed + AFTER_DISARM_S:
                break
        else:
            raise ScenarioError(f"not disarmed {timeout_s:.0f} s after the mission started")
    return Flight(np.load(run_dir / "truth.npy"), np.load(run_dir / "control.npy"), start,
                  reached, disarmed, time.process_time() - cpu0,
                  ((0.0, 0.0), (leg_m, 0.0), (0.0, 0.0)))


def flight_metrics(f: Flight) -> dict:
    """Errors against the reference (the hover spot, then the mission's path), on truth and
    of the estimate, the turbulence measured in hover, touchdown and saturation."""
    log, ctl = f.truth, f.control
    t = log["t_s"]
    ref = {k: np.interp(t, ctl["t_s"], ctl[f"p_ref_{k}_m"]) for k in "ned"}
    est = {k: np.interp(t, ctl["t_s"], ctl[f"p_{k}_m"]) for k in "ned"}
    true_h = np.hypot(log["p_n_m"] - ref["n"], log["p_e_m"] - ref["e"])
    true_v = log["p_d_m"] - ref["d"]
    est_h = np.hypot(est["n"] - log["p_n_m"], est["e"] - log["p_e_m"])
    est_v = est["d"] - log["p_d_m"]
    back = f.reached_s.get(2, math.nan)            # seq 2: back over the spot, Land next
    windows = {"hover": (t >= TAKEOFF_S) & (t < f.mission_start_s),
               "mission": (t >= f.mission_start_s) & (t <= back)}
    m: dict = {"cpu_s": f.cpu_s, "mission_start_s": f.mission_start_s,
               "back_over_spot_s": back, "disarmed_s": f.disarmed_s}
    for w, sel in windows.items():
        for tag, h, v in (("", true_h, true_v), ("estimate_", est_h, est_v)):
            m[f"{w}_{tag}horizontal_rms_m"] = _rms(h[sel])
            m[f"{w}_{tag}horizontal_max_m"] = _max(h[sel])
            m[f"{w}_{tag}vertical_rms_m"] = _rms(v[sel])
            m[f"{w}_{tag}vertical_max_m"] = _max(np.abs(v[sel]))
    m["mission_cross_track_rms_m"] = _rms(cross_track(log["p_n_m"][windows["mission"]],
                                                      log["p_e_m"][windows["mission"]],
                                                      f.path_ne))
    # in mean-wind axes: u toward the east (the wind blows from the west), v to its right
    # (south), w down
    hover = windows["hover"]
    for axis, series in (("u", log["wind_e_m_s"]), ("v", -log["wind_n_m_s"]),
                         ("w", log["wind_d_m_s"])):
        m[f"hover_wind_{axis}_sigma_m_s"] = float(np.std(series[hover]))
    m["hover_window_s"] = float(np.ptp(t[hover])) if hover.any() else 0.0
    # touchdown: the first row, after the mission started, within TOUCHDOWN_M of the height
    # the vehicle rested at before takeoff; its speed the fastest descent in the 0.2 s
    # before (the ground force is sampled too sparsely: a hard contact lasts a few ms
    # between two 50 Hz rows)
    after = t >= f.mission_start_s
    down = np.flatnonzero(after & (log["p_d_m"] >= log["p_d_m"][0] - TOUCHDOWN_M))
    if len(down):
        k = down[0]
        m.update(touchdown_s=float(t[k]), touchdown_distance_m=float(np.hypot(
            log["p_n_m"][k], log["p_e_m"][k])),
            touchdown_speed_m_s=float(np.max(log["v_d_m_s"][max(k - 10, 0):k + 1])))
    else:
        m.update(touchdown_s=math.nan, touchdown_distance_m=math.nan,
                 touchdown_speed_m_s=math.nan)
    volts = np.stack([log[f"u{j}_cmd_V"] for j in range(1, 5)], axis=1)
    off = np.flatnonzero(after & np.all(volts == 0.0, axis=1))
    m["motors_off_s"] = float(t[off[0]]) if len(off) else math.nan
    m["height_at_motors_off_m"] = (float(log["p_d_m"][0] - log["p_d_m"][off[0]]) if len(off)
                                   else math.nan)
    armed = ctl["armed"] == 1
    m["longest_saturation_s"] = longest_run_s((ctl["saturated"] == 1) & armed, ctl["t_s"])
    m["saturated_fraction"] = float(np.mean(ctl["saturated"][armed] == 1))
    return m


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def _max(x) -> float:
    return float(np.max(x)) if len(x) else math.nan


def _landed_claim(r: Result, label: str, m: dict) -> None:
    r.claim(f"{label}: Land stops the motors on the ground", NOT_PAPER,
            f"motors stopped {m['height_at_motors_off_m']:.2f} m up, touched down at "
            f"{m['touchdown_speed_m_s']:.2f} m/s, {m['touchdown_distance_m']:.2f} m from the "
            f"spot (goal: motors off below 0.3 m up, touchdown slower than 1 m/s)",
            m["height_at_motors_off_m"] < 0.3 and m["touchdown_speed_m_s"] < 1.0)


def _tracks(out: Path, name: str, title: str, runs: dict) -> list:
    """Top view of every run's track and the time history of its errors."""
    top = [(label, f.truth["p_n_m"], "-", f.truth["p_e_m"]) for label, f in runs.items()]
    first = next(iter(runs.values()))
    top.append(("reference", first.control["p_ref_n_m"], "k:", first.control["p_ref_e_m"]))
    figs = [panels(out / f"{name}_tracks.png", f"{title}: tracks (top view)", None,
                   [("north (m)", top)], xlabel="east (m)")]
    rows_h, rows_v = [], []
    for label, f in runs.items():
        t, ctl = f.truth["t_s"], f.control
        rn = np.interp(t, ctl["t_s"], ctl["p_ref_n_m"])
        re = np.interp(t, ctl["t_s"], ctl["p_ref_e_m"])
        rd = np.interp(t, ctl["t_s"], ctl["p_ref_d_m"])
        rows_h.append((label, np.hypot(f.truth["p_n_m"] - rn, f.truth["p_e_m"] - re), "-", t))
        rows_v.append((label, f.truth["p_d_m"] - rd, "-", t))
    wind = [(c, first.truth[f"wind_{c}_m_s"], "-", first.truth["t_s"]) for c in "ned"]
    figs.append(panels(out / f"{name}_errors.png", f"{title}: error against the reference",
                       first.truth["t_s"], [("horizontal (m)", rows_h), ("down (m)", rows_v),
                                            ("wind (m/s)", wind)]))
    return figs


# --- the scenarios ---------------------------------------------------------------------------
def turbulence(out: Path, estimator: str = "truth", variant: str | None = None, *,
               hover_s: float = HOVER_S, leg_m: float = LEG_M,
               estimators=("truth", "ekf")) -> Result:
    """Moderate Dryden turbulence on a 5 m/s wind: hover, leg, Land. It flies every one of
    ``estimators`` (the goal is on truth), whatever ``estimator`` says."""
    from sitl.wind import dryden_parameters
    r = Result("turbulence", "not the paper's: wind robustness")
    runs = {e: fly(out / f"run_{e}", estimator=e, variant=variant, w20_m_s=W20_MODERATE_M_S,
                   hover_s=hover_s, leg_m=leg_m) for e in estimators}
    dp = dryden_parameters(ALT_M, W20_MODERATE_M_S)
    r.metrics.update(w20_m_s=W20_MODERATE_M_S, mean_wind_m_s=MEAN_WIND_M_S,
                     dryden_sigma_u_m_s=dp.sigma_u_m_s, dryden_sigma_v_m_s=dp.sigma_v_m_s,
                     dryden_sigma_w_m_s=dp.sigma_w_m_s, dryden_L_u_m=dp.L_u_m,
                     dryden_L_v_m=dp.L_v_m, dryden_L_w_m=dp.L_w_m)
    per = {e: flight_metrics(f) for e, f in runs.items()}
    for e, m in per.items():
        r.metrics.update({f"{e}: {k}": v for k, v in m.items()})
    m = per[estimators[0]]
    checks = []
    for axis, sigma, L, transverse in (("u", dp.sigma_u_m_s, dp.L_u_m, False),
                                       ("v", dp.sigma_v_m_s, dp.L_v_m, True),
                                       ("w", dp.sigma_w_m_s, dp.L_w_m, True)):
        tol = sigma_tolerance(sigma, L, MEAN_WIND_M_S, m["hover_window_s"], transverse)
        got = m[f"hover_wind_{axis}_sigma_m_s"]
        r.metrics[f"sigma_{axis}_tolerance_m_s"] = tol
        checks.append((axis, got, sigma, tol, abs(got - sigma) <= tol))
    r.claim(f"Dryden turbulence of moderate intensity at {ALT_M:.0f} m (W20 = 30 kn)",
            "MIL-F-8785C: σ " + ", ".join(f"{a} {s:.2f}" for a, _, s, _, _ in checks) + " m/s",
            "σ " + ", ".join(f"{a} {g:.2f} ± {tol:.2f}" for a, g, _, tol, _ in checks)
            + f" m/s over {m['hover_window_s']:.0f} s of hover",
            all(c[-1] for c in checks), "tolerance: 3 standard deviations of a sample RMS "
            "over the hover window (correlation time L/V, V = the 5 m/s mean wind)")
    note = ""
    if "ekf" in per:
        k = per["ekf"]
        note = (f"EKF run: true error {k['hover_horizontal_rms_m']:.3f} m RMS, estimate error "
                f"{k['hover_estimate_horizontal_rms_m']:.3f} m RMS")
    r.claim(f"hover horizontal RMS ≤ {HOVER_RMS_GOAL_M} m on truth ({estimators[0]} estimator)",
            NOT_PAPER, f"{m['hover_horizontal_rms_m']:.3f} m RMS, max "
            f"{m['hover_horizontal_max_m']:.3f} m; vertical {m['hover_vertical_rms_m']:.3f} m "
            f"RMS, max {m['hover_vertical_max_m']:.3f} m",
            m["hover_horizontal_rms_m"] <= HOVER_RMS_GOAL_M, note)
    for e, k in per.items():
        _landed_claim(r, f"{e} estimator", k)
    r.figures += _tracks(out, "turbulence", "Moderate turbulence on a 5 m/s wind",
                         {f"{e} estimator": f for e, f in runs.items()})
    return r


def mismatch(out: Path, estimator: str = "truth", variant: str | None = None, *,
             hover_s: float = HOVER_S, leg_m: float = LEG_M,
             cases=tuple(MISMATCH_CASES)) -> Result:
    """The nominal design against plants that differ from it: flights and linear margins."""
    from autopilot.schedule import design_schedule
    r = Result("mismatch", "not the paper's: wind robustness")
    unknown = [c for c in cases if c not in MISMATCH_CASES]
    if unknown:
        raise ValueError(f"unknown mismatch case(s) {unknown}; choose from {list(MISMATCH_CASES)}")
    design = design_schedule(None, variant=variant)
    runs = {}
    for k, case in enumerate(cases):
        change = MISMATCH_CASES[case]
        run_dir = out / f"run{k}"
        vehicle = None if change is None else scaled_vehicle(*change, run_dir / "vehicle.yaml")
        margins = hover_margins(vehicle)
        runs[case] = f = fly(run_dir, estimator=estimator, vehicle=vehicle, schedule=design,
                             variant=variant, hover_s=hover_s, leg_m=leg_m)
        m = flight_metrics(f)
        m.update({f"zeta_min_{mode}": z for mode, z in margins.items()})
        r.metrics.update({f"{case}: {name}": v for name, v in m.items()})
        r.claim(f"{case}: no saturation longer than {SATURATION_GOAL_S} s", NOT_PAPER,
                f"longest {m['longest_saturation_s']:.3f} s; hover "
                f"{m['hover_horizontal_rms_m']:.3f} m RMS, cross-track {m['mission_cross_track_rms_m']:.3f} m RMS, touchdown "
                f"{m['touchdown_distance_m']:.2f} m from the spot; ζ_min hold "
                f"{margins['hold']:.3f}, hover {margins['hover']:.3f}",
                m["longest_saturation_s"] <= SATURATION_GOAL_S)
        _landed_claim(r, case, m)
    r.figures += _tracks(out, "mismatch", "Nominal design, mismatched plants (5 m/s wind)", runs)
    return r


SCENARIOS = {"turbulence": turbulence, "mismatch": mismatch}
