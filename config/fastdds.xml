<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of roughness_node, train-rough replay and train-rough record (set through
  FASTRTPS_DEFAULT_PROFILES_FILE unless you set a profile of your own; see
  train_rough_ros/ros/transport.py).

  Why: 8 axle-box sensors at 1 kHz are 8000 best-effort messages a second. With the default
  shared-memory transport (512-message port queue, 0.5 MB segment) any hold-up of a reader's
  receive thread of ~60 ms overflows the queue and the samples are gone. 8192 messages is about
  one second of all sensors; the segment holds them. Measured: scripts/bench_node.py lost 0.07 %
  to 2.4 % of the samples without this profile, none with it (an 8 MB segment alone: 0.7 %).
  UDPv4 stays on for other hosts.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>train_rough_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <port_queue_capacity>8192</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>train_rough_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="train_rough_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>train_rough_shm</transport_id>
        <transport_id>train_rough_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
