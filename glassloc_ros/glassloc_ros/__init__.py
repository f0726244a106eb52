"""GlassLoc ROS: grasping transparent objects from multi-view light fields (ROS-free core + nodes)."""
