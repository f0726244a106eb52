"""Light-field camera model, the core LightField type and its on-disk format (ROS-free)."""

from glassloc_ros.lightfield.camera import LightFieldCamera
from glassloc_ros.lightfield.lightfield import LightField

__all__ = ["LightField", "LightFieldCamera"]
