"""The plant process flies the physics: open-loop hover at the trim, lift-off and rest on
the ground, and the response to a SIM_ wind change (issue 3, "What it must show").

Truth comes from the run's truth log (``run_dir/truth.npy``, one ``numpy.load``).
"""

from __future__ import annotations


import numpy as np
import pytest

from gcs_tools.testing import SitlPlant
from harness import Responder, SimClient, airborne, constant_policy, voltage_policy

pytestmark = pytest.mark.usefixtures("warm_kernels")

NOISE_PARAMS = ("SIM_ACC_NOISE", "SIM_GYR_NOISE", "SIM_MAG_NOISE", "SIM_BARO_NOISE",
                "SIM_GPS_NOISE", "SIM_RPM_NOISE")


def isa_density_ratio(h_m: float) -> float:
    """rho(h)/rho(0) in the ISA troposphere (lapse 6.5 K/km, T0 288.15 K)."""
    return (1.0 - 0.0065 * h_m / 288.15) ** (9.80665 * 0.0289644 / (8.31447 * 0.0065) - 1.0)


def hover_sensitivities(vehicle, trim) -> tuple[float, float]:
    """(dT/T per drho/rho, dT/T per du/u) of one rotor at hover, motor and rotor balanced.

    Steady rotor speed: G_m(u, Omega) = Q(rho, Omega) with G_m = ((u - Omega/K_V)/R - i0)/K_Q
    and Q ~ rho Omega^2, so with D = 1/(K_V R K_Q) + 2 Q_h/Omega_h:
        dOmega/Omega = -(Q_h/Omega_h)/D drho/rho + u_h/(R K_Q Omega_h D) du/u,
        dT/T = drho/rho + 2 dOmega/Omega  (T ~ rho Omega^2).
    """
    m = vehicle.motor
    omega = trim["omega_rad_s"][0]
    u = trim["voltage_V"][0]
    q_h = (trim["current_A"][0] - m.no_load_current_A) / m.kq_A_N_m        # = G_m at hover
    d = 1.0 / (m.kv_rad_s_V * m.resistance_ohm * m.kq_A_N_m) + 2.0 * q_h / omega
    k_rho = 1.0 - 2.0 * (q_h / omega) / d                                   # ~ 0.56
    k_u = 2.0 * u / (m.resistance_ohm * m.kq_A_N_m * omega * d)             # ~ 1.59
    return k_rho, k_u


def lockstep_hover(run_dir, policy, duration_s, z_m=-10.0, before=None, at_s=None,
                   seed=0, extra=()):
    """Run airborne at hover in lockstep; ``before(sim)`` runs with the plant held at at_s."""
    with SitlPlant(run_dir, seed=seed, initial_state=airborne(z_m),
                   plant_args=("--duration", duration_s, *extra)) as plant:
        r = Responder(plant.port, policy, system_id=plant.system_id)
        sim = SimClient(plant.control_port, target_system=plant.system_id)
        out = None
        try:
            if before is not None:
                r.run(at_s)
                out = before(sim)
            r.run_to_exit(plant)
        finally:
            r.close()
            sim.close()
        assert plant.wait(10) == 0, plant.output()
        return plant.truth(), out


