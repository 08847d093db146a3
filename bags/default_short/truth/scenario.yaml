name: short
description: Manchester coach, 8 sensors, 20 m/s, 120 m rigid track at ISO 3095 -6
  dB, 1 weld + 1 squat
vehicle: manchester_coach.yaml
length_m: 120.0
speed:
  kind: constant
  speed_mps: 20.0
  end_speed_mps: 20.0
  amplitude_mps: 0.0
  period_s: 20.0
  stop_at_m: 0.0
  stop_duration_s: 10.0
  accel_mps2: 1.0
start_chainage_m: 0.0
level_offset_db: -6.0
random_roughness: true
roughness_seed: 1
run_in_m: 20.0
longest_wavelength_m: 3.0
shortest_wavelength_m: 0.01
defects:
- chainage_m: 60.0
  rail: left
  kind: weld
  depth_m: 0.0003
  length_m: 0.6
  peak: false
- chainage_m: 90.0
  rail: right
  kind: squat
  depth_m: 0.001
  length_m: 0.05
  peak: false
track: null
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
  gain_error_std: 0.0
odometry:
  rate_hz: 100.0
  scale_error: 0.0
internal_rate_hz: 20000.0
wheel_envelope: true
profile_dx_m: 0.001
truth_dx_m: 0.005
noise_seed: 2
start_time_unix_s: 1700000000.0
run:
  samples_per_sensor: 6001
  sensors: 8
  duration_s: 6.0
  distance_m: 120.0
  contact_loss_fraction: 0.00038743542742876187
  defects: 2
  sensor_bias_mps2:
  - 0.037811
  - -0.10455
  - -0.082613
  - -0.488293
  - 0.359941
  - 0.228833
  - -0.065085
  - 0.154761
  contact_loss_per_wheel:
  - 0.0
  - 0.0007748708548575237
  - 0.0
  - 0.0007748708548575237
  - 0.0
  - 0.0007748708548575237
  - 0.0
  - 0.0007748708548575237
