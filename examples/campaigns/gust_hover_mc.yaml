# The paper's gust experiment (§4.5, Fig. 15) as a Monte Carlo campaign:
#   quadsitl campaign run examples/campaigns/gust_hover_mc.yaml -o gust-mc
#   quadsitl campaign report gust-mc
# The vehicle hovers at 10 m, flying the paper's design (no position integral); a 1-cos
# gust rises over 5 s from t = 2 s and is held 15 s.  Dispersed: where the gust blows,
# how strong it is, and the plant's mass (the controller is designed on the nominal
# vehicle: the design against a mismatched plant).
campaign:
  name: gust-hover-mc
  seed: 2014
  runs: 200
flight:
  base: gust-hover
  estimator: truth
  duration_s: 17.0
  gust_start_s: 2.0
  gust_rise_s: 5.0
  position_integral: false
  design: nominal
  sensor_seed: per_run
dispersions:
  gust_toward_deg: {uniform: [0.0, 360.0]}
  gust_speed_m_s: {uniform: [2.0, 6.0]}            # the paper's is 4.61 m/s
  vehicle.body.mass_kg: {normal: [0.0, 0.05], relative: true, clip: [0.8, 1.2]}
metrics: [max_horizontal_m, final_horizontal_m, max_abs_dz_m, max_position_error_m,
          energy_J, crashed]
pass:
  # the paper's "spot held", as the scenario checks it; its design has no position
  # integral, and a held gust leaves a steady offset (about 1 m for the paper's 4.6 m/s)
  max_horizontal_m: {max: 0.5}
  crashed: false
