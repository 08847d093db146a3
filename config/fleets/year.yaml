# The benchmark fleet (docs/fleet.md, "Simulated fleets"; issue #14 acceptance): a 1 km line,
# 24 passes over 2025 (every 15 days) by two vehicles, each both ways: the 8-sensor coach at
# 15 m/s and again at 12 m/s (the 4-sensor coach measures one rail only, the line's left one
# way and its right the other: a defect would be seen in half its passes; config/fleets/
# small.yaml has it). Start offsets within +-20 m, odometry scale errors within +-0.5 %.
# Corrugation at 5-10 cm grows 3 dB a year over 300-500 m, a squat appears on 1 June and
# deepens, 620-820 m is ground (-10 dB) on 1 July. Smoother (-10 dB) over the first and last 35 m.
name: year
description: 1 km line, 24 passes in 2025 by two vehicles (8 sensors, 15 and 12 m/s) both ways; corrugation growing 3 dB/year, a squat from June, a section ground in July
line:
  name: year
  length_m: 1000.0
  level_offset_db: -6.0              # the line's random roughness: ISO 3095 - 6 dB
  roughness_seed: 12                 # one rail pair, the same for every pass
  smooth_ends_m: 35.0
  run_in_m: 20.0
  smooth_db: -10.0                  # the ends: random roughness 10 dB lower
start_date: 2025-01-06T08:00:00Z
vehicles:                            # files in config/vehicles/ or paths beside this file
  - {name: coach8, file: manchester_coach.yaml, speed_mps: 15.0}
  - {name: coach8slow, file: manchester_coach.yaml, speed_mps: 12.0}
schedule:                            # pass i: vehicle i mod 2, direction (i div 2) mod 2
  passes: 24
  interval_days: 15.0
  max_offset_m: 20.0                 # true start = nominal +- 20 m
  max_scale_error: 0.005             # odometry reads up to 0.5 % long or short
  speed_spread_mps: 0.5
  seed: 7
growth:                              # corrugation-like, 5-10 cm: ISO 3095 - 3 dB, +3 dB a year
  - {from_m: 300.0, to_m: 500.0, shortest_m: 0.05, longest_m: 0.10, level_db: -3.0,
     db_per_year: 3.0, transition_m: 5.0, seed: 21}
grinding:                            # the random roughness 10 dB lower from this date on
  - {date: 2025-07-01, from_m: 620.0, to_m: 820.0, db: -10.0, transition_m: 3.0}
defects:
  - {chainage_m: 150.0, rail: left, kind: weld, depth_m: 0.3e-3, length_m: 0.6}
  - {chainage_m: 230.0, rail: right, kind: squat, depth_m: 0.5e-3, length_m: 0.05,
     appears: 2025-06-01, depth_per_year_m: 1.0e-3}    # 0.5 mm, then 1 mm deeper a year
  - {chainage_m: 560.0, rail: right, kind: weld, depth_m: 0.25e-3, length_m: 0.8, peak: true}
  - {chainage_m: 880.0, rail: left, kind: weld, depth_m: 0.2e-3, length_m: 0.6}
sensors: {rate_hz: 1000.0, aa_cutoff_hz: 400.0, aa_order: 4, noise_std_mps2: 0.05,
          bias_std_mps2: 0.2}
odometry_rate_hz: 100.0
internal_rate_hz: 20000.0
truth_dx_m: 0.005
