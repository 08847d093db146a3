# A small simulated fleet (docs/fleet.md, "Simulated fleets"): a 600 m line, 8 passes over
# most of a year by the two shipped coaches (8 sensors and 4), both ways, for the tests and
# the fleet demo. The line is smoother over its first and last 35 m (a station at either end,
# -10 dB), then rises over 20 m: every pass starts and stops on smooth rail.
name: small
description: 600 m line, 8 passes in 2025 by two coaches both ways; corrugation growing 3 dB/year, a squat from April, a section ground in June
line:
  name: small
  length_m: 600.0
  level_offset_db: -6.0              # the line's random roughness: ISO 3095 - 6 dB
  roughness_seed: 11                 # one rail pair, the same for every pass
  smooth_ends_m: 35.0
  run_in_m: 20.0
  smooth_db: -10.0                  # the ends: random roughness 10 dB lower
start_date: 2025-01-06T08:00:00Z
vehicles:                            # files in config/vehicles/ or paths beside this file
  - {name: coach8, file: manchester_coach.yaml, speed_mps: 15.0}
  - {name: coach4, file: manchester_coach_4sensors.yaml, speed_mps: 13.0}
schedule:                            # pass i: vehicle i mod 2, direction (i div 2) mod 2
  passes: 8
  interval_days: 45.0
  max_offset_m: 20.0                 # true start = nominal +- 20 m
  max_scale_error: 0.005             # odometry reads up to 0.5 % long or short
  speed_spread_mps: 0.5
  seed: 3
growth:                              # corrugation-like, 5-10 cm: ISO 3095 - 3 dB, +3 dB a year
  - {from_m: 150.0, to_m: 350.0, shortest_m: 0.05, longest_m: 0.10, level_db: -3.0,
     db_per_year: 3.0, transition_m: 5.0, seed: 21}
grinding:                            # the random roughness 10 dB lower from this date on
  - {date: 2025-06-02, from_m: 380.0, to_m: 520.0, db: -10.0, transition_m: 3.0}
defects:
  - {chainage_m: 90.0, rail: left, kind: weld, depth_m: 0.3e-3, length_m: 0.6}
  - {chainage_m: 120.0, rail: right, kind: squat, depth_m: 0.5e-3, length_m: 0.05,
     appears: 2025-04-15, depth_per_year_m: 1.0e-3}    # 0.5 mm then 1 mm deeper a year
  - {chainage_m: 450.0, rail: right, kind: weld, depth_m: 0.25e-3, length_m: 0.8, peak: true}
sensors: {rate_hz: 1000.0, aa_cutoff_hz: 400.0, aa_order: 4, noise_std_mps2: 0.05,
          bias_std_mps2: 0.2}
odometry_rate_hz: 100.0
internal_rate_hz: 20000.0
truth_dx_m: 0.005
