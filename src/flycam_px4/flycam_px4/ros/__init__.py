"""ROS nodes of the PX4 bridge (rclpy, px4_msgs)."""
