"""``quadsitl plot``: the figures a control engineer wants from a run.

From a run directory (the plant's ``truth.npy`` and, if present, the
autopilot's ``control.npy``) or from any MAVLink ``.tlog`` (what a ground
station saw: ATTITUDE, LOCAL_POSITION_NED, ...), write PNG files:

- ``attitude.png``   roll, pitch, yaw (3-2-1, deg) against the reference frame's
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

log = logging.getLogger(__name__)


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def euler321_deg(q0, q1, q2, q3):
    """Aerospace roll, pitch, yaw (deg) of q_ned_b arrays (for display only)."""
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1, 1))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return np.degrees(roll), np.degrees(pitch), np.degrees(yaw)


def load_run(path: Path) -> dict:
    """Signals of a run directory or a .tlog, as a dict of arrays (SI, NED)."""
    path = Path(path)
    if path.is_dir():
        truth_path = path / "truth.npy"
        if not truth_path.exists():
            raise FileNotFoundError(f"{path} has no truth.npy: not a quadsitl run directory")
        L = np.load(truth_path)
        d = {"t": L["t_s"], "source": "truth log"}
        for a in "ned":
            d[f"p_{a}"] = L[f"p_{a}_m"]
            d[f"v_{a}"] = L[f"v_{a}_m_s"]
        d["roll"], d["pitch"], d["yaw"] = euler321_deg(L["q0"], L["q1"], L["q2"], L["q3"])
        for j in range(1, 5):
            d[f"omega{j}"] = L[f"omega{j}_rad_s"]
            d[f"u{j}"] = L[f"u{j}_V"]
            d[f"i{j}"] = L[f"i{j}_A"]
        d["v_bus"], d["p_bat"], d["soc"] = L["v_bus_V"], L["p_bat_W"], L["soc"]
        ctl_path = path / "control.npy"
        if ctl_path.exists():
            C = np.load(ctl_path)
            d["ref_t"] = C["t_s"]
            for a in "ned":
                d[f"p_ref_{a}"] = C[f"p_ref_{a}_m"]
                d[f"v_ref_{a}"] = C[f"v_ref_{a}_m_s"]
            d["ref_roll"] = np.degrees(C["ref_roll_rad"])
            d["ref_pitch"] = np.degrees(C["ref_pitch_rad"])
            d["ref_yaw"] = np.degrees(C["ref_heading_rad"])
        return d
    if path.suffix in (".tlog", ".bin", ".log") or path.is_file():
        return _load_tlog(path)
    raise FileNotFoundError(f"{path}: no such run directory or log file")


def _load_tlog(path: Path) -> dict:
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(path), dialect="all")
    rows = {"ATTITUDE": [], "LOCAL_POSITION_NED": [], "BATTERY_STATUS": [], "ESC": []}
    t0 = None
    while True:
        m = mlog.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "BATTERY_STATUS",
                                  "ESC_TELEMETRY_1_TO_4"], blocking=False)
        if m is None:
            break
        t = getattr(m, "_timestamp", 0.0)
        t0 = t if t0 is None else t0
        kind = m.get_type()
        if kind == "ATTITUDE":
            rows["ATTITUDE"].append((t - t0, math.degrees(m.roll), math.degrees(m.pitch),
                                     math.degrees(m.yaw)))
        elif kind == "LOCAL_POSITION_NED":
            rows["LOCAL_POSITION_NED"].append((t - t0, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "BATTERY_STATUS" and m.voltages[0] < 65535:
            rows["BATTERY_STATUS"].append((t - t0, m.voltages[0] * 1e-3, m.current_battery * 0.01,
                                           m.battery_remaining * 0.01))
        elif kind == "ESC_TELEMETRY_1_TO_4":
            rows["ESC"].append((t - t0, *[r * math.pi / 30 for r in m.rpm],
                                *[v * 0.01 for v in m.voltage], *[c * 0.01 for c in m.current]))
    if not rows["ATTITUDE"] and not rows["LOCAL_POSITION_NED"]:
        raise ValueError(f"{path}: no ATTITUDE or LOCAL_POSITION_NED messages in this log")
    d = {"source": f"tlog {path.name}"}
    if rows["LOCAL_POSITION_NED"]:
        a = np.array(rows["LOCAL_POSITION_NED"])
        d["t"] = a[:, 0]
        for k, ax in enumerate("ned"):
            d[f"p_{ax}"] = a[:, 1 + k]
            d[f"v_{ax}"] = a[:, 4 + k]
    if rows["ATTITUDE"]:
        a = np.array(rows["ATTITUDE"])
        d["att_t"] = a[:, 0]
        d["roll"], d["pitch"], d["yaw"] = a[:, 1], a[:, 2], a[:, 3]
    if rows["BATTERY_STATUS"]:
        a = np.array(rows["BATTERY_STATUS"])
        d["bat_t"], d["v_bus"], d["i_bat"], d["soc"] = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    if rows["ESC"]:
        a = np.array(rows["ESC"])
        d["esc_t"] = a[:, 0]
        for j in range(4):
            d[f"omega{j + 1}"] = a[:, 1 + j]
            d[f"u{j + 1}"] = a[:, 5 + j]
            d[f"i{j + 1}"] = a[:, 9 + j]
    return d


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

    if "roll" in d:
        t = d.get("att_t", d.get("t"))
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, name in zip(axes, ("roll", "pitch", "yaw")):
            ax.plot(t, d[name], label=f"{name}")
            if f"ref_{name}" in d:
                ax.plot(d["ref_t"], d[f"ref_{name}"], "--", label="reference frame r")
            ax.set_ylabel(f"{name} (deg)")
            ax.grid(True)
            ax.legend(loc="best", fontsize=8)
        axes[0].set_title(f"attitude (3-2-1 Euler angles), {title}")
        axes[-1].set_xlabel("time (s)")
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
        axes[-1].set_xlabel("time (s)")
        _save(fig, out, fname, written)
        plt.close(fig)

    if "omega1" in d:
        t = d.get("esc_t", d.get("t"))
        fig, ax = plt.subplots(figsize=(8, 4))
        for j in range(1, 5):
            ax.plot(t, d[f"omega{j}"], label=f"rotor {j}")
        ax.set_ylabel("rotor speed (rad/s)")
        ax.set_xlabel("time (s)")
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
        axes[-1].set_xlabel("time (s)")
        _save(fig, out, "motors.png", written)
        plt.close(fig)

    if "v_bus" in d:
        t = d.get("bat_t", d.get("t"))
        fig, axes = plt.subplots(3 if "p_bat" in d else 2, 1, figsize=(8, 6), sharex=True)
        axes[0].plot(t, d["v_bus"])
        axes[0].set_ylabel("bus voltage (V)")
        if "p_bat" in d:
            axes[1].plot(t, d["p_bat"])
            axes[1].set_ylabel("battery power (W)")
        axes[-1].plot(t, d["soc"] * 100)
        axes[-1].set_ylabel("state of charge (%)")
        axes[-1].set_xlabel("time (s)")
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


def _cmd_plot(args: argparse.Namespace) -> int:
    from gcs_tools.cli import UserError
    try:
        signals = load_run(Path(args.source))
    except (FileNotFoundError, ValueError) as exc:
        raise UserError(str(exc)) from None
    files = plot_run(signals, Path(args.output))
    for f in files:
        print(f)
    return 0


def register(sub) -> None:
    p = sub.add_parser("plot", help="write PNG figures of a run directory or a .tlog",
                       description="Figures of attitude, position and velocity against their "
                                   "references, rotor speeds, motor voltages, currents and "
                                   "power, battery and the 3-D path.")
    p.add_argument("source", metavar="RUN_DIR|TLOG")
    p.add_argument("-o", "--output", default="plots", metavar="DIR")
    p.set_defaults(func=_cmd_plot)
