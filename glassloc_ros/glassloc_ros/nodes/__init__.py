"""Thin rclpy nodes: convert messages to core types, call the core, convert back."""
