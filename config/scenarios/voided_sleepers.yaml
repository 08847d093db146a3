# Voided (hanging) sleepers on ballasted track with sleepers every 0.65 m and the pad
# stiffness modulated at that spacing: at 300, 550 and 800 m, one, two and three sleepers
# carry a tenth of their support (pad and ballast) over their spans (sim/track_line.py).
name: voided_sleepers
description: Manchester coach, 8 sensors, 20 m/s, 1 km ballasted track, sleepers 0.65 m, 3 voids (1, 2, 3 sleepers) at 300/550/800 m, ISO 3095 +0 dB, 4 welds + 4 squats
vehicle: manchester_coach.yaml      # a file in config/vehicles/ or a path
length_m: 1000.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 20.0}
level_offset_db: 0.0                # ballasted track keeps the wheels on the rail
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
odometry: {rate_hz: 100.0, scale_error: 0.0}
track:                              # config/tracks/ballasted.yaml (the nominal springs)
  rail_mass_kg: 60.0
  pad_stiffness_n_per_m: 6.5e7
  pad_damping_ns_per_m: 7.5e4
  sleeper_mass_kg: 125.0
  ballast_stiffness_n_per_m: 1.8e8
  ballast_damping_ns_per_m: 6.0e4
track_variation:                    # the simulator's own; the filter's track file has none
  sleeper_spacing_m: 0.65           # a second spacing (varying_track: 0.6 m)
  sleeper_phase_m: 0.0              # chainage of a sleeper
  pad_modulation: 0.15              # pad stiffness x (1 + 0.15 cos): stiffest over a sleeper
  voids:                            # from the sleeper nearest chainage_m; support x factor
    - {chainage_m: 300.0, sleepers: 1, factor: 0.1}
    - {chainage_m: 550.0, sleepers: 2, factor: 0.1}
    - {chainage_m: 800.0, sleepers: 3, factor: 0.1}
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
