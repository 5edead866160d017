"""Evaluation at scale: Monte Carlo, the comparison report, gain tuning (pure, no rclpy)."""
