"""Capture viewpoints: camera poses above the workspace, named in ``config/viewpoints.yaml``.

A viewpoint is given by the camera's eye position and the point it looks at (base_link, metres); the optical
frame's z points from eye to target and its image y axis points as close to ``down`` (-z of base_link, then
away from the robot) as the view direction allows, so images are upright for a person looking at the table.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from glassloc_ros import geometry
from glassloc_ros.arm.description import config_dir
from glassloc_ros.arm.kinematics import ArmInputError


def look_at(eye: np.ndarray, target: np.ndarray, *, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) T_base_cam of an optical frame at ``eye`` looking at ``target`` (z forward, y down)."""
    try:
        return geometry.look_at(eye, target, up)
    except ValueError as err:
        raise ArmInputError(str(err)) from err


def load_viewpoints(path: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Named viewpoints ``{name: T_base_cam}`` from a YAML file (default ``config/viewpoints.yaml``).

    Format (a ROS parameter file, read by the arm executor too)::

        /**:
          ros__parameters:
            viewpoints:
              names: [left, right]
              left:  {eye: [x, y, z], target: [x, y, z]}
    """
    import yaml

    if path is None:
        d = config_dir()
        if d is None or not (d / "viewpoints.yaml").is_file():
            raise FileNotFoundError("config/viewpoints.yaml not found")
        path = d / "viewpoints.yaml"
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    section = None
    for v in doc.values():
        if isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict):
            section = v["ros__parameters"].get("viewpoints")
    section = doc.get("viewpoints", section)
    if not isinstance(section, dict) or "names" not in section:
        raise ArmInputError(f"{path}: no 'viewpoints' section with 'names'")
    return {str(n): viewpoint_pose(section[n]["eye"], section[n]["target"]) for n in section["names"]}


def viewpoint_pose(eye, target) -> np.ndarray:
    return look_at(np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64))
