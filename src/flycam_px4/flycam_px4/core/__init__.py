"""Pure core of the PX4 bridge: no rclpy, no px4_msgs."""