def test_open_loop_hover_at_the_trim_voltages_stays_put(tmp_path, u_hover, hover_trim, vehicle):
    T = 3.0
    z0 = -10.0

    def noise_off(sim):
        return [sim.param_set(name, 0.0).param_value for name in NOISE_PARAMS]

    log, echoes = lockstep_hover(tmp_path, voltage_policy(u_hover), T, z0, noise_off, 0.0)
    assert echoes == [0.0] * len(NOISE_PARAMS)
    assert np.all(np.isfinite(log.view((np.float64, len(log.dtype.names)))))

    # --- the expected drift, from physics ---------------------------------------------
    # By symmetry (four equal rotors, level, still air, alternating spins) the trim is an
    # exact equilibrium: no horizontal force, no moment.  Open-loop hover is unstable, but
    # only the trim residual (max|xdot| ~ 3e-13) and round-off seed the unstable attitude
    # modes; even at an e-folding rate of 3/s they grow by e^9 ~ 1e4 in 3 s, to ~1e-9:
    # nowhere near the 1 mm / 0.01 deg bounds below.  What those bounds catch is any
    # asymmetry in the plant (a rotor misplaced, a spin sign or yaw torque wrong, a
    # lateral-flapping term that does not cancel between the CW and CCW pairs).
    #
    # Vertically two things break the balance, both small and both computable:
    # 1. The trim is for sea-level density; at 10 m the ISA density is 0.096 % lower, so
    #    at the same voltage each rotor gives k_rho = 0.56 of that less thrust (the rotor
    #    speeds up a little as its torque falls): a steady sink of g k_rho drho/rho.
    # 2. The commands are u_h / V_bus with V_bus from BATTERY_STATUS: 1 mV steps (+-0.5 mV)
    #    and 10 Hz, while the bus sags as the SoC falls, dV/dt = dV_oc/dSoC * I/(3600 C)
    #    (4.2 V per unit SoC near full, 7.7 A, 5 Ah: 1.8 mV/s, so <= 0.18 mV stale).  The
    #    applied voltage is off by at most eps_u = (0.5 mV + 0.18 mV)/12.46 V = 5.5e-5 and
    #    the thrust by k_u eps_u (k_u = 1.59).
    # Drift after T: 1/2 g (k_rho drho/rho +- k_u eps_u) T^2 = 24 mm +- 4 mm down; 30 %
    # margin on top for what the linearization leaves out (inflow change, the tiny motor
    # transient).
    g = vehicle.environment.gravity_m_s2
    k_rho, k_u = hover_sensitivities(vehicle, hover_trim)
    drho = 1.0 - isa_density_ratio(-z0)
    bat = vehicle.battery
    v_bus = log["v_bus_V"][0]
    current = log["p_bat_W"][0] / v_bus
    docv_dsoc = bat.cells * (bat.cell_ocv_V[-1] - bat.cell_ocv_V[-2]) / (
        bat.soc_table[-1] - bat.soc_table[-2])
    eps_u = (0.5e-3 + docv_dsoc * current / (3600 * bat.capacity_Ah) * 0.1) / v_bus
    sink_lo = 0.5 * g * (k_rho * drho - k_u * eps_u) * T ** 2 * 0.7
    sink_hi = 0.5 * g * (k_rho * drho + k_u * eps_u) * T ** 2 * 1.3
    assert 0.010 < sink_lo < sink_hi < 0.045                   # the derivation's numbers

    end = log[-1]
    assert log["t_s"][-1] == pytest.approx(T - 0.02)
    sink = end["p_d_m"] - z0
    assert sink_lo < sink < sink_hi
    assert np.all(np.abs(log["p_n_m"]) < 1e-3) and np.all(np.abs(log["p_e_m"]) < 1e-3)
    tilt = 2.0 * np.degrees(np.arcsin(np.minimum(1.0, np.hypot(log["q1"], log["q2"]))))
    assert np.all(tilt < 0.01)
    assert np.all(np.abs(log["w_z_rad_s"]) < 1e-6)
    # The applied voltages are the trim's to eps_u, although the bus sagged by ~5 mV.
    for j in range(1, 5):
        assert np.all(np.abs(log[f"u{j}_V"][1:] - u_hover[j - 1]) < 2 * eps_u * v_bus)
    assert log["v_bus_V"][0] - log["v_bus_V"][-1] > 0.002
    # ... and the SoC fell by the charge drawn: I T / (3600 C), +-10 %.
    used = log["soc"][0] - log["soc"][-1]
    assert used == pytest.approx(current * (T - 0.02) / (3600 * bat.capacity_Ah), rel=0.1)


def ground_run(run_dir, policy, duration_s):
    with SitlPlant(run_dir, plant_args=("--duration", duration_s)) as plant:
        r = Responder(plant.port, policy, system_id=plant.system_id)
        try:
            r.run_to_exit(plant)
        finally:
            r.close()
        assert plant.wait(10) == 0, plant.output()
        return plant.truth()


