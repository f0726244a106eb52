"""The world-frame workspace grid the DLV is defined on, and the per-viewpoint depth hypotheses.

Array layout matches ``glassloc_msgs/DepthLikelihoodVolume``: a volume is ``(size_x, size_y, size_z)`` float32 in
C order, voxel (ix, iy, iz) centred at ``T_world_grid @ [ix, iy, iz] * voxel_size_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from glassloc_ros.dlv.errors import DLVInputError

SPACINGS = ("inverse", "linear")


@dataclass(frozen=True)
class WorkspaceGrid:
    """A regular grid of cubic voxels in the world frame.

    Attributes
    ----------
    T_world_grid : (4, 4) float64
        Pose of the grid: voxel (0, 0, 0) centre at the translation, grid axes along the rotation columns.
    voxel_size_m : float
        Edge length of a voxel (metres).
    shape : (3,) tuple of int
        Number of voxels along the grid's x, y, z axes.
    """

    T_world_grid: np.ndarray
    voxel_size_m: float
    shape: tuple[int, int, int]
    frame_id: str = "world"

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_grid, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DLVInputError("grid pose must be a finite 4x4 matrix")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise DLVInputError("grid pose rotation is not a proper rotation")
        if not (np.isfinite(self.voxel_size_m) and self.voxel_size_m > 0):
            raise DLVInputError(f"voxel_size_m must be positive and finite, got {self.voxel_size_m}")
        shape = tuple(int(n) for n in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise DLVInputError(f"grid shape must be three positive integers, got {self.shape}")
        object.__setattr__(self, "T_world_grid", T)
        object.__setattr__(self, "shape", shape)

    @classmethod
    def from_box(
        cls, box_min: np.ndarray, box_max: np.ndarray, voxel_size_m: float, *, frame_id: str = "world"
    ) -> WorkspaceGrid:
        """Axis-aligned grid filling the world box [box_min, box_max] (metres) with voxel centres inside it."""
        lo = np.asarray(box_min, dtype=np.float64).reshape(3)
        hi = np.asarray(box_max, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise DLVInputError(f"workspace box must satisfy min < max (finite), got min={lo}, max={hi}")
        if not (np.isfinite(voxel_size_m) and voxel_size_m > 0):
            raise DLVInputError(f"voxel_size_m must be positive and finite, got {voxel_size_m}")
        n = np.maximum(1, np.floor((hi - lo) / voxel_size_m + 1e-6)).astype(int)
        T = np.eye(4)
        T[:3, 3] = lo + 0.5 * voxel_size_m
        return cls(T, float(voxel_size_m), (int(n[0]), int(n[1]), int(n[2])), frame_id)

    @property
    def num_voxels(self) -> int:
        return int(np.prod(self.shape))

    def index_to_world(self, idx: np.ndarray) -> np.ndarray:
        """(..., 3) fractional voxel indices -> (..., 3) world points (metres)."""
        idx = np.asarray(idx, dtype=np.float64)
        return idx * self.voxel_size_m @ self.T_world_grid[:3, :3].T + self.T_world_grid[:3, 3]

    def world_to_index(self, p_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) fractional voxel indices."""
        p = np.asarray(p_world, dtype=np.float64) - self.T_world_grid[:3, 3]
        return p @ self.T_world_grid[:3, :3] / self.voxel_size_m

    def voxel_centres(self) -> np.ndarray:
        """(nx, ny, nz, 3) world coordinates of all voxel centres (small grids only: tests, reference)."""
        ii = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), axis=-1)
        return self.index_to_world(ii)

    def corners(self) -> np.ndarray:
        """(8, 3) world coordinates of the outermost voxel centres."""
        ext = np.array(self.shape) - 1
        c = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64) * ext
        return self.index_to_world(c)


@dataclass(frozen=True)
class DepthHypotheses:
    """K depth hypotheses (metres, along the optical axis) of one viewpoint's cost volume.

    ``spacing="inverse"`` spaces them uniformly in inverse depth, i.e. uniformly in disparity, so every step moves
    each sub-aperture's correspondence by the same number of pixels (the natural sampling of a light field);
    ``"linear"`` spaces them uniformly in depth. ``index`` maps a depth to its fractional hypothesis index.
    """

    z_min: float
    z_max: float
    count: int
    spacing: str = "inverse"
    depths: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.spacing not in SPACINGS:
            raise DLVInputError(f"depth spacing must be one of {SPACINGS}, got {self.spacing!r}")
        if int(self.count) < 2:
            raise DLVInputError(f"need at least 2 depth hypotheses, got {self.count}")
        if not (np.isfinite(self.z_min) and np.isfinite(self.z_max) and 0 < self.z_min < self.z_max):
            raise DLVInputError(f"depth range must satisfy 0 < z_min < z_max, got [{self.z_min}, {self.z_max}]")
        k = np.arange(int(self.count), dtype=np.float64) / (int(self.count) - 1)
        if self.spacing == "linear":
            d = self.z_min + k * (self.z_max - self.z_min)
        else:
            inv = 1.0 / self.z_min + k * (1.0 / self.z_max - 1.0 / self.z_min)
            d = 1.0 / inv
        object.__setattr__(self, "count", int(self.count))
        object.__setattr__(self, "depths", d)

    def index(self, z: np.ndarray) -> np.ndarray:
        """Fractional hypothesis index of depth(s) ``z`` (metres); outside [0, K-1] means out of range."""
        z = np.asarray(z, dtype=np.float64)
        if self.spacing == "linear":
            t = (z - self.z_min) / (self.z_max - self.z_min)
        else:
            with np.errstate(divide="ignore"):
                t = (1.0 / self.z_min - 1.0 / z) / (1.0 / self.z_min - 1.0 / self.z_max)
        return t * (self.count - 1)

    def index_coefficients(self) -> tuple[float, float, bool]:
        """(a, b, inverse) such that index = a + b * (1/z if inverse else z): lets torch code map depths."""
        n = self.count - 1
        if self.spacing == "linear":
            b = n / (self.z_max - self.z_min)
            return -self.z_min * b, b, False
        den = 1.0 / self.z_min - 1.0 / self.z_max
        return n / (self.z_min * den), -n / den, True
