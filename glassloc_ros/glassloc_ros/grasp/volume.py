"""The Depth Likelihood Volume as the grasp detector sees it: an (X, Y, Z) grid on a world-frame pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glassloc_ros.grasp.errors import GraspInputError


@dataclass(frozen=True)
class LikelihoodVolume:
    """A DLV (GlassLoc eq. 1) on a regular grid, the layout of ``glassloc_msgs/DepthLikelihoodVolume``.

    Attributes
    ----------
    data : (X, Y, Z) float32
        Likelihood of a transparent surface per voxel, in [0, 1]; 0 where no viewpoint sees the voxel.
    T_world_grid : (4, 4) float64
        Pose of the grid in ``frame_id``: voxel (0, 0, 0) centre at the translation, grid axes along the columns.
    voxel_size_m : float
        Edge of a cubic voxel (metres).
    frame_id : str
        The world frame of the grid (and of every grasp found in it).
    """

    data: np.ndarray
    T_world_grid: np.ndarray
    voxel_size_m: float
    frame_id: str = "world"

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 3 or min(data.shape) < 2:
            raise GraspInputError(f"volume must be a 3-D (X, Y, Z) array with >= 2 voxels per axis, got {data.shape}")
        data = np.ascontiguousarray(data, dtype=np.float32)
        if not np.all(np.isfinite(data)):
            raise GraspInputError("volume contains NaN or infinite likelihoods")
        T = np.asarray(self.T_world_grid, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise GraspInputError("T_world_grid must be a finite 4x4 matrix")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise GraspInputError("T_world_grid rotation is not a proper rotation")
        if not (np.isfinite(self.voxel_size_m) and self.voxel_size_m > 0):
            raise GraspInputError(f"voxel_size_m must be positive and finite, got {self.voxel_size_m}")
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "T_world_grid", T)
        object.__setattr__(self, "voxel_size_m", float(self.voxel_size_m))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.data.shape)  # type: ignore[return-value]

    def world_to_index(self, p_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points (metres) -> (..., 3) fractional voxel indices (ix, iy, iz)."""
        p = np.asarray(p_world, dtype=np.float64) - self.T_world_grid[:3, 3]
        return p @ self.T_world_grid[:3, :3] / self.voxel_size_m

    def index_to_world(self, idx: np.ndarray) -> np.ndarray:
        """(..., 3) fractional voxel indices -> (..., 3) world points (metres)."""
        idx = np.asarray(idx, dtype=np.float64)
        return idx * self.voxel_size_m @ self.T_world_grid[:3, :3].T + self.T_world_grid[:3, 3]

    def bounds_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned world box (min, max) (metres) around the voxel centres."""
        n = np.array(self.shape) - 1
        corners = np.array([[i, j, k] for i in (0, n[0]) for j in (0, n[1]) for k in (0, n[2])], dtype=np.float64)
        pts = self.index_to_world(corners)
        return pts.min(axis=0), pts.max(axis=0)
