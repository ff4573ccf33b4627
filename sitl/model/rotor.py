"""Rotor aerodynamics and blade flapping, one rotor at a time (docs/model.md §3, §4).

Blade-element thrust with uniform inflow is solved jointly with momentum
theory in every flight phase: climb, hover, the vortex ring state (the
paper's Eq. (20) made continuous), windmill brake, forward flight (Glauert,
Eq. (21)) and a smooth VRS/forward-flight blend.  Torque comes from induced
plus profile power, the in-plane H force from BET in shaft axes, and the
quasi-steady first-harmonic flapping tilts the thrust and loads the hub
through the hinge spring (Eqs. (23)-(26)).

All functions here are scalar numba kernels: they run 16 times per 1 kHz
physics step.  Vectors are in body axes (FRD) with the shaft along k3.
"""

from __future__ import annotations

import math

from numba import njit

# Eq. (20): Leishman's VRS polynomial; kappa is its own constant, not the vehicle's.
VRS_KAPPA = 1.15
VRS_C1, VRS_C2, VRS_C3, VRS_C4 = -1.125, -1.372, -1.718, -0.655
_P_MINUS_2 = VRS_KAPPA + VRS_C1 * -2 + VRS_C2 * 4 + VRS_C3 * -8 + VRS_C4 * 16
VRS_LINEAR = _P_MINUS_2 / VRS_KAPPA - 1.0          # 0.022609: closes the gap at z = -2
BLEND_SA = 1.0 / (2.0 * math.sqrt(2.0))             # below it the Glauert root may not be unique
BLEND_SB = 1.0

# docs/model.md §4.5 [N]: where the quasi-steady small-angle flapping theory ends.
# Term (a) has a pole at μ = √2, which a rotor held at Ω_min (tip speed 3 m/s) meets
# in 4.24 m/s of in-plane air; the tilt bound is 20°.  Inside the paper's envelope
# neither is reached (μ = 0.22 at 12 m/s, |t| <= 0.15).
MU_FLAP_MAX = 0.5
TILT_MAX = 0.35

SOLVER_MAX_ITER = 100
# The thrust solve's secant steps converge in <= 8 iterations everywhere except
# next to the windmill branch's square-root point (z = -2, docs/model.md §3.3), where
# they crawl inside the bracket and ran out of SOLVER_MAX_ITER with |phi| up to
# 1e-3 (T off by 1.5e-5 N).  After this many steps the solve bisects, which
# meets the §3.6 bracket-width rule (1e-12 T0) within 40 more steps.
SECANT_MAX_ITER = 20
# Exact solves (linearization) stop at a bracket of this many ulp of T0: secant steps,
# then at most log2(1/(4 eps)) = 50 bisections, within SOLVER_MAX_ITER.
EXACT_WIDTH_ULPS = 4.0


@njit(cache=True)
def vrs_polynomial(z):
    """Eq. (20) as printed (normalised induced velocity in VRS); not used raw."""
    return VRS_KAPPA + z * (VRS_C1 + z * (VRS_C2 + z * (VRS_C3 + z * VRS_C4)))


@njit(cache=True)
def w_axial(z):
    """Normalised induced velocity v_i/v_h in axial flight, z = V_c/v_h (docs/model.md §3.3)."""
    if z >= 0.0:                                   # climb branch
        return -0.5 * z + math.sqrt(0.25 * z * z + 1.0)
    if z >= -2.0:                                  # VRS, normalised and closed at z = -2
        return vrs_polynomial(z) / VRS_KAPPA + 0.5 * z * VRS_LINEAR
    return -0.5 * z - math.sqrt(0.25 * z * z - 1.0)  # windmill brake


