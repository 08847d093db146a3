# Parameters of roughness_node (ros2 run train_rough_ros roughness_node --ros-args
# --params-file config/node.yaml). Units are in the names. Every name below is declared by
# the node with a description; a wrong value stops it at start with one line.
/**:
  ros__parameters:
    # --- vehicle and inputs ------------------------------------------------------------
    vehicle_file: ""              # "": the installed config/vehicles/manchester_coach.yaml
    # Per-sensor inputs. Empty lists ([""] / [0]): the sensors of the vehicle file, on the
    # topics <name>/imu/data_raw (relative, remappable; REP 145 names).
    sensor_names: [""]            # e.g. [axlebox_1_left, axlebox_1_right, ...]
    sensor_topics: [""]           # e.g. [axlebox_1_left/imu/data_raw, ...]
    sensor_frame_ids: [""]        # expected header.frame_id per sensor; others dropped, counted
    sensor_wheelsets: [0]         # 1..4 per sensor, leading wheelset first
    sensor_sides: [""]            # left / right per sensor, seen in the direction of travel
    odom_topic: odom              # nav_msgs/Odometry
    input_queue_depth: 2000       # Imu history (samples wait there between processing periods)
    chainage_source: distance     # distance: pose.pose.position.x; speed: integrate twist
    start_chainage_m: 0.0         # chainage of the odometry reference point at distance 0
    sampling_rate_hz: 1000.0      # nominal axle-box sampling rate
    odom_timeout_s: 1.0           # samples wait this long for odometry, then are dropped
    group_hold_s: 1.0             # an instant waits for every live sensor, a silent one this long
    processing_period_s: 0.05     # the filter runs in batches at this period
    # --- filter ---------------------------------------------------------------------------
    model: reduced                # reduced (32 states) or full (50 states); + 32 with a track
    track: rigid                  # rigid, or a track file: ballasted (config/tracks/) or a path
    # The model: "off" (quoted: a bare off is YAML's false), the vehicle and track files above;
    # a calibration file (train-rough calibrate: its values and its track); or auto: the given
    # model until 500 m of usable data are in, then the fit's (applied 15 s of data later,
    # faded in over 3 s), re-fitted every 2 km on the last 1 km and taken if clearly better.
    calibration: "off"
    filter: steady_state          # steady_state (constant gains) or time_varying
    discretization: tustin_prewarped
    q_p_m2: 1.0e-11               # input random walk, m^2 per sample
    q_x: 1.0e-18                  # state process noise per sample
    r_mps2_sq: -1.0               # noise (m/s^2)^2; <= 0: the Imu covariance, else the default
    default_r_mps2_sq: 0.0025
    sensor_delay_s: -1.0          # anti-alias group delay of the sensors (s); < 0: unknown, 0
    #                               assumed (said in /diagnostics); the simulator's 1 kHz sensor:
    #                               0.001039447 (its bags say so: metadata.yaml custom_data)
    anti_alias_cutoff_hz: -1.0    # its -3 dB cut-off (Hz); <= 0: 0.4 sampling_rate_hz assumed
    bias_time_constant_s: 5.0     # causal gravity + bias removal
    drift_highpass_hz: 1.0
    gap_reset_s: 0.1              # a gap in all sensors longer than this restarts the filter
    stamp_tolerance_s: 0.0002     # sensor stamps closer than this form one instant
    # --- output ---------------------------------------------------------------------------
    bin_m: 0.01                   # output chainage grid
    longest_wavelength_m: 3.0     # identifiable band, long end
    shortest_wavelength_m: 0.0    # band short end; 0: max_speed_mps / (0.32 sampling_rate_hz)
    max_speed_mps: 20.0           # the line speed: with the sampling rate, sets the band
    min_speed_mps: 1.0            # below this nothing new is binned
    max_gap_m: 0.25
    scale_calibration: true       # odometry scale from the wheelset delays
    calibration_window_m: 50.0
    wheel_separation: true        # each wheel's out-of-roundness out of the rail (issue #16)
    wheel_warmup_m: 120.0         # held per wheel to learn it: the node's first bins come later
    output_frame_id: track
    # --- defect detector --------------------------------------------------------------------
    detector.weld_threshold_sigma: 5.2
    detector.squat_threshold_sigma: 15.0
    detector.min_depth_m: 5.0e-5        # absolute floor
    detector.severe_depth_m: 5.0e-4     # at or above: ERROR, else WARN
    detector.exclusion_m: 3.0
    detector.background_m: 30.0
    detector.weld_over_squat_depth_m: 2.5e-4   # a dip this deep on the long templates: a weld
