# wheels_fast.yaml with the seed study's layout (4 sensors, left rail), 30 m/s.
name: wheels_4sensors_fast
description: Manchester coach, 4 left-side sensors, 30 m/s, 1 km rigid track at ISO 3095 -6 dB, 4 welds + 4 squats; wheels as wheels_fast.yaml
vehicle: manchester_coach_4sensors.yaml      # a file in config/vehicles/ or a path
length_m: 1000.0                    # distance travelled by the odometry reference point
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 30.0}
level_offset_db: -6.0               # the rails: as default.yaml
roughness_seed: 1
run_in_m: 20.0                      # smooth rail, then a 20 m raised-cosine rise (the wheels' too)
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
internal_rate_hz: 20000.0           # RK4 step 50 us
wheel_envelope: true                # wheels ride on the rail seen through their radius
wheels:                             # sim/wheels.py; wheel 0..7 = w1_left, w1_right, w2_left, ...
  seed: 3                           # tread roughness, random polygons, radius offsets
  radius_spread_m: 1.0e-3           # radii uniform in 460 +- 1 mm: circumferences differ <= 0.4 %
  roughness:                        # random tread roughness, periodic on each circumference
    level_offset_db: -12.0           # re ISO 3095, as the rail's
    longest_m: 0.5                  # orders 6 and up; the low orders are the polygons'
    shortest_m: 0.01
  random_polygons:                  # every order 1..20 on every wheel, amplitude log-uniform in
    min_order: 1                    # [5, 40] um times order^-1.5 (flat amplitudes lift the
    max_order: 20                   # wheels off rigid track near its ~165 Hz contact resonance)
    min_amplitude_m: 5.0e-6
    max_amplitude_m: 40.0e-6
    order_exponent: 1.5
  polygons:                         # wheel 2 (w2_left): a strong order-18 polygon
    - {wheel: 2, order: 18, amplitude_m: 5.0e-6, phase_rad: 0.0}
