"""Workspace-wide pytest setup: loopback-only DDS for every process, and the node/graph fixtures."""

import os

# Before anything imports rclpy: never let DDS discovery leave this machine.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

pytest_plugins = ["glassloc_ros.testing.pytest_plugin"]
