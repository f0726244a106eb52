"""Workspace-wide pytest setup: loopback-only DDS for every process, and the node/graph fixtures."""

import os

# Before anything imports rclpy: never let DDS discovery leave this machine.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

pytest_plugins = ["glassloc_ros.testing.pytest_plugin"]


def pytest_collection_modifyitems(config, items):
    """``GLASSLOC_NO_RERUNS=1`` drops the ``flaky`` reruns, to count how often a known flake really fails."""
    if os.environ.get("GLASSLOC_NO_RERUNS") != "1":
        return
    for item in items:
        item.own_markers = [m for m in item.own_markers if m.name != "flaky"]
