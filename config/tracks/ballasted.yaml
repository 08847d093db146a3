# Ballasted track under each wheel, lumped (Zhai's vertical model, Table 1 style values): a rail
# mass on a rail pad, a half sleeper on the ballast. Give it to the filter with `track: ballasted`
# (estimator parameters, node parameter `track`, or `train-rough process --track ballasted`);
# `rigid` (the default) leaves the track out. Units are in the names.
track:
  rail_mass_kg: 60.0                # effective rail mass under one wheel
  pad_stiffness_n_per_m: 6.5e7
  pad_damping_ns_per_m: 7.5e4
  sleeper_mass_kg: 125.0            # half sleeper
  ballast_stiffness_n_per_m: 1.8e8
  ballast_damping_ns_per_m: 6.0e4
