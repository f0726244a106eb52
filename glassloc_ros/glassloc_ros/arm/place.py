"""Release poses over a tray that the arm can reach (ROS-free). The tray of the paper's scenes sits at the far side of
the table, about 1.04 m in front of the Fetch's base: its centre is within reach for side grasps of upright cups,
but not for a top-down grasp (the wrist would have to be 1.3 m out). :func:`tray_place_candidates` lists release
poses in order of preference: upright first (the grasp's own orientation), from the tray centre towards the robot
while the held object stays inside the tray's inner walls (and sideways, to keep the arm clear of objects on the
table); then the same with the gripper tilted about the horizontal axis across the robot-to-tray direction (only
when the caller allows tilts, e.g. for a flat object held from above). Then all of that again with the hand and the
held object turned about the base's vertical axis through the grasp origin (``yaws_deg``, when the caller allows
it): an object that rests on the tray floor rests the same way turned about the vertical, and a grasp that is fine
on the table (e.g. approaching the cup from the side, across the robot) may need a wrist orientation over the
far-away tray that the Fetch cannot reach, while the same grasp turned to point away from the robot is reachable.
Each pose puts the held object's lowest point ``drop_m`` above the tray floor. The planner takes the first candidate
that plans.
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


#: Spacing (m) of the tray's release positions, along and across.
PLACE_STEP_M = 0.04

#: Turns (degrees) about the vertical tried for tray releases, after the grasp's own heading (0): the 45-degree grid
#: puts one of them within 22.5 degrees of any heading; the Fetch reaches the tray centre 1.04 m out with the
#: approach within about 30 degrees of the robot-to-tray direction (45 degrees 8 cm nearer the robot).
PLACE_YAWS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)


def release_yaws(
    T_base_grasp: np.ndarray,
    T_base_tray: np.ndarray,
    yaws_deg: Sequence[float] = PLACE_YAWS_DEG,
    *,
    max_heading_deg: float = 90.0,
    vertical_deg: float = 20.0,
) -> tuple[float, ...]:
    """Turns for :func:`tray_place_candidates`, most promising first: 0 (the grasp's own heading, so the
    candidates without turns come first, as before), then the others by how far they leave the approach's
    horizontal heading from the robot-to-tray direction (a forward-pointing hand reaches farthest).

    Parameters
    ----------
    T_base_grasp, T_base_tray : (4, 4)
        The grasp (``grasp_link``, approach along x) and the tray's frame, base_link.
    yaws_deg
        The turns to choose from (degrees, about base z).
    max_heading_deg
        Turns that leave the approach's heading more than this from the robot-to-tray direction are dropped (the
        hand would point back towards the robot over the tray; never reachable at the paper's tray distance).
        0 itself is always kept.
    vertical_deg
        An approach within this of vertical has no heading to speak of (a turn only rolls the hand about its
        approach axis): every turn is kept, in the order given.

    Returns
    -------
    tuple of float
        Degrees; starts with 0.0.
    """
    T_base_grasp = check_pose(T_base_grasp, "grasp pose")
    T_base_tray = check_pose(T_base_tray, "tray pose")
    if not (0.0 <= max_heading_deg <= 180.0 and 0.0 <= vertical_deg <= 90.0):
        raise ArmInputError("max_heading_deg must be in [0, 180] and vertical_deg in [0, 90]")
    ys = [float(y) for y in yaws_deg]
    if not all(math.isfinite(y) for y in ys):
        raise ArmInputError(f"yaws must be finite degrees, got {ys}")
    others = [y for y in ys if abs((y + 180.0) % 360.0 - 180.0) > 1e-9]
    a = T_base_grasp[:3, 0]
    if math.hypot(a[0], a[1]) <= math.sin(math.radians(vertical_deg)):
        return (0.0, *others)
    c = T_base_tray[:2, 3]
    heading = math.atan2(a[1], a[0]) - math.atan2(c[1], c[0])  # approach heading relative to robot -> tray

    def off(y: float) -> float:
        return abs((math.degrees(heading) + y + 180.0) % 360.0 - 180.0)

    return (0.0, *sorted((y for y in others if off(y) <= max_heading_deg + 1e-9), key=off))


def tray_place_candidates(
    T_base_grasp: np.ndarray,
    T_base_tray: np.ndarray,
    tray_size: Sequence[float],
    object_points_grasp: np.ndarray,
    *,
    wall_m: float = 0.006,
    drop_m: float = 0.01,
    margin_m: float = 0.02,
    step_m: float = PLACE_STEP_M,
    tilts_deg: Sequence[float] = (0.0,),
    tilted_drop_m: float = 0.05,
    pack: bool = False,
    yaws_deg: Sequence[float] = (0.0,),
) -> list[np.ndarray]:
    """Release poses of ``grasp_link`` over the tray, in order of preference.

    Parameters
    ----------
    T_base_grasp : (4, 4)
        The grasp (base_link); release poses keep its orientation (then tilted, see ``tilts_deg``, and turned,
        see ``yaws_deg``).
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
    yaws_deg
        Turns (degrees, counter-clockwise seen from above) of the hand and the held object about the base z
        axis through the grasp origin, applied before the tilt; 0 keeps the grasp's heading. The object's points
        turn with it, so the footprint check and the release height use the turned points. Tried in the order
        given, each with every tilt and position (a yaw-major order: with ``(0.0, ...)`` the yaw-0 candidates
        come first, exactly as without turns); duplicates (modulo 360) are tried once. :func:`release_yaws`
        chooses and orders them for a grasp.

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
    yaws: list[float] = []
    for yaw in yaws_deg:
        yaw = float(yaw)
        if not math.isfinite(yaw):
            raise ArmInputError(f"yaws must be finite degrees, got {list(yaws_deg)}")
        if all(abs((yaw - y + 180.0) % 360.0 - 180.0) > 1e-9 for y in yaws):
            yaws.append(yaw)
    out = []
    for yaw, tilt in ((y, t) for y in yaws for t in tilts_deg):
        R_yaw = pin.exp3(np.array([0.0, 0.0, math.radians(yaw)]))
        R = pin.exp3(-math.radians(float(tilt)) * axis) @ R_yaw @ T_base_grasp[:3, :3]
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
