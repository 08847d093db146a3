# fleet_a.yaml's rails and defects (same stretch, same seed: the same rails), run by a pass
# whose odometry reads 0.5 % long: processed with a wrong start chainage and without the
# estimator's scale calibration, it tests the fleet alignment (test/test_fleet.py).
name: fleet_b
description: fleet test pass B, fleet_a's rails, odometry 0.5 % long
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
odometry: {rate_hz: 100.0, scale_error: 0.005}
internal_rate_hz: 20000.0
wheel_envelope: true
truth_dx_m: 0.005
