"""Control: the five sliding mode laws, metrics and the headless closed loop (no rclpy)."""
