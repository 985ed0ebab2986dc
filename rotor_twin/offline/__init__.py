"""Offline tools of rotor_twin: reading recorded bags without a running ROS graph (no rclpy)."""
