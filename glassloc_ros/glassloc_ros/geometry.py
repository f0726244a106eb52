"""Small rigid-transform helpers shared by the core (quaternions are (x, y, z, w), as in ROS messages)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation


def matrix_from_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """(4,) quaternion (x, y, z, w) -> (3, 3) rotation. Raises ValueError for a zero or non-finite quaternion."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q.tolist()} is zero or not finite")
    return Rotation.from_quat(q / n).as_matrix()


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion (x, y, z, w) with w >= 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return -q if q[3] < 0 else q


def check_transform(
    T: np.ndarray, what: str = "pose", *, error: type[ValueError] = ValueError, atol: float = 1e-6
) -> np.ndarray:
    """Validate a (4, 4) rigid transform (finite, proper rotation, [0 0 0 1] last row); return it as float64.

    ``error`` is the ValueError subclass to raise, so each capability keeps its own typed error.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise error(f"{what} must be a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise error(f"{what} contains NaN or infinite values")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=atol) or np.linalg.det(R) < 0:
        raise error(f"{what} rotation is not a proper rotation matrix")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise error(f"{what} last row must be [0, 0, 0, 1]")
    return T


def make_transform(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """Build a (4, 4) homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def yaw_transform(yaw: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) turn of ``yaw`` radians about z, then translation ``t`` (a base on the floor, a tray on a table)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), t)


def transform_from_pose_list(values, what: str = "pose") -> np.ndarray:
    """[x, y, z, qx, qy, qz, qw] (a ROS parameter) -> (4, 4); raises ValueError naming ``what``."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (7,) or not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) < 1e-9:
        raise ValueError(f"{what} must be [x, y, z, qx, qy, qz, qw] with a non-zero quaternion, got {values}")
    return make_transform(matrix_from_quaternion(v[3:]), v[:3])


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_cam of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``.

    Looking along ``up`` (straight down at a table), the image's "up" becomes the world x axis (the robot's
    forward direction). Raises ValueError for non-finite input or coinciding eye and target.
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    if eye.shape != (3,) or target.shape != (3,) or not (np.all(np.isfinite(eye)) and np.all(np.isfinite(target))):
        raise ValueError("eye and target must be finite 3-vectors")
    z = target - eye
    if np.linalg.norm(z) < 1e-6:
        raise ValueError("eye and target coincide")
    z /= np.linalg.norm(z)
    if abs(float(np.dot(up, z))) > 0.999 * np.linalg.norm(up):
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def tray_parts(size: tuple[float, float, float], wall_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """An open tray's floor and four walls as boxes: (size (3,), centre (3,)) in the tray frame, whose origin is
    the centre of the bottom face (z up). ``size`` is the outer (x, y, wall height), ``wall_m`` the floor and
    wall thickness (metres)."""
    sx, sy, sz = (float(v) for v in size)
    w = float(wall_m)
    return [
        (np.array([sx, sy, w]), np.array([0.0, 0.0, w / 2])),
        (np.array([w, sy, sz]), np.array([sx / 2 - w / 2, 0.0, sz / 2])),
        (np.array([w, sy, sz]), np.array([-sx / 2 + w / 2, 0.0, sz / 2])),
        (np.array([sx - 2 * w, w, sz]), np.array([0.0, sy / 2 - w / 2, sz / 2])),
        (np.array([sx - 2 * w, w, sz]), np.array([0.0, -sy / 2 + w / 2, sz / 2])),
    ]