def steady_climb_rate(fraction_of_trim: float) -> float:
    """Climb rate (m/s) whose trim voltage is fraction x the hover trim's (bisection)."""
    from sitl.model import Model
    model = Model()
    u_h = model.trim_hover().voltage_V[0]
    lo, hi = 0.0, 4.0
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if model.trim_flight(0.0, mid).voltage_V[0] < fraction_of_trim * u_h:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_ten_percent_above_trim_lifts_off(tmp_path, u_hover):
    T = 2.5
    log = ground_run(tmp_path, voltage_policy([1.1 * u for u in u_hover]), T)
    z0 = log["p_d_m"][0]
    rise = z0 - log["p_d_m"]
    climb = -log["v_d_m_s"]
    # +10 % voltage: +16 % thrust at hover speed (k_u = 1.59), 1.6 m/s^2 net once the rotors
    # have spun up (0.12 s time constant); the climb inflow then eats the surplus and the
    # climb rate tends to the steady climb whose trim voltage is 1.1 u_h (~1.65 m/s).
    v_steady = steady_climb_rate(1.1)
    assert 1.4 < v_steady < 1.9
    assert rise[-1] > 1.0                                       # > 1 m in 2.5 s
    assert 0.6 * v_steady < climb[-1] < v_steady
    lifted = np.flatnonzero(log["f_ground_d_N"] == 0.0)
    assert lifted.size and log["t_s"][lifted[0]] < 1.0          # off the ground within 1 s
    assert np.all(np.diff(rise[lifted[0] + 1:]) > 0)            # and climbing from then on


def test_zero_commands_leave_it_resting(tmp_path, vehicle):
    T = 2.0
    log = ground_run(tmp_path, lambda t, latest: ([0.0] * 4, t >= 1.0), T)  # disarmed, then 0
    m, g = vehicle.body.mass_kg, vehicle.environment.gravity_m_s2
    gear = np.array(vehicle.ground.gear_points_b_m).reshape(-1, 3)
    z_rest = -(gear[:, 2].max() - m * g / (len(gear) * vehicle.ground.stiffness_N_m))
    p = np.column_stack([log["p_n_m"], log["p_e_m"], log["p_d_m"]])
    assert abs(p[0, 2] - z_rest) < 1e-6                          # placed at the rest height
    assert np.all(np.abs(p - p[0]) < 1e-3)                       # unchanged within 1 mm
    assert np.all(log["p_d_m"] <= z_rest + 1e-3)                 # never sinks into the ground
    # no bounce: the ground carries the whole weight in every row, the rotors stay still
    assert np.allclose(log["f_ground_d_N"], -m * g, rtol=1e-3)
    assert np.all(log["omega1_rad_s"] == 0.0) and np.all(log["u1_V"] == 0.0)


def test_wind_from_north_pushes_the_hovering_vehicle_south(tmp_path, u_hover, vehicle):
    T, t_on = 1.0, 0.5
    policy = constant_policy([u / 12.46 for u in u_hover])

    def wind(sim):
        return sim.param_set("SIM_WIND_DIR", 0.0).param_value, \
            sim.param_set("SIM_WIND_SPD", 5.0).param_value

    calm, _ = lockstep_hover(tmp_path / "calm", policy, T)
    windy, echoes = lockstep_hover(tmp_path / "windy", policy, T, before=wind, at_s=t_on)
    assert echoes == (0.0, 5.0)
    t = windy["t_s"]
    before = t <= t_on + 1e-9
    # identical until the change, then the air moves south at 5 m/s (wind "from" north)
    assert windy[before].tobytes() == calm[before].tobytes()
    assert np.all(windy["wind_n_m_s"][~before] == -5.0)
    assert np.all(windy["wind_e_m_s"] == 0.0) and np.all(windy["wind_d_m_s"] == 0.0)

    dv_n = windy["v_n_m_s"] - calm["v_n_m_s"]
    dv_e = windy["v_e_m_s"] - calm["v_e_m_s"]
    # Body drag alone in a 5 m/s headwind: rho CdA_x V^2 / (2 m) = 0.46 m/s^2 southward.
    # The rotors add as much again or more in the same direction: edgewise flow blows the
    # disks back (longitudinal flapping, ~2 deg here, tilting the thrust south), plus
    # their H-force.  So the first 0.1 s must decelerate between 1x and 4x drag alone.
    m = vehicle.body.mass_kg
    a_drag = 1.225 * vehicle.body.drag_area_m2[0] * 5.0 ** 2 / (2 * m)
    k = int(np.flatnonzero(t >= t_on + 0.1 - 1e-9)[0])
    a_first = dv_n[k] / (t[k] - t_on)
    assert -4.0 * a_drag < a_first < -1.0 * a_drag
    assert np.all(dv_n[~before][1:] < 0.0)                       # south, all along
    assert np.all(np.abs(dv_e) <= 0.05 * np.abs(dv_n) + 1e-9)   # and not sideways
    # The blow-back also pitches the nose up (away from the wind), q2 > 0 in FRD.
    assert windy["q2"][-1] > 0.01 and abs(calm["q2"][-1]) < 1e-6
