"""The arm: the plant (eq. 1, 28-33), reference trajectories and scenario files (no rclpy)."""
