# The seed study's layout at speed where the wheels leave the rail for brief moments: the
# validity flags (estimation/quality.py) are judged on it against truth/contact_loss.csv.
name: brief_flights
description: "Seed-study layout (4 sensors, left), 27 m/s over 300 m of rigid track at ISO 3095 -4.5 dB: the random roughness lifts the wheels for moments (0.3 % of the time)"
vehicle: manchester_coach_4sensors.yaml
length_m: 300.0
start_chainage_m: 0.0
speed: {kind: constant, speed_mps: 27.0}
level_offset_db: -4.5
roughness_seed: 5
run_in_m: 10.0
defects: []
sensors: {rate_hz: 1000.0, aa_cutoff_hz: 400.0, aa_order: 4, noise_std_mps2: 0.05, bias_std_mps2: 0.2}
odometry: {rate_hz: 100.0, scale_error: 0.0}
internal_rate_hz: 20000.0
wheel_envelope: true
