# Where the rail changes character (issue #13, alerts from the first metre): the default coach
# at 20 m/s on rigid track; the first 60 m smooth (ISO 3095 -26 dB, as after a station or on
# new rail), then rough rail at ISO 3095 -6 dB, a freshly ground 200 m section (-18 dB
# relative, 680-880 m) in the middle and rough rail again after it. Welds and squats on both
# rails, at least 40 m away from every change of character, three of them in the ground
# section. Its alerts: no false alarm where the background changes, the defects found.
name: smooth_start_ground
description: Manchester coach, 8 sensors, 20 m/s, 1.5 km rigid track, 60 m smooth start, 200 m ground section, 6 welds + 6 squats
vehicle: manchester_coach.yaml      # a file in config/vehicles/ or a path
length_m: 1500.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 20.0}
level_offset_db: -6.0               # rigid track: at ISO 3095 + 0 dB the wheels start to lift
roughness_seed: 3
run_in_m: 20.0                      # smooth rail, then a 20 m raised-cosine rise
roughness_zones:                    # relative to level_offset_db; 3 m raised-cosine ramps
  - {from_m: -50.0, to_m: 57.0, level_offset_db: -20.0, transition_m: 3.0}   # smooth start
  - {from_m: 683.0, to_m: 877.0, level_offset_db: -18.0, transition_m: 3.0}  # ground section
defects:                            # depth_m positive; a weld may be a peak (peak: true)
  - {chainage_m: 140.0, rail: left, kind: weld, depth_m: 0.3e-3, length_m: 0.6}
  - {chainage_m: 230.0, rail: right, kind: squat, depth_m: 1.0e-3, length_m: 0.05}
  - {chainage_m: 330.0, rail: right, kind: weld, depth_m: 0.25e-3, length_m: 0.8, peak: true}
  - {chainage_m: 430.0, rail: left, kind: squat, depth_m: 0.8e-3, length_m: 0.06}
  - {chainage_m: 540.0, rail: left, kind: weld, depth_m: 0.4e-3, length_m: 0.4}
  - {chainage_m: 740.0, rail: right, kind: squat, depth_m: 0.7e-3, length_m: 0.05}
  - {chainage_m: 780.0, rail: left, kind: weld, depth_m: 0.15e-3, length_m: 0.6}
  - {chainage_m: 830.0, rail: right, kind: weld, depth_m: 0.2e-3, length_m: 0.9}
  - {chainage_m: 960.0, rail: left, kind: squat, depth_m: 1.2e-3, length_m: 0.04}
  - {chainage_m: 1080.0, rail: right, kind: weld, depth_m: 0.3e-3, length_m: 0.5}
  - {chainage_m: 1220.0, rail: left, kind: squat, depth_m: 0.6e-3, length_m: 0.07}
  - {chainage_m: 1360.0, rail: right, kind: squat, depth_m: 0.9e-3, length_m: 0.05}
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0               # causal Butterworth anti-alias filter
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
odometry: {rate_hz: 100.0, scale_error: 0.0}
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
