# Many isolated defects for detection statistics: 12 welds (0.1-0.5 mm over 0.3-1.0 m, some
# peaks) and 12 squats (0.3-1.5 mm over 30-70 mm), 30-45 m apart, on random rails.
name: many_defects
description: Manchester coach, 8 sensors, 20 m/s, 1 km rigid track at ISO 3095 -6 dB, 12 welds + 12 squats
vehicle: manchester_coach.yaml      # a file in config/vehicles/ or a path
length_m: 1000.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 20.0}
level_offset_db: -6.0               # rigid track: at ISO 3095 + 0 dB the wheels start to lift
roughness_seed: 1
run_in_m: 20.0                      # smooth rail, then a 20 m raised-cosine rise
defects:
  - {chainage_m: 104.2, rail: left, kind: squat, depth_m: 9.90e-04, length_m: 0.046}
  - {chainage_m: 148.9, rail: left, kind: weld, depth_m: 3.20e-04, length_m: 0.39}
  - {chainage_m: 187.0, rail: right, kind: weld, depth_m: 3.20e-04, length_m: 0.78, peak: true}
  - {chainage_m: 225.5, rail: left, kind: squat, depth_m: 7.50e-04, length_m: 0.052}
  - {chainage_m: 256.5, rail: left, kind: squat, depth_m: 1.04e-03, length_m: 0.05}
  - {chainage_m: 294.5, rail: right, kind: weld, depth_m: 2.90e-04, length_m: 0.95}
  - {chainage_m: 328.2, rail: left, kind: squat, depth_m: 1.14e-03, length_m: 0.04}
  - {chainage_m: 366.8, rail: right, kind: squat, depth_m: 1.35e-03, length_m: 0.059}
  - {chainage_m: 401.1, rail: left, kind: weld, depth_m: 1.50e-04, length_m: 0.59}
  - {chainage_m: 433.4, rail: right, kind: squat, depth_m: 8.10e-04, length_m: 0.068}
  - {chainage_m: 464.6, rail: right, kind: squat, depth_m: 7.10e-04, length_m: 0.044}
  - {chainage_m: 502.0, rail: right, kind: weld, depth_m: 1.30e-04, length_m: 0.37}
  - {chainage_m: 542.5, rail: left, kind: weld, depth_m: 1.20e-04, length_m: 0.79}
  - {chainage_m: 587.4, rail: right, kind: weld, depth_m: 2.10e-04, length_m: 0.57}
  - {chainage_m: 617.7, rail: right, kind: squat, depth_m: 7.30e-04, length_m: 0.054}
  - {chainage_m: 655.1, rail: left, kind: squat, depth_m: 1.22e-03, length_m: 0.035}
  - {chainage_m: 688.8, rail: right, kind: squat, depth_m: 1.40e-03, length_m: 0.05}
  - {chainage_m: 721.3, rail: right, kind: squat, depth_m: 9.60e-04, length_m: 0.065}
  - {chainage_m: 763.6, rail: right, kind: weld, depth_m: 3.80e-04, length_m: 0.99}
  - {chainage_m: 799.3, rail: left, kind: squat, depth_m: 4.80e-04, length_m: 0.037}
  - {chainage_m: 832.8, rail: left, kind: weld, depth_m: 1.00e-04, length_m: 0.88, peak: true}
  - {chainage_m: 867.0, rail: left, kind: weld, depth_m: 2.70e-04, length_m: 0.56}
  - {chainage_m: 911.3, rail: left, kind: weld, depth_m: 2.80e-04, length_m: 0.91}
  - {chainage_m: 951.5, rail: right, kind: weld, depth_m: 2.60e-04, length_m: 0.58}
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0               # causal Butterworth anti-alias filter
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
odometry: {rate_hz: 100.0, scale_error: 0.0}
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
