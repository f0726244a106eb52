"""Release poses over a tray that the arm can reach (ROS-free). The tray of the paper's scenes sits at the far side of
the table, about 1.04 m in front of the Fetch's base: its centre is within reach for side grasps of upright cups,
but not for a top-down grasp (the wrist would have to be 1.3 m out). :func:`tray_place_candidates` lists release
poses in order of preference: upright first (the grasp's own orientation), from the tray centre towards the robot
while the held object stays inside the tray's inner walls (and sideways, to keep the arm clear of objects on the
table); then the same with the gripper tilted about the horizontal axis across the robot-to-tray direction (only
when the caller allows tilts, e.g. for a flat object held from above). Each pose puts the held object's lowest point
``drop_m`` above the tray floor. The planner takes the first candidate that plans.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from glassloc_ros.arm.kinematics import ArmInputError, check_pose


def ring_points(radius_m: float, below_m: float, *, n: int = 16) -> np.ndarray:
    """(2 n, 3) points of an upright cylinder of ``radius_m`` from ``below_m`` under the origin up to it,
    in a base-aligned frame at the grasp point: the stand-in for an unknown held object."""
    if not (radius_m > 0 and below_m >= 0):
        raise ArmInputError("object radius must be positive and its depth below the grasp non-negative")
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(n)], axis=1)
    return np.concatenate([ring - [0.0, 0.0, below_m], ring])


def tray_place_candidates(
    T_base_grasp: np.ndarray,
    T_base_tray: np.ndarray,
    tray_size: Sequence[float],
    object_points_grasp: np.ndarray,
    *,
    wall_m: float = 0.006,
    drop_m: float = 0.01,
    margin_m: float = 0.02,
    step_m: float = 0.04,
    tilts_deg: Sequence[float] = (0.0,),
    tilted_drop_m: float = 0.05,
    pack: bool = False,
) -> list[np.ndarray]:
    """Release poses of ``grasp_link`` over the tray, in order of preference.

    Parameters
    ----------
    T_base_grasp : (4, 4)
        The grasp (base_link); release poses keep its orientation (then tilted, see ``tilts_deg``).
    T_base_tray : (4, 4)
        Tray frame in base_link: centre of the tray's bottom face, z up (as ``glassloc_sim`` trays).
    tray_size : (3,)
        Outer size (x, y, wall height) in the tray frame, metres.
    object_points_grasp : (N, 3)
        Points on the held object in ``grasp_link`` (mesh vertices, or :func:`ring_points` expressed in the
        grasp frame when the object is unknown); they set the release height and the footprint check.
    wall_m
        Tray floor and wall thickness.
    drop_m
        Height of the object's lowest point above the tray floor at release.
    margin_m
        The held object's footprint must stay this far inside the inner walls.
    step_m
        Grid spacing of the positions tried: from the tray centre outwards (nearest first), towards the robot
        and sideways, never away from the robot.
    tilts_deg
        Rotations (degrees) about the horizontal axis across the robot-to-tray direction, positive tipping the
        approach axis away from the robot; 0 keeps the grasp orientation. Tried in the order given.
    tilted_drop_m
        ``drop_m`` for tilted releases: a tilted hand's lower finger hangs below the object, so it lets go
        higher up.
    pack
        Order for filling the tray with several objects: far from the robot and lateral first (the corners
        away from the robot, then inwards), so each object leaves the near positions, the easiest to reach, to
        the next one. False: nearest the tray centre first.

    Returns
    -------
    list of (4, 4)
        Candidate release poses (base_link); empty if the object does not fit in the tray at all.
    """
    T_base_grasp = check_pose(T_base_grasp, "grasp pose")
    T_base_tray = check_pose(T_base_tray, "tray pose")
    sx, sy, _sz = (float(v) for v in tray_size)
    pts = np.asarray(object_points_grasp, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ArmInputError(f"object points must be (N, 3) finite, got shape {pts.shape}")
    if not (sx > 2 * wall_m and sy > 2 * wall_m and step_m > 0):
        raise ArmInputError("tray must be larger than twice its wall thickness, and step_m positive")
    centre = T_base_tray[:3, 3]
    u = centre[:2] / max(float(np.linalg.norm(centre[:2])), 1e-9)  # robot -> tray direction (base xy)
    axis = np.array([-u[1], u[0], 0.0])  # horizontal, across the robot-to-tray direction
    floor_z = (T_base_tray @ np.array([0.0, 0.0, wall_m, 1.0]))[2]
    half_x, half_y = sx / 2 - wall_m - margin_m, sy / 2 - wall_m - margin_m
    v = np.array([-u[1], u[0]])  # lateral direction in the tray plane
    along = np.arange(0.0, 0.5 * max(sx, sy) + 1e-9, step_m)  # towards the robot only: reach gets easier
    lateral = np.arange(0.0, 0.5 * max(sx, sy) + 1e-9, step_m)
    lateral = np.concatenate([[0.0], np.ravel(np.stack([lateral[1:], -lateral[1:]], axis=1))])
    if pack:
        offsets = sorted(((a, b) for a in along for b in lateral), key=lambda ab: (ab[0] - abs(ab[1]), ab[0]))
    else:
        offsets = sorted(((a, b) for a in along for b in lateral), key=lambda ab: (np.hypot(*ab), -ab[0]))
    T_tray_base = np.linalg.inv(T_base_tray)
    out = []
    for tilt in tilts_deg:
        R = pin.exp3(-math.radians(float(tilt)) * axis) @ T_base_grasp[:3, :3]
        rel = pts @ R.T  # object points relative to the grasp origin, base orientation
        for off_u, off_v in offsets:
            p = np.array([*(centre[:2] - off_u * u + off_v * v), 0.0])
            p[2] = floor_z + (drop_m if tilt == 0 else tilted_drop_m) - rel[:, 2].min()
            world = rel + p
            local = (T_tray_base[:3, :3] @ world.T).T + T_tray_base[:3, 3]
            if np.all(np.abs(local[:, 0]) <= half_x) and np.all(np.abs(local[:, 1]) <= half_y):
                T = np.eye(4)
                T[:3, :3] = R
                T[:3, 3] = p
                out.append(T)
    return out