@njit(cache=True)
def w_glauert(x, z):
    """Root of w^2 (x^2 + (z+w)^2) = 1, Eq. (21) normalised (docs/model.md §3.6 step 5).

    Newton from the upper end of a guaranteed bracket, bisecting whenever a
    Newton step leaves it.
    """
    if z >= 0.0:
        hi = 1.0
    else:
        hi = -0.5 * z + math.sqrt(0.25 * z * z + 1.0)
    if x > 0.0 and 1.0 / x < hi:
        hi = 1.0 / x
    lo = 0.0
    w = hi
    x2 = x * x
    for _ in range(SOLVER_MAX_ITER):
        s = z + w
        q = x2 + s * s
        g = w * w * q - 1.0
        if g > 0.0:
            hi = w
        else:
            lo = w
        if abs(g) < 1e-15 or hi - lo < 1e-15:
            break
        dg = 2.0 * w * q + 2.0 * w * w * s
        if dg > 0.0:
            wn = w - g / dg
        else:
            wn = -1.0
        if not (lo < wn < hi):
            wn = 0.5 * (lo + hi)
        w = wn
    return w


@njit(cache=True)
def w_induced(x, z):
    """Normalised induced velocity over the whole (x, z) plane (docs/model.md §3.4).

    x = V_ip/v_h, z = V_c/v_h.  Pure Glauert in climb and in shallow descent,
    the axial curve at x = 0, a smoothstep blend in between.
    """
    if z >= 0.0:
        return w_glauert(x, z)
    t = (x / -z - BLEND_SA) / (BLEND_SB - BLEND_SA)
    if t <= 0.0:
        return w_axial(z)
    if t >= 1.0:
        return w_glauert(x, z)
    beta = t * t * (3.0 - 2.0 * t)
    return (1.0 - beta) * w_axial(z) + beta * w_glauert(x, z)


@njit(cache=True)
def induced_velocity(T, V_ip, V_c, rho, A):
    """Momentum-theory induced velocity v_i (m/s) for thrust T (N)."""
    if T <= 0.0:
        return 0.0
    v_h = math.sqrt(T / (2.0 * rho * A))
    return v_h * w_induced(V_ip / v_h, V_c / v_h)


@njit(cache=True)
def solve_thrust(T0, K, V_ip, V_c, rho, A, T_guess, exact=False):
    """Joint BET/momentum solve (docs/model.md §3.6): returns (T, v_i).

    BET thrust is linear in v_i: T_BET(v_i) = T0 - K v_i.  Find the root of
    phi(T) = T - T0 + K v_i(T) on the bracket [0, T0] (phi(0) = -T0 < 0,
    phi(T0) >= 0), by secant steps from the warm start, bisecting whenever a
    step leaves the bracket.

    ``exact`` (the design's linearization): ignore the warm start, start from
    T0/2 and iterate to round-off (phi = 0 or a bracket of a few ulp), so the
    result is a function of the arguments alone.  The simulator's stopping rule
    |phi| < 1e-12 max(1, T0) returns the warm start itself when it is within
    the tolerance, which loses thrust changes below it: a difference quotient
    then carries the warm state (2.4e-3 relative in one entry at 4 m/s).
    """
    if T0 <= 0.0:                                  # past zero thrust in fast climb [N]
        return T0, 0.0
    if exact:
        tol = 0.0
        width_tol = EXACT_WIDTH_ULPS * 2.220446049250313e-16 * T0
    else:
        tol = 1e-12 * max(1.0, T0)
        width_tol = 1e-12 * T0
    lo = 0.0
    hi = T0
    vi_hi = induced_velocity(T0, V_ip, V_c, rho, A)
    if K * vi_hi <= tol:
        return T0, vi_hi
    x0 = T_guess if (0.0 < T_guess < T0 and not exact) else 0.5 * T0
    vi0 = induced_velocity(x0, V_ip, V_c, rho, A)
    f0 = x0 - T0 + K * vi0
    # Stopping rule of docs/model.md §3.6 step 4, applied to the warm start too.  A
    # repeated evaluation at the same point starts on the root (|phi| ~ 1e-16);
    # without this test the first step lands on the bracket end, the loop bisects
    # away and comes back only to |phi| ~ tol: in the 5 m/s trim that moved T by
    # 2e-12 N and Omega_dot by 5e-10 rad/s^2 on a re-evaluation of the same state.
    if abs(f0) < tol:
        x1 = x0 - f0 / (1.0 + K * vi0 / (2.0 * x0))   # polish, keep only if better
        if 0.0 < x1 < T0 and x1 != x0:
            vi1 = induced_velocity(x1, V_ip, V_c, rho, A)
            if abs(x1 - T0 + K * vi1) < abs(f0):
                return x1, vi1
        return x0, vi0
    if f0 < 0.0:
        lo = x0
    else:
        hi = x0
    # First step: Newton with the hover slope d v_i/dT = v_i/(2T).
    x1 = x0 - f0 / (1.0 + K * vi0 / (2.0 * x0))
    vi = vi0
    for k in range(SOLVER_MAX_ITER):
        if k >= SECANT_MAX_ITER or not (lo < x1 < hi):
            x1 = 0.5 * (lo + hi)
        vi = induced_velocity(x1, V_ip, V_c, rho, A)
        f1 = x1 - T0 + K * vi
        if f1 < 0.0:
            lo = x1
        else:
            hi = x1
        if hi - lo < width_tol or f1 == 0.0:
            break
        if abs(f1) < tol:
            # Converged: one more secant step costs one Glauert root and takes the
            # residual from the tolerance to round-off (linearisation noise ~ tol/step).
            denom = f1 - f0
            if denom != 0.0:
                x2 = x1 - f1 * (x1 - x0) / denom
                if lo <= x2 <= hi:
                    vi2 = induced_velocity(x2, V_ip, V_c, rho, A)
                    if abs(x2 - T0 + K * vi2) < abs(f1):
                        return x2, vi2
            break
        denom = f1 - f0
        if denom != 0.0:
            x2 = x1 - f1 * (x1 - x0) / denom
        else:
            x2 = 0.5 * (lo + hi)
        x0, f0 = x1, f1
        x1 = x2
    return x1, vi


