"""Simulation for GlassLoc ROS."""

import glassloc_ros  # noqa: F401  (sets the OpenMP wait policy before anything here imports torch)
