"""One run of a campaign: its seed and draws, the flight in process, its metrics and row.

The base flight ``gust-hover`` is the paper's §4.5 experiment
(:func:`gcs_tools.scenarios.paper.gust_hover`) on the in-process loop
(:class:`gcs_tools.inprocess.InProcessLoop`) instead of two processes: the
vehicle starts hovering at 10 m, heading north (``HOVER_10M``, hold heading 0);
before the first frame a ground script on the loop's in-memory ground link sets
the plant's ``SIM_GUST_*`` parameters over MAVLink (routed by the autopilot to
the plant's component, as the scenario does over UDP) so that a 1−cos gust
starts at ``gust_start_s`` and is held; the run ends at ``duration_s``.  (The
plant flies what it was sent: each value as MAVLink's float32, as over UDP; the
row records the draws as drawn.)  The
autopilot's ``QS_POS_INT`` is set before the first frame, as the scenario's
start-up parameter file sets it.

:func:`run_one` is the unit of work handed to Dask: a pure function of the
spec and the run's index.  It never raises for a flight that fails: the row
says ``status: failed`` with the error and the seed.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import yaml
from pymavlink.dialects.v20 import all as mavlink

from .spec import CampaignSpec, spec_from_mapping

log = logging.getLogger(__name__)

PLANT_COMPONENT = 25
HOVER_10M = {"position_ned_m": [0.0, 0.0, -10.0], "airborne": True}
SPOT_NED_M = np.array([0.0, 0.0, -10.0])
_SCHEDULES: dict = {}               # design vehicle's content -> gain schedule, per worker
SCHEDULES_KEPT = 4                  # schedules a worker keeps (the nominal, a few dispersed)


def run_seed(campaign_seed: int, index: int) -> int:
    """The run's seed: a 32-bit word of numpy's SeedSequence on (campaign seed, index),
    so runs are independent streams and any one can be drawn again on its own."""
    return int(np.random.SeedSequence(campaign_seed, spawn_key=(index,)).generate_state(1)[0])


def draws(spec: CampaignSpec, seed: int, index: int = 0) -> dict:
    """The dispersed values of the run with this seed and index, in the spec's (sorted)
    order: a grid's from the run's grid point (no random number drawn for it, so a spec
    without grids draws what it always drew), the others from the seed."""
    from .spec import vehicle_numbers
    rng = np.random.default_rng(seed)
    grid = spec.grid_point(index)
    nominal_vehicle = None
    out = {}
    for d in spec.dispersions:
        if d.name.startswith("vehicle."):
            if nominal_vehicle is None:
                nominal_vehicle = vehicle_numbers(spec.flight["vehicle"])
            nominal = nominal_vehicle[d.name]
        else:
            nominal = float(spec.flight[d.name])
        out[d.name] = d.apply(grid[d.name], nominal) if d.kind == "grid" else \
            d.draw(rng, nominal)
    return out


def _schedule(design_vehicle):
    """The design vehicle's gain schedule, kept per worker process by the file's content:
    a nominal design is designed (or loaded) once; a dispersed one (``design: dispersed``,
    a new file in each run's temporary directory) is designed for its run and then
    dropped, oldest first, so a long campaign neither grows the worker's memory nor could
    meet a reused temporary path."""
    from autopilot.schedule import design_schedule
    key = ("default" if design_vehicle is None
           else hashlib.sha256(Path(design_vehicle).read_bytes()).hexdigest())
    if key not in _SCHEDULES:
        while len(_SCHEDULES) >= SCHEDULES_KEPT:
            _SCHEDULES.pop(next(iter(_SCHEDULES)))
        _SCHEDULES[key] = design_schedule(design_vehicle)
    return _SCHEDULES[key]


def _vehicle_file(spec: CampaignSpec, values: dict, run_dir: Path):
    """The plant's vehicle file: the base one, or a copy with the dispersed numbers."""
    from sitl.model import DEFAULT_VEHICLE
    changes = {k: v for k, v in values.items() if k.startswith("vehicle.")}
    base = spec.flight["vehicle"]
    if not changes:
        return base
    data = yaml.safe_load(Path(base or DEFAULT_VEHICLE).read_text())
    for name, value in changes.items():
        node = data
        *path, last = name.split(".")[1:]
        for k in path:
            node = node[k]
        node[last] = value
    out = run_dir / "vehicle.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def _gust_params(flight: dict) -> dict:
    """SIM_GUST_* for a gust blowing toward ``gust_toward_deg`` (the plant takes where it
    comes from), held to the end (as the paper's scenario sets it)."""
    return {"SIM_GUST_SPD": flight["gust_speed_m_s"],
            "SIM_GUST_DIR": (flight["gust_toward_deg"] + 180.0) % 360.0,
            "SIM_GUST_RISE": flight["gust_rise_s"], "SIM_GUST_HOLD": 1e4, "SIM_GUST_REL": 0.0,
            "SIM_GUST_START": flight["gust_start_s"]}


def _wind_params(flight: dict) -> dict:
    """SIM_WIND_* for the steady wind and the turbulence; none when both are off, so a
    flight without them sets exactly what it set before they existed."""
    if not (flight["wind_speed_m_s"] or flight["turbulence_w20_m_s"]):
        return {}
    return {"SIM_WIND_SPD": flight["wind_speed_m_s"], "SIM_WIND_DIR": flight["wind_from_deg"],
            "SIM_WIND_TURB": flight["turbulence_w20_m_s"]}


def fly(spec: CampaignSpec, values: dict, seed: int, run_dir: Path) -> np.ndarray:
    """Fly the base flight with the dispersed ``values``; the truth log (run_dir/truth.npy)."""
    flight = dict(spec.flight)
    flight.update({k: v for k, v in values.items() if not k.startswith("vehicle.")})
    vehicle = _vehicle_file(spec, values, run_dir)
    design = spec.flight["vehicle"] if flight["design"] == "nominal" else vehicle
    plant_seed = seed if flight["sensor_seed"] == "per_run" else int(flight["sensor_seed"])
    if flight["base"] == "mission":
        _fly_mission(flight, vehicle, design, plant_seed, run_dir)
    else:
        _fly_gust_hover(flight, vehicle, design, plant_seed, run_dir)
    return np.load(run_dir / "truth.npy")


def reference_at(truth: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller's reference position at each truth row (the last control row at or
    before it), and whether the vehicle was armed then."""
    k = np.clip(np.searchsorted(control["t_s"], truth["t_s"], side="right") - 1, 0,
                len(control) - 1)
    ref = np.stack([control[f"p_ref_{a}_m"][k] for a in "ned"], axis=1)
    return ref, control["armed"][k] > 0.5


def _set_up(loop, flight: dict):
    """QS_POS_INT, then the wind and the gust through the ground link (routed by the
    autopilot to the plant's component); the link and the autopilot's heartbeat."""
    from ..params import ParamClient
    from ..vehicle import Target
    ok, why = loop.face.params.set("QS_POS_INT", int(flight["position_integral"]))
    if not ok:
        raise RuntimeError(f"QS_POS_INT refused: {why}")
    link = loop.ground()
    hb = link.wait_vehicle(1, 30.0)
    if hb is None:
        raise RuntimeError("no heartbeat from the autopilot on the ground link")
    plant = ParamClient(link, Target(hb.get_srcSystem(), hb.get_srcComponent(), hb),
                        component=PLANT_COMPONENT)
    for name, value in {**_wind_params(flight), **_gust_params(flight)}.items():
        ok, got = plant.set(name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        if not ok:
            raise RuntimeError(f"{name} = {value} refused (kept {got})")
    return link, hb


def _fly_gust_hover(flight: dict, vehicle, design, plant_seed: int, run_dir: Path) -> None:
    from sitl.initial_state import load_initial_state
    from ..inprocess import InProcessLoop
    state_file = run_dir / "initial_state.yaml"          # as the scenario passes it
    state_file.write_text(yaml.safe_dump(HOVER_10M))
    initial = load_initial_state(state_file)
    loop = InProcessLoop.build(seed=plant_seed, estimator=flight["estimator"], vehicle=vehicle,
                               initial_state=initial, hold_heading_deg=0.0, run_dir=run_dir,
                               duration_s=flight["duration_s"], schedule=_schedule(design))
    with loop:
        _set_up(loop, flight)
        end = loop.run()
        if end != "duration reached":
            raise RuntimeError(f"the flight stopped early: {end}")


ARM_WITHIN_S = 60.0                 # base: mission: the pre-arm checks pass within this


def _fly_mission(flight: dict, vehicle, design, plant_seed: int, run_dir: Path) -> None:
    """The mission file flown from the ground at its planned home, as a ground station
    flies it: upload (mission, fence, rally), arm (retried while the pre-arm checks refuse,
    the EKF converging), Mission mode; the run ends when the vehicle has landed and
    disarmed, or at the flight's duration."""
    from ..inprocess import InProcessLoop
    from ..mission_transfer import Status, Upload, run_transfer
    from ..planfile import read_plan_file
    from ..vehicle import Target, run_command, set_mode_command
    plan = read_plan_file(flight["mission"])
    loop = InProcessLoop.build(seed=plant_seed, estimator=flight["estimator"], vehicle=vehicle,
                               run_dir=run_dir, duration_s=flight["duration_s"],
                               schedule=_schedule(design), home=plan.home)
    with loop:
        link, hb = _set_up(loop, flight)
        target = Target(hb.get_srcSystem(), hb.get_srcComponent(), hb)
        for mission_type, items in plan.lists().items():
            if items or mission_type == 0:
                transfer = run_transfer(link, Upload(target.system, target.component,
                                                     mission_type, list(items)))
                if transfer.status is not Status.SUCCESS:
                    raise RuntimeError(f"mission upload failed: {transfer.reason()}")
        while True:
            cmd = run_command(link, target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
            if cmd.accepted:
                break
            if loop.time_s > ARM_WITHIN_S:
                raise RuntimeError(f"not armed within {ARM_WITHIN_S:.0f} s: {cmd.describe()}")
            loop.run_to(loop.time_s + 1.0)
        command, params = set_mode_command(target, "mission")
        cmd = run_command(link, target, command, params)
        if not cmd.accepted:
            raise RuntimeError(f"Mission mode refused: {cmd.describe()}")
        end = "time reached"
        while end == "time reached" and loop.ap.flight.armed:
            end = loop.run_to(loop.time_s + 0.5)
            link.recv()                                 # telemetry: nobody reads it here
        if end == "held by SIM_PAUSE_AT":
            raise RuntimeError(f"the flight stopped early: {end}")


def failsafes_announced(tlog: Path) -> list[str]:
    """The failsafes the vehicle announced in the run, in order: its STATUSTEXTs that begin
    "Failsafe" in the telemetry log its ground-station face kept (gcs.tlog), as a user
    reading that log sees them."""
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(str(tlog), dialect="all")
    out = []
    try:
        while True:
            m = conn.recv_match(type="STATUSTEXT")
            if m is None:
                return out
            if (m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
                    and m.text.startswith("Failsafe")):
                out.append(m.text)
    finally:
        conn.close()


SETTLED_M = 0.05                 # settling_time_s: within this of the final offset
TRACK_EVERY = 10                 # the row's track: every 10th truth row (50 Hz -> 5 Hz)


def track(log_: np.ndarray, target: np.ndarray) -> dict:
    """The run's error at 5 Hz, for the report's envelope of trajectories: from ``target``
    (the spot, or the reference at each row; NaN where there is none): ``track_t_s``,
    ``track_h_m`` (horizontal) and ``track_dz_m`` (height, + down)."""
    k = slice(0, None, TRACK_EVERY)
    target = np.broadcast_to(target, (len(log_), 3))[k]
    return {"track_t_s": log_["t_s"][k].tolist(),
            "track_h_m": np.hypot(log_["p_n_m"][k] - target[:, 0],
                                  log_["p_e_m"][k] - target[:, 1]).tolist(),
            "track_dz_m": (log_["p_d_m"][k] - target[:, 2]).tolist()}


def metrics(log_: np.ndarray, settle_from_s: float = 0.0) -> dict:
    """The run's metrics from its truth log (names and meanings: spec.METRICS);
    ``settle_from_s`` is when the gust reached its full strength."""
    p = np.stack([log_["p_n_m"], log_["p_e_m"], log_["p_d_m"]], axis=1)
    err = p - SPOT_NED_M
    horiz = np.hypot(err[:, 0], err[:, 1])
    dz = np.abs(err[:, 2])
    f_ground = np.sqrt(log_["f_ground_n_N"] ** 2 + log_["f_ground_e_N"] ** 2
                       + log_["f_ground_d_N"] ** 2)
    contact = np.flatnonzero(f_ground > 0.0)
    finite = bool(np.all(np.isfinite(p)))
    t = log_["t_s"]
    energy = float(np.sum(0.5 * (log_["p_bat_W"][1:] + log_["p_bat_W"][:-1]) * np.diff(t)))
    # the offset's settling: the last time after settle_from_s that it was farther than
    # SETTLED_M from its final value (0: it never was)
    out = np.flatnonzero((t >= settle_from_s) & (np.abs(horiz - horiz[-1]) > SETTLED_M))
    settling = float(t[out[-1]] - settle_from_s) if len(out) else 0.0
    return {
        "max_position_error_m": float(np.max(np.linalg.norm(err, axis=1))),
        "max_horizontal_m": float(np.max(horiz)), "max_abs_dz_m": float(np.max(dz)),
        "final_horizontal_m": float(horiz[-1]), "final_abs_dz_m": float(dz[-1]),
        "energy_J": energy,
        "gust_peak_m_s": float(np.max(np.hypot(log_["wind_n_m_s"], log_["wind_e_m_s"]))),
        "crashed": bool(len(contact) > 0 or not finite),
        "touchdown_n_m": float(p[contact[0], 0]) if len(contact) else math.nan,
        "touchdown_e_m": float(p[contact[0], 1]) if len(contact) else math.nan,
        "settling_time_s": settling,
        "mission_completed": False, "max_tracking_error_m": math.nan,
        "landed_from_home_n_m": math.nan, "landed_from_home_e_m": math.nan,
    }


HARD_CONTACT_M_S = 1.0           # base: mission: a ground contact faster than this crashed


def mission_metrics(log_: np.ndarray, control: np.ndarray) -> dict:
    """A mission run's metrics (spec.METRICS; the gust-hover's spot metrics are NaN)."""
    p = np.stack([log_["p_n_m"], log_["p_e_m"], log_["p_d_m"]], axis=1)
    v = np.stack([log_["v_n_m_s"], log_["v_e_m_s"], log_["v_d_m_s"]], axis=1)
    t = log_["t_s"]
    on_ground = log_["f_ground_d_N"] < 0.0
    ref, armed = reference_at(log_, control)
    airborne = armed & ~on_ground & np.all(np.isfinite(ref), axis=1)
    err = np.linalg.norm(p - ref, axis=1)
    hard = on_ground & (np.linalg.norm(v, axis=1) > HARD_CONTACT_M_S)
    finite = bool(np.all(np.isfinite(p)))
    energy = float(np.sum(0.5 * (log_["p_bat_W"][1:] + log_["p_bat_W"][:-1]) * np.diff(t)))
    armed_ever = bool(np.any(control["armed"] > 0.5))
    completed = armed_ever and control["armed"][-1] < 0.5 and bool(on_ground[-1])
    nan = math.nan
    return {
        "max_position_error_m": nan, "max_horizontal_m": nan, "max_abs_dz_m": nan,
        "final_horizontal_m": nan, "final_abs_dz_m": nan, "settling_time_s": nan,
        "touchdown_n_m": nan, "touchdown_e_m": nan,
        "energy_J": energy,
        "gust_peak_m_s": float(np.max(np.hypot(log_["wind_n_m_s"], log_["wind_e_m_s"]))),
        "crashed": bool(np.any(hard) or not finite),
        "mission_completed": completed,
        "max_tracking_error_m": float(np.max(err[airborne])) if np.any(airborne) else nan,
        "landed_from_home_n_m": float(p[-1, 0]) if on_ground[-1] else nan,
        "landed_from_home_e_m": float(p[-1, 1]) if on_ground[-1] else nan,
    }


def run_one(raw_spec: dict, index: int, keep_dir: str | None = None) -> dict:
    """Run ``index`` of the campaign: its row (never raises for a failed flight).

    ``keep_dir``: keep the run's logs there (``campaign rerun``); otherwise they go in a
    temporary directory, deleted once the metrics are taken."""
    spec = spec_from_mapping(raw_spec, "<campaign spec>")
    seed = run_seed(spec.seed, index)
    row = {"run_id": index, "seed": seed, "status": "ok", "error": "", "passed": False,
           "truth_sha256": "", "wall_s": math.nan}
    values = {}
    t0 = time.perf_counter()
    try:
        values = draws(spec, seed, index)
        if keep_dir is not None:
            run_dir = Path(keep_dir)
            run_dir.mkdir(parents=True, exist_ok=True)
            truth = fly(spec, values, seed, run_dir)
            control = np.load(run_dir / "control.npy")
            announced = failsafes_announced(run_dir / "gcs.tlog")
        else:
            with tempfile.TemporaryDirectory(prefix="quadsitl-run-") as tmp:
                truth = fly(spec, values, seed, Path(tmp))
                control = np.load(Path(tmp) / "control.npy")
                announced = failsafes_announced(Path(tmp) / "gcs.tlog")
        row["truth_sha256"] = hashlib.sha256(truth.tobytes()).hexdigest()
        if spec.flight["base"] == "mission":
            m = mission_metrics(truth, control)
            target = reference_at(truth, control)[0]
        else:
            gust = {**spec.flight, **values}
            m = metrics(truth, settle_from_s=gust["gust_start_s"] + gust["gust_rise_s"])
            target = SPOT_NED_M
        m["failsafes"] = len(announced)
        row.update(m)
        row["first_failsafe"] = announced[0] if announced else ""
        row["passed"] = spec.passed(m)
        row.update(track(truth, target))
    except Exception as exc:                   # noqa: BLE001 - a failed run is a row, not a stop
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=8)
        log.warning("run %d (seed %d) failed: %s", index, seed, row["error"])
    row["wall_s"] = time.perf_counter() - t0
    row["worker_pid"] = os.getpid()
    for name, value in values.items():
        row[f"d.{name}"] = value
    return row
