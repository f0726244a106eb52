"""rclpy nodes of the simulator (the Fetch bridge)."""
