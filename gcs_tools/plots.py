"""``quadsitl plot``: the figures a control engineer wants from a run.

From a run directory (the plant's ``truth.npy`` and, if present, the
autopilot's ``control.npy``) or from any MAVLink ``.tlog`` (what a ground
station saw: ATTITUDE, LOCAL_POSITION_NED, ...), write PNG files:

- ``attitude.png``   roll, pitch, yaw against the reference frame's, as E123 angles
                     of the body relative to level-north (deg): the paper's sequence,
                     the one ``--initial-state`` files take (a 20/20/20 start plots
                     as 20/20/20); MAVLink's 3-2-1 ATTITUDE is converted
- ``position.png``   north, east, down against the references
- ``velocity.png``   north, east, down velocity against the references
- ``rotors.png``     rotor speeds
- ``motors.png``     motor voltages, currents and electrical power
- ``battery.png``    bus voltage, battery power and state of charge
- ``path3d.png``     the 3-D path
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

import numpy as np

from .errors import UserError

log = logging.getLogger(__name__)


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def euler321_deg(q0, q1, q2, q3):
    """Aerospace (3-2-1) roll, pitch, yaw (deg) of q_ned_b arrays, as MAVLink's ATTITUDE."""
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1, 1))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return np.degrees(roll), np.degrees(pitch), np.degrees(yaw)


def e123_deg(q0, q1, q2, q3):
    """E123 roll, pitch, yaw (deg) of the body relative to level-north, from q_ned_b arrays:
    R_br = R3(yaw) R2(pitch) R1(roll) with R_br = R_ibᵀ (sitl.model.frames'
    ``e123_from_dcm_br``, docs/model.md §1), the angles of ``--initial-state`` files."""
    q0, q1, q2, q3 = (np.asarray(v, dtype=float) for v in (q0, q1, q2, q3))
    r20 = 2 * (q1 * q3 + q0 * q2)                    # R_br[2,0] = R_ib[0,2]
    r21 = 2 * (q2 * q3 - q0 * q1)                    # R_br[2,1] = R_ib[1,2]
    r22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    r10 = 2 * (q1 * q2 - q0 * q3)                    # R_br[1,0] = R_ib[0,1]
    r00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    pitch = np.arcsin(np.clip(r20, -1, 1))
    roll = np.arctan2(-r21, r22)
    yaw = np.arctan2(-r10, r00)
    return np.degrees(roll), np.degrees(pitch), np.degrees(yaw)


def quat_from_euler321(roll_rad, pitch_rad, yaw_rad):
    """q_ned_b (scalar first) arrays of 3-2-1 angles (MAVLink's ATTITUDE)."""
    cr, sr = np.cos(np.asarray(roll_rad) / 2), np.sin(np.asarray(roll_rad) / 2)
    cp, sp = np.cos(np.asarray(pitch_rad) / 2), np.sin(np.asarray(pitch_rad) / 2)
    cy, sy = np.cos(np.asarray(yaw_rad) / 2), np.sin(np.asarray(yaw_rad) / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def e123_deg_from_euler321(roll_rad, pitch_rad, yaw_rad):
    return e123_deg(*quat_from_euler321(roll_rad, pitch_rad, yaw_rad))


def load_run(path: Path, sysid: int | None = None) -> dict:
    """Signals of a run directory or a .tlog, as a dict of arrays (SI, NED)."""
    path = Path(path)
    if path.is_dir():
        truth_path = path / "truth.npy"
        if not truth_path.exists():
            raise FileNotFoundError(f"{path} has no truth.npy: not a quadsitl run directory")
        L = np.load(truth_path)
        if len(L) == 0:
            raise ValueError(f"{truth_path} has no rows yet")
        d = {"t": L["t_s"], "source": "truth log", "time_label": "simulated time (s)"}
        for a in "ned":
            d[f"p_{a}"] = L[f"p_{a}_m"]
            d[f"v_{a}"] = L[f"v_{a}_m_s"]
        d["roll"], d["pitch"], d["yaw"] = e123_deg(L["q0"], L["q1"], L["q2"], L["q3"])
        for j in range(1, 5):
            d[f"omega{j}"] = L[f"omega{j}_rad_s"]
            d[f"u{j}"] = L[f"u{j}_V"]
            d[f"i{j}"] = L[f"i{j}_A"]
        d["v_bus"], d["p_bat"], d["soc"] = L["v_bus_V"], L["p_bat_W"], L["soc"]
        active = np.flatnonzero(np.max([L[f"u{j}_V"] for j in range(1, 5)], axis=0) > 0.05)
        if active.size:
            d["active"] = (float(L["t_s"][active[0]]), float(L["t_s"][active[-1]]))
        ctl_path = path / "control.npy"
        if ctl_path.exists():
            C = np.load(ctl_path)
            d["ref_t"] = C["t_s"]
            for a in "ned":
                d[f"p_ref_{a}"] = C[f"p_ref_{a}_m"]
                d[f"v_ref_{a}"] = C[f"v_ref_{a}_m_s"]
            # the control log keeps r's 3-2-1 tilt and heading: the same E123 as the body's
            d["ref_roll"], d["ref_pitch"], d["ref_yaw"] = e123_deg_from_euler321(
                C["ref_roll_rad"], C["ref_pitch_rad"], C["ref_heading_rad"])
        return d
    if path.is_file():
        return _load_tlog(path, sysid)
    raise FileNotFoundError(f"{path}: no such run directory or log file")


_TLOG_TYPES = ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "BATTERY_STATUS",
               "ESC_TELEMETRY_1_TO_4", "POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET"]


