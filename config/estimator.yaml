# Estimator parameters for `train-rough process` (the node reads the same names from its own
# parameter file, config/node.yaml). Units are in the names; see
# train_rough_ros/estimation/params.py. A `detector:` section may add the detector's settings.
model: reduced                  # reduced: wheelsets + axle boxes (32 states); full: 50 states
track: rigid                    # rigid, or a track file (ballasted: rail + sleeper per wheel, +32)
filter: steady_state            # steady_state: constant DARE gains; time_varying: full DKF; smoother: fixed-lag
smoother_lag_s: 0.4             # the smoother's lag (s): its extra delay; no gain over the filter measured
other_rail_equalizer: true      # one side instrumented: equalise the other rail's leak (0.256 s later)
discretization: tustin_prewarped  # tustin_prewarped (default) or tustin (the seed's plain one)
q_p_m2: 1.0e-11                 # input random walk, m^2 per sample (D^2 Q_p / R ~ 2500)
q_x: 1.0e-18                    # state process noise, per sample (result insensitive 1e-22..1e-14)
r_mps2_sq: null                 # measurement noise (m/s^2)^2; null: from the Imu covariance
sensor_delay_s: null            # anti-alias group delay (s); null: the recording's sensor
#                                 description (simulate, import), else 0 assumed and reported
anti_alias_cutoff_hz: null      # its -3 dB cut-off (Hz; the band ends at 0.8 of it); null: the
#                                 description, else 0.4 x the sampling rate assumed
bias_time_constant_s: 5.0       # causal removal of gravity and sensor bias
bin_m: 0.01                     # output chainage grid
longest_wavelength_m: 3.0       # identifiable band, long end
drift_highpass_hz: 1.0          # causal high-pass of each wheel estimate (random-walk drift)
shortest_wavelength_m: null     # null: v_max / (0.32 fs), v_max from the bag's odometry
min_speed_mps: 1.0              # below this nothing is binned
max_gap_m: 0.25                 # no interpolation across longer gaps between samples
chainage_source: distance       # distance: pose.position.x; speed: integrate twist.linear.x
start_chainage_m: 0.0
scale_calibration: true         # calibrate the odometry scale from the wheelset delays
calibration_window_m: 50.0
stamp_tolerance_s: 0.0002       # sensor samples closer than this form one instant
gap_reset_s: 0.1                # a gap in all sensors longer than this restarts the filter
wheel_separation: true          # take what repeats every wheel revolution out of the rail
wheel_warmup_m: 120.0           # held per wheel to learn its circumference (~41 revolutions)
