"""Core of nnftsmc_ros: dynamics, references, control laws, learning, metrics, bags (no rclpy)."""