def _load_tlog(path: Path, sysid: int | None = None) -> dict:
    """What a ground station saw: the vehicle's messages in a .tlog, on the vehicle's clock.

    Times are the vehicle's ``time_boot_ms`` (the simulated time for quadsitl), not the
    log's wall-clock stamps (a lockstep run is faster than real time); messages without
    a boot time are placed by interpolating between those with one.
    """
    import os
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    try:
        mlog = mavutil.mavlink_connection(str(path), dialect="all")
    except Exception as exc:                        # pymavlink raises many kinds
        raise ValueError(f"{path}: not a MAVLink log ({exc})") from None
    rows = {k: [] for k in ("ATT", "POS", "BAT", "ESC", "PREF", "AREF", "ARMED", "CLOCK")}
    vehicle = sysid
    while True:
        try:
            m = mlog.recv_match(type=_TLOG_TYPES, blocking=False)
        except Exception:                           # a damaged tail: keep what was read
            break
        if m is None:
            break
        src = m.get_srcSystem()
        kind = m.get_type()
        if vehicle is None:
            if kind == "HEARTBEAT" and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID \
                    and m.type != mavutil.mavlink.MAV_TYPE_GCS:
                vehicle = src
            else:
                continue
        if src != vehicle:
            continue
        wall = getattr(m, "_timestamp", 0.0)
        boot = getattr(m, "time_boot_ms", None)
        if boot is not None:
            rows["CLOCK"].append((wall, boot / 1000.0))
        t = boot / 1000.0 if boot is not None else None
        if kind == "HEARTBEAT":
            armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            rows["ARMED"].append((wall, armed))
        elif kind == "ATTITUDE":
            rows["ATT"].append((t, m.roll, m.pitch, m.yaw))      # 3-2-1, rad
        elif kind == "LOCAL_POSITION_NED":
            rows["POS"].append((t, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "BATTERY_STATUS" and m.voltages[0] < 65535:
            rows["BAT"].append((wall, m.voltages[0] * 1e-3, m.current_battery * 0.01,
                                m.battery_remaining * 0.01))
        elif kind == "ESC_TELEMETRY_1_TO_4":
            rows["ESC"].append((wall, *[r * math.pi / 30 for r in m.rpm],
                                *[v * 0.01 for v in m.voltage], *[c * 0.01 for c in m.current]))
        elif kind == "POSITION_TARGET_LOCAL_NED":
            rows["PREF"].append((t, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "ATTITUDE_TARGET":
            rows["AREF"].append((t, *e123_deg(*[np.array(q) for q in m.q])))
    if vehicle is None:
        raise ValueError(f"{path}: no vehicle heartbeat in this log")
    if not rows["ATT"] and not rows["POS"]:
        raise ValueError(f"{path}: no ATTITUDE or LOCAL_POSITION_NED messages from system "
                         f"{vehicle} in this log")
    clock = np.array(rows["CLOCK"]) if rows["CLOCK"] else None

    def on_vehicle_clock(wall):
        wall = np.asarray(wall, dtype=float)
        if clock is None or len(clock) < 2:
            return wall - wall[0]
        return np.interp(wall, clock[:, 0], clock[:, 1])

    d = {"source": f"tlog {path.name}, system {vehicle}",
         "time_label": "vehicle time (s)" if clock is not None else "log time (s)"}
    if rows["POS"]:
        a = np.array(rows["POS"], dtype=float)
        d["t"] = a[:, 0]
        for k, ax in enumerate("ned"):
            d[f"p_{ax}"] = a[:, 1 + k]
            d[f"v_{ax}"] = a[:, 4 + k]
    if rows["ATT"]:
        a = np.array(rows["ATT"], dtype=float)
        d["att_t"] = a[:, 0]
        d["roll"], d["pitch"], d["yaw"] = e123_deg_from_euler321(a[:, 1], a[:, 2], a[:, 3])
    if rows["PREF"]:
        a = np.array(rows["PREF"], dtype=float)
        d["ref_t"] = a[:, 0]
        for k, ax in enumerate("ned"):
            d[f"p_ref_{ax}"] = a[:, 1 + k]
            d[f"v_ref_{ax}"] = a[:, 4 + k]
    if rows["AREF"]:
        a = np.array(rows["AREF"], dtype=float)
        d["aref_t"] = a[:, 0]
        d["ref_roll"], d["ref_pitch"], d["ref_yaw"] = a[:, 1], a[:, 2], a[:, 3]
    if rows["BAT"]:
        a = np.array(rows["BAT"])
        d["bat_t"], d["v_bus"], d["i_bat"], d["soc"] = (on_vehicle_clock(a[:, 0]), a[:, 1],
                                                         a[:, 2], a[:, 3])
        d["p_bat"] = d["v_bus"] * d["i_bat"]
    if rows["ESC"]:
        a = np.array(rows["ESC"])
        d["esc_t"] = on_vehicle_clock(a[:, 0])
        for j in range(4):
            d[f"omega{j + 1}"] = a[:, 1 + j]
            d[f"u{j + 1}"] = a[:, 5 + j]
            d[f"i{j + 1}"] = a[:, 9 + j]
    armed = [w for w, on in rows["ARMED"] if on]
    if armed:
        t_armed = on_vehicle_clock(armed)
        d["active"] = (float(t_armed[0]), float(t_armed[-1]))
    return d


def _timebase(d: dict, key: str) -> str:
    """Which time array a signal is sampled on."""
    if key.startswith(("p_ref_", "v_ref_")):
        return "ref_t"
    if key.startswith("ref_"):
        return "aref_t" if "aref_t" in d else "ref_t"
    if key in ("roll", "pitch", "yaw") and "att_t" in d:
        return "att_t"
    if key in ("v_bus", "i_bat", "soc", "p_bat") and "bat_t" in d:
        return "bat_t"
    if key[:-1] in ("omega", "u", "i") and key[-1].isdigit() and "esc_t" in d:
        return "esc_t"
    return "t"


def crop(d: dict, t0: float, t1: float) -> dict:
    """The signals between t0 and t1 (every series on its own time base)."""
    bases = {b for b in ("t", "att_t", "ref_t", "aref_t", "bat_t", "esc_t") if b in d}
    keep = {b: (d[b] >= t0) & (d[b] <= t1) for b in bases}
    out = {}
    for key, value in d.items():
        if isinstance(value, np.ndarray):
            base = key if key in bases else _timebase(d, key)
            out[key] = value[keep[base]] if base in keep and len(keep[base]) == len(value) \
                else value
        else:
            out[key] = value
    return out


def flight_window(d: dict, margin_s: float = 2.0):
    """(t0, t1) around the motors' activity (truth) or the armed time (tlog), or None."""
    active = d.get("active")
    if active is None:
        return None
    return active[0] - margin_s, active[1] + margin_s


def _save(fig, out: Path, name: str, written: list) -> None:
    path = out / name
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    written.append(path)
    fig.clf()


def plot_run(d: dict, out: Path) -> list[Path]:
    """Write every figure the signals allow; returns the files written."""
    plt = _mpl()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    title = d.get("source", "")
    tlabel = d.get("time_label", "time (s)")

    if "roll" in d:
        t = d.get("att_t", d.get("t"))
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, name in zip(axes, ("roll", "pitch", "yaw")):
            ax.plot(t, d[name], label=f"{name}")
            if f"ref_{name}" in d:
                ax.plot(d[_timebase(d, f"ref_{name}")], d[f"ref_{name}"], "--",
                        label="reference frame r" if "aref_t" not in d else "target")
            ax.set_ylabel(f"{name} (deg)")
            ax.grid(True)
            ax.legend(loc="best", fontsize=8)
        axes[0].set_title(f"attitude: E123 angles vs level-north (as --initial-state), "
                          f"{title}", fontsize=9)
        axes[-1].set_xlabel(tlabel)
        _save(fig, out, "attitude.png", written)
        plt.close(fig)

    for kind, unit, fname in (("p", "m", "position.png"), ("v", "m/s", "velocity.png")):
        if f"{kind}_n" not in d:
            continue
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, a, label in zip(axes, "ned", ("north", "east", "down")):
            ax.plot(d["t"], d[f"{kind}_{a}"], label=label)
            if f"{kind}_ref_{a}" in d:
                ax.plot(d["ref_t"], d[f"{kind}_ref_{a}"], "--", label="reference")
            ax.set_ylabel(f"{label} ({unit})")
            ax.grid(True)
            ax.legend(loc="best", fontsize=8)
        axes[0].set_title(f"{'position' if kind == 'p' else 'velocity'} (NED), {title}")
        axes[-1].set_xlabel(tlabel)
        _save(fig, out, fname, written)
        plt.close(fig)

    if "omega1" in d:
        t = d.get("esc_t", d.get("t"))
        fig, ax = plt.subplots(figsize=(8, 4))
        for j in range(1, 5):
            ax.plot(t, d[f"omega{j}"], label=f"rotor {j}")
        ax.set_ylabel("rotor speed (rad/s)")
        ax.set_xlabel(tlabel)
        ax.set_title(f"rotor speeds, {title}")
        ax.grid(True)
        ax.legend(fontsize=8)
        _save(fig, out, "rotors.png", written)
        plt.close(fig)

        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for j in range(1, 5):
            axes[0].plot(t, d[f"u{j}"], label=f"motor {j}")
            axes[1].plot(t, d[f"i{j}"], label=f"motor {j}")
            axes[2].plot(t, d[f"u{j}"] * d[f"i{j}"], label=f"motor {j}")
        for ax, lab in zip(axes, ("voltage (V)", "current (A)", "electrical power (W)")):
            ax.set_ylabel(lab)
            ax.grid(True)
        axes[0].legend(fontsize=8, ncol=4)
        axes[0].set_title(f"motors, {title}")
        axes[-1].set_xlabel(tlabel)
        _save(fig, out, "motors.png", written)
        plt.close(fig)

    if "v_bus" in d and len(d["v_bus"]):
        t = d.get("bat_t", d.get("t"))
        fig, axes = plt.subplots(3 if "p_bat" in d else 2, 1, figsize=(8, 6), sharex=True)
        axes[0].plot(t, d["v_bus"])
        axes[0].set_ylabel("bus voltage (V)")
        if "p_bat" in d:
            axes[1].plot(t, d["p_bat"])
            axes[1].set_ylabel("battery power (W)")
        axes[-1].plot(t, d["soc"] * 100)
        axes[-1].set_ylabel("state of charge (%)")
        axes[-1].set_xlabel(tlabel)
        for ax in axes:
            ax.grid(True)
        axes[0].set_title(f"battery, {title}")
        _save(fig, out, "battery.png", written)
        plt.close(fig)

    if "p_n" in d:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        ax.plot(d["p_e"], d["p_n"], -d["p_d"], label="path")
        if "p_ref_n" in d:
            ax.plot(d["p_ref_e"], d["p_ref_n"], -d["p_ref_d"], "--", label="reference")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_zlabel("up (m)")
        ax.set_title(f"3-D path, {title}")
        ax.legend(fontsize=8)
        _save(fig, out, "path3d.png", written)
        plt.close(fig)
    return written


def _window(text: str):
    try:
        t0, t1 = (float(v) if v else None for v in text.split(":"))
    except ValueError:
        raise UserError(f"--time {text!r}: expected T0:T1 in seconds (either may be empty)") \
            from None
    return (-math.inf if t0 is None else t0), (math.inf if t1 is None else t1)


def _cmd_plot(args: argparse.Namespace) -> int:
    try:
        signals = load_run(Path(args.source), args.sysid)
    except (FileNotFoundError, ValueError) as exc:
        raise UserError(str(exc)) from None
    window = _window(args.time) if args.time else (None if args.all else flight_window(signals))
    if window is not None:
        signals = crop(signals, *window)
        if "t" in signals and len(signals["t"]) == 0:
            raise UserError(f"no samples between {window[0]:g} and {window[1]:g} s")
    try:
        files = plot_run(signals, Path(args.output))
    except OSError as exc:
        raise UserError(f"cannot write to {args.output}: {exc.strerror}") from None
    for f in files:
        print(f)
    return 0


def register(sub) -> None:
    p = sub.add_parser("plot", help="write PNG figures of a run directory or a .tlog",
                       description="Figures of attitude, position and velocity against their "
                                   "references, rotor speeds, motor voltages, currents and "
                                   "power, battery and the 3-D path, from a run directory "
                                   "(the plant's truth log and the autopilot's control log) or "
                                   "from any MAVLink .tlog (what a ground station saw). By "
                                   "default the time axis is cropped to the flight (motors "
                                   "running, or armed in a .tlog) with 2 s either side.")
    p.add_argument("source", metavar="RUN_DIR|TLOG")
    p.add_argument("-o", "--output", default="plots", metavar="DIR")
    p.add_argument("--time", metavar="T0:T1", help="plot only this time window (s)")
    p.add_argument("--all", action="store_true", help="the whole run, not just the flight")
    p.add_argument("--sysid", type=int, default=None, metavar="ID",
                   help="in a .tlog of several vehicles: the one to plot (default: the first)")
    p.set_defaults(func=_cmd_plot)
