# A short pass for the fleet tests (docs/fleet.md): the committed bag's coach, rails and
# defects over 300 m, so that sections.csv has two full 100 m sections with band levels.
# fleet_b.yaml is the same rails (same seed) run by another pass: its odometry reads 0.5 %
# long.
name: fleet_a
description: fleet test pass A, 300 m at 20 m/s, ISO 3095 -6 dB, 1 weld + 1 squat
vehicle: manchester_coach.yaml
length_m: 300.0
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 20.0}
level_offset_db: -6.0
roughness_seed: 1
run_in_m: 20.0
defects:
  - {chainage_m: 160.0, rail: left, kind: weld, depth_m: 0.3e-3, length_m: 0.6}
  - {chainage_m: 230.0, rail: right, kind: squat, depth_m: 1.0e-3, length_m: 0.05}
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
odometry: {rate_hz: 100.0, scale_error: 0.0}
internal_rate_hz: 20000.0
wheel_envelope: true
truth_dx_m: 0.005
