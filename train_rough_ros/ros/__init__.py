"""The ROS 2 layer: the roughness node, bag replay and recording (thin; needs rclpy)."""
