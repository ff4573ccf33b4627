# A user's mission as a Monte Carlo: the triangle in triangle.plan (takeoff to 5 m, 20 m
# north, 20 m east, home, land) in a steady wind of dispersed direction and speed with
# light Dryden turbulence, on the EKF, with the users' default position integral.
#   quadsitl campaign run examples/campaigns/mission_wind_mc.yaml -o mission-mc
campaign:
  name: mission-wind-mc
  seed: 2026
  runs: 100
flight:
  base: mission
  mission: triangle.plan        # relative to this file; flown from its planned home
  estimator: ekf                # converges on the ground before arming
  position_integral: true
  wind_speed_m_s: 4.0
  turbulence_w20_m_s: 7.7       # light to moderate (MIL-F-8785C moderate is 15.4)
  duration_s: 180.0
dispersions:
  wind_from_deg: {uniform: [0.0, 360.0]}
  wind_speed_m_s: {uniform: [0.0, 6.0]}
metrics: [mission_completed, crashed, max_tracking_error_m, landed_from_home_n_m,
          landed_from_home_e_m, energy_J]
pass:
  mission_completed: true
  crashed: false
  max_tracking_error_m: {max: 2.0}
