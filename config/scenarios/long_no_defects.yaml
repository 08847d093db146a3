# Long defect-free rough rail (issue #13, false alarms per km): the default coach at 20 m/s
# over 6 km of rigid track at ISO 3095 -6 dB, no isolated defect, so every alert is a false
# one. Costs ~90 s to simulate on one core (5 min of data; 15 s per km).
name: long_no_defects
description: Manchester coach, 8 sensors, 20 m/s, 6 km rigid track at ISO 3095 -6 dB, no defects
vehicle: manchester_coach.yaml      # a file in config/vehicles/ or a path
length_m: 6000.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 20.0}
level_offset_db: -6.0               # rigid track: at ISO 3095 + 0 dB the wheels start to lift
roughness_seed: 7
run_in_m: 20.0                      # smooth rail, then a 20 m raised-cosine rise
defects: []
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0               # causal Butterworth anti-alias filter
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
odometry: {rate_hz: 100.0, scale_error: 0.0}
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
