"""Learning: DDPG agent, replay, compensator; headless, bag and online training (no rclpy)."""
