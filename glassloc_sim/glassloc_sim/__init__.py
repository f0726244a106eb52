"""Simulation for GlassLoc ROS."""
