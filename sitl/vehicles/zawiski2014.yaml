# The quadrotor of Zawiski & Blachuta (2014), "Modelling and optimal control system
# design for quadrotor platform - an extended approach", Bull. Pol. Ac.: Tech. 62(3).
#
# Table 1 of the paper gives mass, inertia, arm, rotor radius, hub height and the
# motor constants.  Everything marked [A] is an assumption the paper does not give
# (blade geometry, inertias, flapping hinge, drag, ESC, battery, sensors): identify
# it on a real propeller before trusting the numbers.  Units are in the key names;
# SI throughout.  Copy this file to make another vehicle; every key is checked.
name: zawiski2014

model:
  variant: extended          # extended | no_gyro | simple_thrust (paper Fig. 14)
  configuration: "+"         # "+" (paper) or "x"
  lateral_flapping: true     # keep the direct b1s term (false: paper-literal)

body:
  mass_kg: 1.0                             # Table 1
  inertia_kg_m2: [0.0175, 0.0175, 0.0300]  # Table 1, whole vehicle with rotors frozen
  arm_length_m: 0.30                       # Table 1
  hub_height_m: 0.03                       # Table 1; hubs above the CoM [A]
  drag_area_m2: [0.03, 0.03, 0.06]         # [A]

rotor:
  radius_m: 0.15                  # Table 1
  blades: 2                       # [A]
  chord_m: 0.025                  # [A] solidity 0.1061
  lift_slope_per_rad: 5.7         # [A]
  profile_drag_coeff: 0.020       # [A] Re ~ 6e4
  pitch_075_rad: 0.20             # [A] aerodynamic, from zero lift
  twist_rad: -0.20                # [A] so theta_0 = 0.35 rad
  induced_power_factor: 1.15      # [A] kappa
  k_mu: 4.65                      # [A]
  spin_inertia_kg_m2: 6.0e-5      # [A] 12-inch propeller plus motor bell
  blade_flap_inertia_kg_m2: 2.5e-5  # [A] uniform 3.3 g blade, Lock number 3.53
  hinge_offset_ratio: 0.05        # [A] e/R
  omega_min_rad_s: 20.0           # [N]

motor:
  kv_rad_s_V: 115.0               # Table 1
  kq_A_N_m: 120.0                 # Table 1
  resistance_ohm: 0.26            # Table 1
  no_load_current_A: 0.35         # Table 1
  friction_fade_rad_s: 10.0       # [A]

esc:
  current_limit_A: 30.0           # [A]
  regenerative: false             # [A]
  efficiency: 0.95                # [A]

battery:                          # [A] 3S LiPo
  cells: 3
  capacity_Ah: 5.0
  resistance_ohm: 0.018
  soc_table:  [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  cell_ocv_V: [3.27, 3.61, 3.69, 3.74, 3.77, 3.79, 3.82, 3.87, 3.92, 3.97, 4.06, 4.20]
  initial_soc: 1.0

ground:                           # [A] docs/model.md §9
  gear_points_b_m: [ 0.15,  0.15, 0.10,
                     0.15, -0.15, 0.10,
                    -0.15,  0.15, 0.10,
                    -0.15, -0.15, 0.10]
  # [A] hubs and top of the body: what meets the ground when the vehicle lands
  # tilted or inverted (motors off, tumbling); the gear alone would let it sink
  hull_points_b_m: [ 0.30,  0.0, -0.03,
                     0.0,  0.30, -0.03,
                    -0.30,  0.0, -0.03,
                     0.0, -0.30, -0.03,
                     0.0,  0.0, -0.08]
  stiffness_N_m: 3.1e+5
  damping_N_s_m: 550.0
  friction_coeff: 0.5
  substeps: 10

environment:
  gravity_m_s2: 9.81

sensors:                          # [A] MEMS flight-controller class, docs/model.md §9
  imu:
    accel_noise_density: 2.0e-3   # m/s^2/sqrt(Hz)
    accel_bias_walk: 3.0e-3       # m/s^3/sqrt(Hz)
    accel_initial_bias: 0.05      # m/s^2
    accel_resolution: 1.0e-3      # m/s^2
    accel_range: 156.9            # m/s^2 (16 g)
    gyro_noise_density: 1.0e-4    # rad/s/sqrt(Hz)
    gyro_bias_walk: 4.0e-5        # rad/s^2/sqrt(Hz)
    gyro_initial_bias: 0.003      # rad/s
    gyro_resolution: 1.0e-4       # rad/s
    gyro_range: 34.9              # rad/s (2000 deg/s)
  magnetometer:
    field_G: 0.5
    inclination_deg: 60.0
    declination_deg: 0.0
    noise_G: 0.005
    resolution_G: 1.0e-4
    rate_hz: 50.0
  barometer:
    noise_Pa: 1.5
    drift_walk_Pa: 0.1            # Pa/sqrt(s)
    resolution_Pa: 0.01
    rate_hz: 50.0
  gps:
    rate_hz: 10.0
    horizontal_noise_m: 0.3
    vertical_noise_m: 0.5
    velocity_noise_m_s: 0.05
    horizontal_wander_m: 0.5
    vertical_wander_m: 1.0
    wander_time_s: 60.0
    latency_s: 0.1
    satellites: 10
  rotor_speed:
    noise_fraction: 0.01
