"""Reporting: result tables and figures beside the paper's (no rclpy)."""
