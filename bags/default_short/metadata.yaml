rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 6000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 48609
  topics_with_message_count:
  - topic_metadata:
      name: /axlebox_1_left/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_1_right/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_2_left/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_2_right/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_3_left/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_3_right/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_4_left/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /axlebox_4_right/imu/data_raw
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 6001
  - topic_metadata:
      name: /odom
      type: nav_msgs/msg/Odometry
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
    message_count: 601
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - default_short_0.mcap
  files:
  - path: default_short_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
    duration:
      nanoseconds: 6000000000
    message_count: 48609
  custom_data:
    writer: train_rough_ros
    train_rough_ros.sensor.delay_s: '0.001039447'
    train_rough_ros.sensor.anti_alias_cutoff_hz: '400.0'
    train_rough_ros.sensor.noise_variance_mps2_sq: '0.0025000000000000005'
    train_rough_ros.sensor.anti_alias: Butterworth order 4 at 400 Hz
    train_rough_ros.sensor.source: simulator
  ros_distro: jazzy
