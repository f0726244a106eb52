"""Parallel-jaw gripper geometry in the GlassLoc grasp frame, and its collision boxes.

Grasp frame (GlassLoc IV-C, ``glassloc_msgs/Grasp``): x = approach, z = the direction the fingers close along,
y = z cross x; origin at the centre of the graspable cuboid, which is the centre of the closing region between
the finger pads. The defaults are the Fetch gripper of ``glassloc_ros.arm.description`` (finger boxes
0.06 x 0.026 x 0.014 m, 0..0.10 m opening, palm box 0.08 x 0.13 x 0.06 m behind the finger bases); a test checks
they agree. The wrist camera on top of the gripper is not modelled.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from glassloc_ros.grasp.errors import GraspInputError


@dataclass(frozen=True)
class GripperGeometry:
    """Dimensions of a two-finger parallel gripper (metres), all in the grasp frame.

    Attributes
    ----------
    max_opening_m : distance between the finger pads when fully open.
    finger_length_m : finger extent along x (approach); the fingers span x in [-L/2, L/2].
    finger_height_m : finger extent along y.
    finger_thickness_m : finger extent along z (closing direction), outside the opening.
    palm_depth_m, palm_height_m, palm_width_m : palm box extents along x, y, z; it sits behind x = -L/2.
    """

    max_opening_m: float = 0.10
    finger_length_m: float = 0.06
    finger_height_m: float = 0.026
    finger_thickness_m: float = 0.014
    palm_depth_m: float = 0.08
    palm_height_m: float = 0.06
    palm_width_m: float = 0.13

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise GraspInputError(f"gripper {key} must be positive and finite, got {value}")

    def boxes(self, width_m: float | None = None) -> np.ndarray:
        """Collision boxes (palm, finger +z, finger -z) as (3, 2, 3) [box, (min, max), xyz] in the grasp frame.

        ``width_m`` is the finger opening (default: fully open).
        """
        w = self.max_opening_m if width_m is None else float(width_m)
        fl, fh, ft = self.finger_length_m, self.finger_height_m, self.finger_thickness_m
        palm = [[-fl / 2 - self.palm_depth_m, -self.palm_height_m / 2, -self.palm_width_m / 2],
                [-fl / 2, self.palm_height_m / 2, self.palm_width_m / 2]]  # fmt: skip
        plus = [[-fl / 2, -fh / 2, w / 2], [fl / 2, fh / 2, w / 2 + ft]]
        minus = [[-fl / 2, -fh / 2, -w / 2 - ft], [fl / 2, fh / 2, -w / 2]]
        return np.array([palm, plus, minus], dtype=np.float64)

    def closing_region(self, width_m: float | None = None) -> np.ndarray:
        """The box swept by the finger pads while closing, (2, 3) (min, max) in the grasp frame."""
        w = self.max_opening_m if width_m is None else float(width_m)
        fl, fh = self.finger_length_m, self.finger_height_m
        return np.array([[-fl / 2, -fh / 2, -w / 2], [fl / 2, fh / 2, w / 2]])


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(B, 2, 3) boxes (min, max) -> (B, 8, 3) corner points."""
    lo, hi = boxes[:, 0], boxes[:, 1]
    sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=bool)  # (8, 3)
    return np.where(sel[None], hi[:, None], lo[:, None])


def check_poses(T: np.ndarray) -> np.ndarray:
    """Validate an (N, 4, 4) or (4, 4) array of rigid transforms; returns (N, 4, 4) float64."""
    T = np.asarray(T, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise GraspInputError(f"grasp poses must be (N, 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise GraspInputError("grasp poses contain NaN or infinite values")
    R = T[:, :3, :3]
    err = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(initial=0.0)
    if err > 1e-5 or np.any(np.linalg.det(R) <= 0):
        raise GraspInputError(f"grasp pose rotations are not proper rotations (orthogonality error {err:.2g})")
    return T


def table_collision(
    T_world_grasp: np.ndarray,
    gripper: GripperGeometry,
    *,
    table_height_m: float,
    margin_m: float = 0.0,
    width_m: float | None = None,
) -> np.ndarray:
    """Whether palm or fingers go below the horizontal table plane ``z = table_height_m`` (world frame).

    Parameters
    ----------
    T_world_grasp : (N, 4, 4) grasp poses in the world frame (z up).
    margin_m : clearance the gripper must keep above the table.

    Returns
    -------
    (N,) bool, True where any collision-box corner lies below ``table_height_m + margin_m``.
    """
    T = check_poses(T_world_grasp)
    corners = box_corners(gripper.boxes(width_m)).reshape(-1, 3)  # (24, 3)
    z = np.einsum("nj,kj->nk", T[:, 2, :3], corners) + T[:, 2, 3:4]
    return z.min(axis=1) < table_height_m + margin_m
