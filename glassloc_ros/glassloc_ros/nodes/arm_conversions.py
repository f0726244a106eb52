"""Message <-> core conversions of the arm executor: request poses, trajectories, gripper commands, the bridge's
object markers.

Each function takes or returns core types (numpy (4, 4) poses in base_link, :class:`~glassloc_ros.arm.Obstacle`,
:class:`~glassloc_ros.arm.trajectory.JointTrajectory`) on one side and ROS messages on the other; nothing here
talks to the middleware.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from glassloc_ros.arm import FINGER_JOINTS, ArmInputError, Obstacle
from glassloc_ros.arm.description import FINGER_MAX_M
from glassloc_ros.arm.trajectory import JointTrajectory
from glassloc_ros.nodes.conversions import checked_pose_to_matrix, pose_to_matrix


def request_pose(pose: Any, what: str) -> np.ndarray:
    """A request's geometry_msgs/Pose as (4, 4), or ArmInputError naming ``what`` and the problem."""
    try:
        return checked_pose_to_matrix(pose, what)
    except ValueError as err:
        raise ArmInputError(str(err)) from err


def duration_msg(t: float) -> Duration:
    """Seconds as builtin_interfaces/Duration."""
    sec = int(t)
    return Duration(sec=sec, nanosec=round((t - sec) * 1e9))


def trajectory_to_msg(traj: JointTrajectory) -> JointTrajectoryMsg:
    """A sampled core trajectory as trajectory_msgs/JointTrajectory (positions, velocities, accelerations)."""
    msg = JointTrajectoryMsg(joint_names=list(traj.joint_names))
    for t, p, v, a in zip(traj.times, traj.positions, traj.velocities, traj.accelerations, strict=True):
        msg.points.append(
            JointTrajectoryPoint(
                positions=p.tolist(), velocities=v.tolist(), accelerations=a.tolist(), time_from_start=duration_msg(t)
            )
        )
    return msg


def gripper_command_msg(width_m: float, force_n: float) -> JointTrajectoryMsg:
    """A one-point gripper command: each finger at half ``width_m`` (clipped to [0, FINGER_MAX_M]) with
    ``force_n`` newtons as its effort."""
    f = float(np.clip(width_m / 2, 0.0, FINGER_MAX_M))
    pt = JointTrajectoryPoint(positions=[f, f], effort=[float(force_n)] * 2, time_from_start=duration_msg(0.0))
    return JointTrajectoryMsg(joint_names=list(FINGER_JOINTS), points=[pt])


def markers_to_objects(
    msg: MarkerArray, base_frame: str, *, world_frame: str = "", T_world_base: np.ndarray | None = None
) -> dict[str, Obstacle]:
    """Bounding shapes (base_link) from an object array (the bridge's ``sim/object_poses``, the grasp detector's
    ``perceived_objects``): per object key (``ns``) the marker with id 1 (CYLINDER: scale (2 r, 2 r, h); CUBE:
    scale = size, pose at the shape's centre). The markers' frame is ``base_frame``, one that the array places
    base_link in (``ns`` = ``base_frame``, id 0), or ``world_frame`` when ``T_world_base`` is given."""
    T_f_base = np.eye(4)
    frames = {m.header.frame_id for m in msg.markers}
    if frames and frames != {base_frame}:
        base = [m for m in msg.markers if m.ns == base_frame and m.id == 0]
        if len(frames) == 1 and base:
            T_f_base = pose_to_matrix(base[0].pose)
        elif world_frame and frames == {world_frame} and T_world_base is not None:
            T_f_base = np.asarray(T_world_base, dtype=np.float64)
        else:
            raise ArmInputError(f"object markers in {sorted(frames)} without a '{base_frame}' pose marker")
    T_base_f = np.linalg.inv(T_f_base)
    out = {}
    for m in msg.markers:
        if m.id != 1 or m.ns == base_frame or m.action != Marker.ADD:
            continue
        T = T_base_f @ pose_to_matrix(m.pose)
        if m.type == Marker.CYLINDER:
            out[m.ns] = Obstacle(m.ns, "cylinder", (m.scale.x / 2, m.scale.z), T)
        elif m.type == Marker.CUBE:
            out[m.ns] = Obstacle(m.ns, "box", (m.scale.x, m.scale.y, m.scale.z), T)
    return out


def base_pose_from_markers(msg: MarkerArray, base_frame: str, world_frame: str, topic: str) -> np.ndarray:
    """(4, 4) T_world_base from the bridge's ``base_frame`` pose marker (ns ``base_frame``, id 0) on ``topic``;
    ArmInputError if the array has none or it is in another frame than ``world_frame`` ("" counts as world)."""
    for m in msg.markers:
        if m.ns == base_frame and m.id == 0:
            if m.header.frame_id not in ("", world_frame):
                raise ArmInputError(
                    f"the '{base_frame}' marker is in '{m.header.frame_id}', not the world frame '{world_frame}'"
                )
            return pose_to_matrix(m.pose)
    raise ArmInputError(f"{topic} carries no '{base_frame}' pose marker (ns '{base_frame}', id 0)")


def box_obstacle(name: str, min_max: list[float], T_world_base: np.ndarray) -> Obstacle | None:
    """The world-frame box ``[x_min, y_min, z_min, x_max, y_max, z_max]`` as a base_link obstacle; None when the
    box is empty (all six equal: off). ArmInputError for any other malformed box."""
    v = np.asarray(min_max, dtype=np.float64)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ArmInputError(f"{name} must be six finite numbers (min xyz, max xyz), got {list(min_max)}")
    if np.all(v == v[0]):
        return None
    lo, hi = v[:3], v[3:]
    if np.any(hi <= lo):
        raise ArmInputError(f"{name}: every max must exceed its min, got {list(min_max)}")
    T = np.eye(4)
    T[:3, 3] = (lo + hi) / 2
    return Obstacle(name, "box", tuple(float(d) for d in hi - lo), np.linalg.inv(T_world_base) @ T)
