# gust_hover_mc.yaml with the hold mode's position integral (QS_POS_INT = 1, the users'
# default, not the paper's design): the same seed, so the same draws, run for run.
#   quadsitl campaign run examples/campaigns/gust_hover_mc_posint.yaml -o gust-mc-posint
# The vehicle hovers at 10 m; a 1-cos
# gust rises over 5 s from t = 2 s and is held 15 s.  Dispersed: where the gust blows,
# how strong it is, and the plant's mass (the controller is designed on the nominal
# vehicle: the design against a mismatched plant).
campaign:
  name: gust-hover-mc-posint
  seed: 2014
  runs: 200
flight:
  base: gust-hover
  estimator: truth
  duration_s: 17.0
  gust_start_s: 2.0
  gust_rise_s: 5.0
  position_integral: true     # QS_POS_INT = 1: not the paper's design
  design: nominal
  sensor_seed: per_run
dispersions:
  gust_toward_deg: {uniform: [0.0, 360.0]}
  gust_speed_m_s: {uniform: [2.0, 6.0]}            # the paper's is 4.61 m/s
  vehicle.body.mass_kg: {normal: [0.0, 0.05], relative: true, clip: [0.8, 1.2]}
metrics: [max_horizontal_m, final_horizontal_m, max_abs_dz_m, max_position_error_m,
          energy_J, crashed]
pass:
  max_horizontal_m: {max: 0.5}     # the paper's "spot held" claim, as the scenario checks it
  crashed: false