@njit(cache=True)
def rotor_loads(c, s, vx, vy, vz, p, q, r, omega, rho, T_guess):
    """Loads of one rotor of the extended model, body axes (docs/model.md §3-§4).

    Parameters
    ----------
    c : Constants
    s : spin sign of this rotor (-1: counter-clockwise seen from above)
    vx, vy, vz : hub velocity relative to the air, body axes (m/s)
    p, q, r : body rates ω_{b/i} (rad/s)
    omega : rotor speed Ω >= 0 (rad/s)
    rho : air density (kg/m^3)
    T_guess : warm start for the thrust solve (N)

    Returns
    -------
    (Fx, Fy, Fz, Mx, My, Mz, Q, T, v_i, T_solved) : rotor force and hub
    moment in body axes, aerodynamic torque opposing the spin (N m, negative
    when the air drives the rotor), thrust, induced velocity, and the thrust
    solved at the evaluation speed (the next warm start).
    """
    # Below omega_min evaluate at omega_min and scale the loads by (Ω/Ω_min)^2 [N].
    if omega < c.omega_min:
        om = c.omega_min
        scale = (omega / c.omega_min) ** 2
    else:
        om = omega
        scale = 1.0
    OR = om * c.R
    A = c.disk_area
    V_c = -vz                                      # along the thrust axis -k3
    V_ip2 = vx * vx + vy * vy
    V_ip = math.sqrt(V_ip2)

    # Eq. (19)/(22) joint solve with BET, docs/model.md §3.5-3.6.
    bet = 0.5 * rho * A * c.sigma * c.lift_slope
    T0 = bet * (c.theta0 * (OR * OR / 3.0 + 0.5 * V_ip2)
                + c.theta_tw * (0.25 * OR * OR + 0.25 * V_ip2) - 0.5 * OR * V_c)
    T, v_i = solve_thrust(T0, 0.5 * bet * OR, V_ip, V_c, rho, A, T_guess, c.exact_solve)

    lam = (V_c + v_i) / OR
    lam_i = v_i / OR
    # §3.8 in-plane H force (rotor drag), linear in v_ip.
    h_coef = -rho * A * OR * c.sigma * (0.25 * c.cd0 + 0.25 * c.lift_slope * lam
                                        * (c.theta0 + 0.5 * c.theta_tw))
    if not c.h_force:                              # switch: no H force, no H·v_ip work
        h_coef = 0.0
    Hx = h_coef * vx
    Hy = h_coef * vy
    # §3.7 torque from induced + profile power, less the H-force work.
    P = (T * (V_c + c.kappa * v_i)
         + rho * A * c.sigma * c.cd0 / 8.0 * (OR * OR * OR + c.k_mu * OR * V_ip2)
         + Hx * vx + Hy * vy)
    Q = P / om

    # §4.2 tip-path-plane tilt vector t (points where the disk is low).  The
    # small-angle formulas hold for μ <= MU_FLAP_MAX; beyond it (slow rotors in fast
    # in-plane air: motors off, windmilling, tumbling) terms (a), (b) and β0 see
    # μ_f = min(μ, MU_FLAP_MAX) along the same direction (docs/model.md §4.5) [N].
    mux = vx / OR
    muy = vy / OR
    mu2 = mux * mux + muy * muy
    if mu2 > MU_FLAP_MAX * MU_FLAP_MAX:
        shrink = MU_FLAP_MAX / math.sqrt(mu2)
        mux *= shrink
        muy *= shrink
        mu2 = MU_FLAP_MAX * MU_FLAP_MAX
    a_mu = 2.0 * (4.0 / 3.0 * c.theta0 + c.theta_tw - lam) / (1.0 - 0.5 * mu2)  # a1s/μ, Eq. (23)
    ta_x = -a_mu * mux                             # tilt back, away from the wind
    ta_y = -a_mu * muy
    beta0 = c.gamma / (8.0 * c.nu2) * (c.theta0 * (1.0 + mu2)
                                       + 0.8 * c.theta_tw * (1.0 + 5.0 * mu2 / 6.0)
                                       - 4.0 / 3.0 * lam)
    lam_p = max(lam, 0.0)
    b_mu = (4.0 / 3.0 * beta0 + lam_i / (math.sqrt(mu2 + lam_p * lam_p) + lam_p + 1e-3)) \
        / (1.0 + 0.5 * mu2)                        # b1s/μ with k_x/μ
    tb_x = s * b_mu * muy                          # toward the advancing side: -s (k3 × μ)
    tb_y = -s * b_mu * mux
    # Eq. (24): aerodynamic lag (16/γ ω × k3 / Ω) and gyroscopic precession (s ω_⊥/Ω).
    kr = c.rate_flap / om
    tc_x = kr * q + s * p / om
    tc_y = -kr * p + s * q / om
    de = c.delta_e
    if c.lateral_flapping:
        t0x = ta_x + tb_x + tc_x
        t0y = ta_y + tb_y + tc_y
        tx = t0x + s * de * t0y                    # t = t0 - s δe (k3 × t0)
        ty = t0y - s * de * t0x
    else:                                          # paper-literal: b only through δe
        t0x = ta_x + tc_x
        t0y = ta_y + tc_y
        tx = t0x + s * de * (t0y + tb_y)
        ty = t0y - s * de * (t0x + tb_x)
    # Tilt magnitude bound of docs/model.md §4.5 [N]: the rate terms grow as 1/Ω.
    t2 = tx * tx + ty * ty
    if t2 > TILT_MAX * TILT_MAX:
        shrink = TILT_MAX / math.sqrt(t2)
        tx *= shrink
        ty *= shrink

    if not c.flapping:                             # switch: thrust along -k3, no hub moment
        tx = 0.0
        ty = 0.0

    # Eqs. (25)-(26): thrust along the TPP normal, H, hub spring moment.
    inv_n = 1.0 / math.sqrt(1.0 + tx * tx + ty * ty)
    Fx = (T * tx * inv_n + Hx) * scale
    Fy = (T * ty * inv_n + Hy) * scale
    Fz = -T * inv_n * scale
    k_beta = c.k_beta_per_omega2 * om * om
    Mx = k_beta * ty * scale                       # k_β (t × k3)
    My = -k_beta * tx * scale
    return Fx, Fy, Fz, Mx, My, 0.0, Q * scale, T * scale, v_i, T


@njit(cache=True)
def rotor_loads_simple(c, omega):
    """simple_thrust variant: T = k_T Ω², Q = k_Q Ω², no flapping, no H force."""
    T = c.k_T * omega * omega
    return 0.0, 0.0, -T, 0.0, 0.0, 0.0, c.k_Q * omega * omega, T, 0.0, T
