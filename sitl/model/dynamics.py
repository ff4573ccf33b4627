"""Equations of motion of the extended quadrotor and the fixed-step integrator.

Simulator state (18, docs/model.md §2)::

    x = [p_ned (3), v_ned (3), q_ned_b (4), w_b (3), Omega_1..4 (4), soc]

Rigid body with rotor angular momentum, in the form that eliminates Ω̇
between the total-momentum balance (E1) and the exact spin equation (E2)::

    J_B ẇ  = Σ_j [r_j × F_j + M_hub,j] - Σ_j s_j G_m,j k3 - w × H + M_dist
    Ω̇_j    = (G_m,j - Q_j)/I_w - s_j ẇ_z,   J_B = J - 4 I_w k3 k3ᵀ,
    H      = J w + I_w Σ_j s_j Ω_j k3

    m v̇ = m g e3 + R_ned_b (Σ_j F_j + D_b) + F_dist + F_ground

The environment of a step is a flat float array (layout ``ENV_*`` below) so
the whole step runs as one compiled kernel: wind, air density, bus voltage,
disturbances, ground height and per-motor health are inputs, not globals.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .frames import dcm_from_quat, dcm_from_quat_unit
from .powertrain import bus_voltage, motor
from .rotor import rotor_loads, rotor_loads_simple
from .vehicle import resolve_terms

# --- state layout -------------------------------------------------------------------
X_P, X_V, X_Q, X_W, X_OMEGA, X_SOC = 0, 3, 6, 10, 13, 17
N_STATE = 18

# --- environment layout ---------------------------------------------------------------
ENV_WIND = 0          # wind, NED (3), m/s
ENV_RHO = 3           # air density, kg/m^3
ENV_VBUS = 4          # bus voltage, V (written by step when the battery is on)
ENV_BATTERY_ON = 5    # 1: bus voltage from the battery model; 0: held at ENV_VBUS
ENV_FDIST = 6         # disturbance force, NED (3), N
ENV_MDIST = 9         # disturbance moment, body (3), N m
ENV_GROUND_Z = 12     # ground plane, NED down coordinate, m
ENV_MOTOR_SCALE = 13  # per-motor health (4): 1 healthy, 0 failed (scales the applied voltage)
N_ENV = 17

# --- auxiliary outputs of a derivative evaluation ---------------------------------------
AUX_THRUST = 0        # per rotor (4), N
AUX_TORQUE = 4        # aerodynamic torque per rotor (4), N m
AUX_CURRENT = 8       # motor current (4), A
AUX_VMOTOR = 12       # applied motor voltage (4), V
AUX_GMOTOR = 16       # motor torque (4), N m
AUX_VI = 20           # induced velocity (4), m/s
AUX_PBAT = 24         # battery power, W
AUX_SPECIFIC_FORCE = 25   # accelerometer truth f_b = R_bᵀ(v̇ - g e3), body (3), m/s^2
AUX_GROUND_FORCE = 28     # total ground reaction, NED (3), N
AUX_CONTACT = 31      # number of gear points in contact
N_AUX = 32

VARIANT_CODES = {"extended": 0, "no_gyro": 1, "simple_thrust": 2}


class Constants(NamedTuple):
    """Everything the compiled kernels need, derived once from a Vehicle."""
    variant: int               # the preset's code (VARIANT_CODES), for reference only
    # Model terms (sitl.model.vehicle.ModelTerms); body drag and battery sag are off
    # through cdA = 0 and R_bat = 0.
    rotor_momentum: bool
    quadratic_thrust: bool
    flapping: bool
    h_force: bool
    ground_contact: bool
    mass: float
    g: float
    Jxx: float
    Jyy: float
    Jzz: float
    I_w: float
    rotor_pos: np.ndarray   # (4, 3) hub positions, body, m
    spin: np.ndarray        # (4,) s_j
    cdA_x: float
    cdA_y: float
    cdA_z: float
    R: float
    disk_area: float
    sigma: float
    lift_slope: float
    cd0: float
    theta0: float
    theta_tw: float
    kappa: float
    k_mu: float
    gamma: float
    nu2: float
    delta_e: float
    rate_flap: float           # 16/(γ (1 - e/R)^2)
    k_beta_per_omega2: float   # (3/4) N_b (e/R) I_b
    omega_min: float
    lateral_flapping: bool
    k_T: float
    k_Q: float
    K_V: float
    K_Q: float
    R_m: float
    i0: float
    friction_fade: float
    I_max: float
    regenerative: bool
    eta_esc: float
    cells: float
    capacity_Ah: float
    R_bat: float
    soc_table: np.ndarray
    ocv_table: np.ndarray
    # Contact points, body, m: the landing gear (the first n_gear rows) then the hull
    # (hubs, top).  One array, not two: every array in this tuple costs a reference-count
    # update on each kernel call (about 0.3 µs per step for a second array).
    contact_b: np.ndarray
    n_gear: int
    k_ground: float
    c_ground: float
    mu_ground: float
    substeps: int
    # docs/model.md §7 "aero off": no rotor loads (F_j, M_hub,j, Q_j) and no body drag D_b;
    # the motors still act.  Only for the invariant checks: set it with
    # ``c._replace(aero_off=True)``.
    aero_off: bool = False
    # Form of the quaternion-to-matrix formula: 0 the homogeneous (w² + x² - y² - z², ...)
    # form, 1 the 1 - 2(y² + z²) form.  Equal for a unit q up to round-off; only for the
    # check that a trajectory does not depend on it (docs/model.md §7.17).
    dcm_form: int = 0
    # Rotor thrust solves to round-off from a fixed start, ignoring the warm start
    # (docs/model.md §8 linearization): ``c._replace(exact_solve=True)``.
    exact_solve: bool = False

    @property
    def gear(self) -> np.ndarray:
        """(n, 3) landing-gear points, body, m."""
        return self.contact_b[:self.n_gear]

    @property
    def hull(self) -> np.ndarray:
        """(k, 3) airframe contact points (hubs, top), body, m."""
        return self.contact_b[self.n_gear:]


def rotor_positions(arm: float, hub_height: float, configuration: str) -> np.ndarray:
    """Hub positions r_j in body axes (docs/model.md §1); exact zeros in '+' [N]."""
    if configuration == "+":
        xy = [(arm, 0.0), (0.0, arm), (-arm, 0.0), (0.0, -arm)]
    else:
        d = arm * math.sqrt(0.5)
        xy = [(d, d), (-d, d), (-d, -d), (d, -d)]
    return np.array([[x, y, -hub_height] for x, y in xy])


SPIN = np.array([-1.0, 1.0, -1.0, 1.0])   # rotors 1, 3 counter-clockwise seen from above


def build_constants(vehicle, variant: str | None = None, k_T: float = 0.0,
                    k_Q: float = 0.0, terms=None) -> Constants:
    """Derive the kernel constants of ``vehicle``.

    ``terms`` (a :class:`~sitl.model.vehicle.ModelTerms`) are the model terms in force;
    by default those of the preset ``variant`` (or the vehicle file's) with the file's
    switches.  k_T and k_Q are the quadratic thrust model's coefficients.
    """
    b, r, m, e, bat, gr = (vehicle.body, vehicle.rotor, vehicle.motor, vehicle.esc,
                           vehicle.battery, vehicle.ground)
    variant = variant or vehicle.model.variant
    if terms is None:
        terms = resolve_terms(vehicle.model, variant, vehicle.source)
    drag = 1.0 if terms.body_drag else 0.0
    rho0 = 1.225
    e_R = r.hinge_offset_ratio
    sigma = r.blades * r.chord_m / (math.pi * r.radius_m)
    gamma = rho0 * r.lift_slope_per_rad * r.chord_m * r.radius_m ** 4 / r.blade_flap_inertia_kg_m2
    theta0 = r.pitch_075_rad - 0.75 * r.twist_rad
    return Constants(
        variant=VARIANT_CODES[variant],
        rotor_momentum=terms.rotor_momentum, quadratic_thrust=terms.thrust_model == "quadratic",
        flapping=terms.flapping, h_force=terms.h_force, ground_contact=terms.ground_contact,
        mass=b.mass_kg, g=vehicle.environment.gravity_m_s2,
        Jxx=b.inertia_kg_m2[0], Jyy=b.inertia_kg_m2[1], Jzz=b.inertia_kg_m2[2],
        I_w=r.spin_inertia_kg_m2,
        rotor_pos=rotor_positions(b.arm_length_m, b.hub_height_m, vehicle.model.configuration),
        spin=SPIN.copy(),
        cdA_x=drag * b.drag_area_m2[0], cdA_y=drag * b.drag_area_m2[1],
        cdA_z=drag * b.drag_area_m2[2],
        R=r.radius_m, disk_area=math.pi * r.radius_m ** 2, sigma=sigma,
        lift_slope=r.lift_slope_per_rad, cd0=r.profile_drag_coeff,
        theta0=theta0, theta_tw=r.twist_rad, kappa=r.induced_power_factor, k_mu=r.k_mu,
        gamma=gamma, nu2=1.0 + 1.5 * e_R / (1.0 - e_R),
        delta_e=12.0 * e_R / (gamma * (1.0 - e_R) ** 3),
        rate_flap=16.0 / (gamma * (1.0 - e_R) ** 2),
        k_beta_per_omega2=0.75 * r.blades * e_R * r.blade_flap_inertia_kg_m2,
        omega_min=r.omega_min_rad_s, lateral_flapping=vehicle.model.lateral_flapping,
        k_T=k_T, k_Q=k_Q,
        K_V=m.kv_rad_s_V, K_Q=m.kq_A_N_m, R_m=m.resistance_ohm, i0=m.no_load_current_A,
        friction_fade=m.friction_fade_rad_s,
        I_max=e.current_limit_A, regenerative=e.regenerative, eta_esc=e.efficiency,
        cells=float(bat.cells), capacity_Ah=bat.capacity_Ah,
        R_bat=bat.resistance_ohm if terms.battery_sag else 0.0,
        soc_table=np.array(bat.soc_table, dtype=float),
        ocv_table=np.array(bat.cell_ocv_V, dtype=float),
        contact_b=np.vstack([np.array(gr.gear_points_b_m, dtype=float).reshape(-1, 3),
                             np.array(gr.hull_points_b_m, dtype=float).reshape(-1, 3)]),
        n_gear=len(gr.gear_points_b_m) // 3,
        k_ground=gr.stiffness_N_m, c_ground=gr.damping_N_s_m, mu_ground=gr.friction_coeff,
        substeps=gr.substeps,
    )


def default_env(v_bus: float = 12.6, rho: float = 1.225, battery_on: bool = False,
                ground_z: float = math.inf) -> np.ndarray:
    """An environment array: still air, no disturbance, healthy motors."""
    env = np.zeros(N_ENV)
    env[ENV_RHO] = rho
    env[ENV_VBUS] = v_bus
    env[ENV_BATTERY_ON] = 1.0 if battery_on else 0.0
    env[ENV_GROUND_Z] = ground_z
    env[ENV_MOTOR_SCALE:ENV_MOTOR_SCALE + 4] = 1.0
    return env


@njit(cache=True)
def _ground_contact(c, x, R, ground_z, out_f, out_m):
    """Spring-damper contact points with regularised Coulomb friction (docs/model.md §9).

    The landing gear and the airframe's hull points (hubs, top: what meets the
    ground when the vehicle is tilted or inverted) share one contact law.  Adds
    the NED force to out_f and the body moment to out_m; returns the number of
    points in contact.
    """
    n = 0
    points = c.contact_b
    p, qv, rv = x[X_W], x[X_W + 1], x[X_W + 2]
    for k in range(points.shape[0]):
        cx, cy, cz = points[k, 0], points[k, 1], points[k, 2]
        depth = x[X_P + 2] + R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * cz - ground_z
        if depth <= 0.0:
            continue
        # leg velocity v + R (w × c)
        wx = qv * cz - rv * cy
        wy = rv * cx - p * cz
        wz = p * cy - qv * cx
        vkx = x[X_V] + R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz
        vky = x[X_V + 1] + R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz
        vkz = x[X_V + 2] + R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz
        f_n = c.k_ground * depth + c.c_ground * vkz
        if f_n <= 0.0:                             # the ground never pulls
            continue
        n += 1
        vt = max(math.sqrt(vkx * vkx + vky * vky), 0.01)
        fx = -c.mu_ground * f_n * vkx / vt
        fy = -c.mu_ground * f_n * vky / vt
        fz = -f_n
        out_f[0] += fx
        out_f[1] += fy
        out_f[2] += fz
        # moment c × (R_bᵀ f), body axes
        bx = R[0, 0] * fx + R[1, 0] * fy + R[2, 0] * fz
        by = R[0, 1] * fx + R[1, 1] * fy + R[2, 1] * fz
        bz = R[0, 2] * fx + R[1, 2] * fy + R[2, 2] * fz
        out_m[0] += cy * bz - cz * by
        out_m[1] += cz * bx - cx * bz
        out_m[2] += cx * by - cy * bx
    return n


@njit(cache=True)
def derivative(x, u, c, env, warm, aux, record):
    """ẋ of the simulator state for commanded motor voltages u (V).

    ``warm`` (4) holds the thrust solve's warm starts and is updated; when
    ``record`` is true the per-rotor loads, motor signals, battery power and
    accelerometer truth are written to ``aux``.
    """
    dx = np.zeros(N_STATE)
    q0, q1, q2, q3 = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    if c.dcm_form == 1:
        R = dcm_from_quat_unit(q0, q1, q2, q3)
    else:
        R = dcm_from_quat(q0, q1, q2, q3)
    p, qr, r = x[X_W], x[X_W + 1], x[X_W + 2]
    rho = env[ENV_RHO]
    v_bus = env[ENV_VBUS]

    # Air-relative velocity in body axes: R_bᵀ (v - w).
    ax = x[X_V] - env[ENV_WIND]
    ay = x[X_V + 1] - env[ENV_WIND + 1]
    az = x[X_V + 2] - env[ENV_WIND + 2]
    vbx = R[0, 0] * ax + R[1, 0] * ay + R[2, 0] * az
    vby = R[0, 1] * ax + R[1, 1] * ay + R[2, 1] * az
    vbz = R[0, 2] * ax + R[1, 2] * ay + R[2, 2] * az

    # Body drag, centre of pressure at the CoM [P].
    speed = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)
    rho_drag = 0.0 if c.aero_off else rho
    fx = -0.5 * rho_drag * c.cdA_x * speed * vbx
    fy = -0.5 * rho_drag * c.cdA_y * speed * vby
    fz = -0.5 * rho_drag * c.cdA_z * speed * vbz
    mx = 0.0
    my = 0.0
    mz = 0.0

    omega_sum = 0.0            # Σ s_j Ω_j
    reaction_z = 0.0           # -Σ s_j G_m,j (rotor momentum) or -Σ s_j Q_j (without)
    p_bat = 0.0
    G = np.empty(4)
    Qa = np.empty(4)
    for j in range(4):
        s = c.spin[j]
        omega = x[X_OMEGA + j]
        rx, ry, rz = c.rotor_pos[j, 0], c.rotor_pos[j, 1], c.rotor_pos[j, 2]
        if c.aero_off:                             # §7 invariant checks: motors only
            Fx, Fy, Fz, Mx, My, Mz, Qj, Tj, vij = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        elif c.quadratic_thrust:
            Fx, Fy, Fz, Mx, My, Mz, Qj, Tj, vij, Ts = rotor_loads_simple(c, omega)
        else:
            # hub velocity relative to the air, with w × r_j (each rotor's own rate damping)
            hx = vbx + qr * rz - r * ry
            hy = vby + r * rx - p * rz
            hz = vbz + p * ry - qr * rx
            Fx, Fy, Fz, Mx, My, Mz, Qj, Tj, vij, Ts = rotor_loads(
                c, s, hx, hy, hz, p, qr, r, omega, rho, warm[j])
            warm[j] = Ts
        fx += Fx
        fy += Fy
        fz += Fz
        mx += ry * Fz - rz * Fy + Mx
        my += rz * Fx - rx * Fz + My
        mz += rx * Fy - ry * Fx + Mz
        Gj, ij, vmj = motor(c, u[j] * env[ENV_MOTOR_SCALE + j], omega, v_bus)
        G[j] = Gj
        Qa[j] = Qj
        omega_sum += s * omega
        if c.rotor_momentum:
            reaction_z -= s * Gj
        else:
            reaction_z -= s * Qj
        p_bat += vmj * ij / c.eta_esc
        if record:
            aux[AUX_THRUST + j] = Tj
            aux[AUX_TORQUE + j] = Qj
            aux[AUX_CURRENT + j] = ij
            aux[AUX_VMOTOR + j] = vmj
            aux[AUX_GMOTOR + j] = Gj
            aux[AUX_VI + j] = vij

    # Ground reaction (NED force, body moment).
    f_ground = np.zeros(3)
    m_ground = np.zeros(3)
    n_contact = 0
    if c.ground_contact and x[X_P + 2] > env[ENV_GROUND_Z] - 1.0:
        n_contact = _ground_contact(c, x, R, env[ENV_GROUND_Z], f_ground, m_ground)

    # Translational motion, NED.
    inv_m = 1.0 / c.mass
    acc_x = (R[0, 0] * fx + R[0, 1] * fy + R[0, 2] * fz + env[ENV_FDIST] + f_ground[0]) * inv_m
    acc_y = (R[1, 0] * fx + R[1, 1] * fy + R[1, 2] * fz + env[ENV_FDIST + 1]
             + f_ground[1]) * inv_m
    acc_z = (R[2, 0] * fx + R[2, 1] * fy + R[2, 2] * fz + env[ENV_FDIST + 2]
             + f_ground[2]) * inv_m
    dx[X_P] = x[X_V]
    dx[X_P + 1] = x[X_V + 1]
    dx[X_P + 2] = x[X_V + 2]
    dx[X_V] = acc_x
    dx[X_V + 1] = acc_y
    dx[X_V + 2] = acc_z + c.g

    # Attitude: q̇ = ½ q ⊗ (0, w).
    dx[X_Q] = 0.5 * (-q1 * p - q2 * qr - q3 * r)
    dx[X_Q + 1] = 0.5 * (q0 * p + q2 * r - q3 * qr)
    dx[X_Q + 2] = 0.5 * (q0 * qr - q1 * r + q3 * p)
    dx[X_Q + 3] = 0.5 * (q0 * r + q1 * qr - q2 * p)

    # Rotational motion.
    tx = mx + env[ENV_MDIST] + m_ground[0]
    ty = my + env[ENV_MDIST + 1] + m_ground[1]
    tz = mz + reaction_z + env[ENV_MDIST + 2] + m_ground[2]
    if c.rotor_momentum:
        h_rot = c.I_w * omega_sum
        Jzz_B = c.Jzz - 4.0 * c.I_w
    else:                                          # rotor momentum off: h_rot = 0
        h_rot = 0.0
        Jzz_B = c.Jzz
    Hx = c.Jxx * p
    Hy = c.Jyy * qr
    Hz = c.Jzz * r + h_rot
    dp = (tx - (qr * Hz - r * Hy)) / c.Jxx
    dq = (ty - (r * Hx - p * Hz)) / c.Jyy
    dr = (tz - (p * Hy - qr * Hx)) / Jzz_B
    dx[X_W] = dp
    dx[X_W + 1] = dq
    dx[X_W + 2] = dr

    # Rotor spin: (E2) exact with rotor momentum, I_w Ω̇ = G - Q without.
    for j in range(4):
        d_om = (G[j] - Qa[j]) / c.I_w
        if c.rotor_momentum:
            d_om -= c.spin[j] * dr
        if x[X_OMEGA + j] <= 0.0 and d_om < 0.0:   # no reverse spin [N]
            d_om = 0.0
        dx[X_OMEGA + j] = d_om

    if env[ENV_BATTERY_ON] > 0.0:
        dx[X_SOC] = -p_bat / (v_bus * 3600.0 * c.capacity_Ah)

    if record:
        aux[AUX_PBAT] = p_bat
        sx = acc_x
        sy = acc_y
        sz = acc_z
        aux[AUX_SPECIFIC_FORCE] = R[0, 0] * sx + R[1, 0] * sy + R[2, 0] * sz
        aux[AUX_SPECIFIC_FORCE + 1] = R[0, 1] * sx + R[1, 1] * sy + R[2, 1] * sz
        aux[AUX_SPECIFIC_FORCE + 2] = R[0, 2] * sx + R[1, 2] * sy + R[2, 2] * sz
        aux[AUX_GROUND_FORCE] = f_ground[0]
        aux[AUX_GROUND_FORCE + 1] = f_ground[1]
        aux[AUX_GROUND_FORCE + 2] = f_ground[2]
        aux[AUX_CONTACT] = n_contact
    return dx


@njit(cache=True)
def _normalise(x):
    n = math.sqrt(x[X_Q] ** 2 + x[X_Q + 1] ** 2 + x[X_Q + 2] ** 2 + x[X_Q + 3] ** 2)
    for k in range(4):
        x[X_Q + k] /= n
    for j in range(4):
        if x[X_OMEGA + j] < 0.0:
            x[X_OMEGA + j] = 0.0
    if x[X_SOC] < 0.0:
        x[X_SOC] = 0.0


@njit(cache=True)
def rk4(x, u, c, env, warm, aux, h, record):
    """One classic RK4 step of length h; renormalises q and clamps Ω >= 0."""
    k1 = derivative(x, u, c, env, warm, aux, record)
    k2 = derivative(x + 0.5 * h * k1, u, c, env, warm, aux, False)
    k3 = derivative(x + 0.5 * h * k2, u, c, env, warm, aux, False)
    k4 = derivative(x + h * k3, u, c, env, warm, aux, False)
    xn = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    _normalise(xn)
    return xn


@njit(cache=True)
def _near_ground(c, x, env, dt):
    """True when a gear point may touch the ground within this step."""
    if not c.ground_contact:
        return False
    R = dcm_from_quat(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3])
    lowest = -1e300
    pts = c.contact_b
    for k in range(pts.shape[0]):
        zk = x[X_P + 2] + R[2, 0] * pts[k, 0] + R[2, 1] * pts[k, 1] + R[2, 2] * pts[k, 2]
        if zk > lowest:
            lowest = zk
    margin = 0.01 + 2.0 * abs(x[X_V + 2]) * dt
    return lowest > env[ENV_GROUND_Z] - margin


@njit(cache=True)
def step(x, u, c, env, warm, aux, dt):
    """Advance the plant by dt with inputs held (zero-order hold).

    The bus voltage for the step comes from the battery with the previous
    step's power (no algebraic loop, docs/model.md §5) and is written to
    env[ENV_VBUS]; while a gear point is near the ground the step is split in
    ``c.substeps`` RK4 substeps (the contact is stiff).  Outputs of the
    step's first evaluation land in ``aux``.
    """
    if env[ENV_BATTERY_ON] > 0.0:
        env[ENV_VBUS] = bus_voltage(c, x[X_SOC], aux[AUX_PBAT])
    n = c.substeps if _near_ground(c, x, env, dt) else 1
    h = dt / n
    xn = x
    for k in range(n):
        xn = rk4(xn, u, c, env, warm, aux, h, k == 0)
    return xn


@njit(cache=True)
def advance(x, u, c, env, warm, aux, dt, n_steps):
    """n_steps steps with the input held, then ``aux`` refreshed for the final state.

    One plant frame in one call: each call from Python unboxes ``c`` (a tuple of
    arrays), which costs about as much as a step.
    """
    for _ in range(n_steps):
        x = step(x, u, c, env, warm, aux, dt)
    derivative(x, u, c, env, warm, aux, True)
    return x


@njit(cache=True)
def run_open_loop(x, u, c, env, warm, aux, dt, n_steps):
    """n_steps fixed steps with constant input; returns the final state (benchmarks, tests)."""
    for _ in range(n_steps):
        x = step(x, u, c, env, warm, aux, dt)
    return x
