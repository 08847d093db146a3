# The seed study's layout (four axle-box sensors, all on the left rail) at speed (issue 13,
# item 4): 25 -> 30 m/s over 1 km of rigid track, rough enough (ISO 3095 -3 dB) that the
# random roughness lifts the wheels off the rail for brief moments (1.1 % of wheel-time,
# 1.5 % over the last 250 m; -4.5 dB gives 0.3 %), odometry 0.3 % off. docs/layout_results.md.
name: study_layout_fast
description: Manchester coach, 4 left-side sensors (seed study), 25-30 m/s ramp, 1 km rigid track at ISO 3095 -3 dB (wheels briefly off the rail, ~1 % of wheel-time), odometry 0.3 % long, 4 welds + 4 squats
vehicle: manchester_coach_4sensors.yaml      # a file in config/vehicles/ or a path
length_m: 1000.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: ramp, speed_mps: 25.0, end_speed_mps: 30.0}
level_offset_db: -3.0               # rough enough for brief losses of contact at speed
roughness_seed: 1
run_in_m: 20.0                      # smooth rail, then a 20 m raised-cosine rise
defects:                            # depth_m positive; a weld may be a peak (peak: true)
  - {chainage_m: 150.0, rail: left, kind: weld, depth_m: 0.3e-3, length_m: 0.6}
  - {chainage_m: 260.0, rail: right, kind: squat, depth_m: 1.0e-3, length_m: 0.05}
  - {chainage_m: 380.0, rail: right, kind: weld, depth_m: 0.2e-3, length_m: 0.8, peak: true}
  - {chainage_m: 470.0, rail: left, kind: squat, depth_m: 0.8e-3, length_m: 0.06}
  - {chainage_m: 590.0, rail: left, kind: weld, depth_m: 0.4e-3, length_m: 0.4}
  - {chainage_m: 700.0, rail: right, kind: squat, depth_m: 1.2e-3, length_m: 0.04}
  - {chainage_m: 820.0, rail: right, kind: weld, depth_m: 0.25e-3, length_m: 0.9}
  - {chainage_m: 910.0, rail: left, kind: squat, depth_m: 0.6e-3, length_m: 0.07}
sensors:
  rate_hz: 1000.0
  aa_cutoff_hz: 400.0               # causal Butterworth anti-alias filter
  aa_order: 4
  noise_std_mps2: 0.05
  bias_std_mps2: 0.2
odometry: {rate_hz: 100.0, scale_error: 0.003}    # reads 0.3 % long
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
