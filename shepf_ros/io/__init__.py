"""Reading and writing (no rclpy): ROS messages <-> samples, the ISA, rosbags, MAVLink, the replay."""
