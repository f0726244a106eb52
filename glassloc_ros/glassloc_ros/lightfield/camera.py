"""The plenoptic camera model shared by the renderer, the Lytro decoder and the DLV builder.

A microlens light-field camera is modelled as a grid of parallel pinhole sub-aperture cameras. View (s, t)
(s = row, t = column, centre c = (n - 1) / 2) has its optical centre at ((t - c) b, (s - c) b, 0) in the
centre-view optical frame (x right, y down, z forward) and the same orientation and focal length. Its principal
point is shifted so that a point at the focal-plane depth Z_f lands on the same pixel in every view, as behind
a main lens focused at Z_f. A point seen at centre pixel (u, v) with depth Z then appears in view (s, t) at

    (u + (t - c) * D_x(Z), v + (s - c) * D_y(Z)),   D_x(Z) = fx * b * (1 / Z_f - 1 / Z)

(D_y with fy): the correspondence F of GlassLoc eq. 2. Depth Z is along the optical axis, not ray length.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class LightFieldCamera:
    """Intrinsics of the kept sub-aperture views (after the decoder's margin crop).

    Defaults are Lytro-like (first generation): 7x7 kept views of 320x320 pixels (328 decoded minus a 4 px
    margin), a 0.3 mm sub-aperture baseline and a focal plane at 0.5 m, giving sub-pixel disparities.
    """

    width: int = 320
    height: int = 320
    fx: float = 440.0
    fy: float = 440.0
    cx: float = 159.5
    cy: float = 159.5
    grid: int = 7
    baseline_m: float = 3.0e-4
    focal_plane_depth_m: float = 0.5

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.grid < 1 or self.grid % 2 == 0:
            raise ValueError(f"grid must be a positive odd number (a centre view exists), got {self.grid}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not (self.baseline_m > 0 and self.focal_plane_depth_m > 0):
            raise ValueError("baseline_m and focal_plane_depth_m must be positive")
        for name in ("fx", "fy", "cx", "cy", "baseline_m", "focal_plane_depth_m"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")

    @property
    def centre(self) -> int:
        """Index of the centre view along each grid axis."""
        return (self.grid - 1) // 2

    @property
    def num_views(self) -> int:
        return self.grid * self.grid

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the conventional name of the intrinsic matrix
        """(3, 3) centre-view intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def view_offsets(self) -> np.ndarray:
        """(grid, grid, 2) integer-valued (t - c, s - c) offsets of every view, in view steps."""
        steps = np.arange(self.grid, dtype=np.float64) - self.centre
        dt, ds = np.meshgrid(steps, steps)  # ds varies along rows (s), dt along columns (t)
        return np.stack([dt, ds], axis=-1)

    def view_centres(self) -> np.ndarray:
        """(grid, grid, 3) optical centres of the views in the centre optical frame (metres)."""
        off = self.view_offsets() * self.baseline_m
        return np.concatenate([off, np.zeros((*off.shape[:-1], 1))], axis=-1)

    def view_principal_points(self) -> np.ndarray:
        """(grid, grid, 2) principal points (cx, cy) of every view: shifted so disparity is 0 at Z_f."""
        off = self.view_offsets()
        shift = off * self.baseline_m / self.focal_plane_depth_m
        return np.stack([self.cx + self.fx * shift[..., 0], self.cy + self.fy * shift[..., 1]], axis=-1)

    def disparity_per_step(self, depth_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Pixel shift (x, y) per view step of a point at depth Z (metres): fx b (1/Z_f - 1/Z)."""
        inv = 1.0 / self.focal_plane_depth_m - 1.0 / np.asarray(depth_m, dtype=np.float64)
        return self.fx * self.baseline_m * inv, self.fy * self.baseline_m * inv

    def depth_from_disparity(self, disparity_x_px: np.ndarray | float) -> np.ndarray:
        """Inverse of :meth:`disparity_per_step` (x component)."""
        inv = 1.0 / self.focal_plane_depth_m - np.asarray(disparity_x_px, dtype=np.float64) / (
            self.fx * self.baseline_m
        )
        with np.errstate(divide="ignore"):
            return np.where(inv > 0, 1.0 / inv, np.inf)

    def depth_resolution(self, depth_m: float, *, pixel_error: float = 0.1) -> float:
        """Depth change that moves the outermost view's correspondence by ``pixel_error`` pixels.

        This is the depth resolution the light-field geometry allows at ``depth_m``: d(D)/dZ = fx b / Z^2,
        times the outermost view's ``centre`` steps.
        """
        return pixel_error * depth_m**2 / (self.centre * self.fx * self.baseline_m)

    def project(self, points_cam: np.ndarray, s: int | None = None, t: int | None = None) -> np.ndarray:
        """Project (..., 3) points of the centre optical frame into view (s, t) (default centre): (..., 2) px."""
        c = self.centre
        s = c if s is None else s
        t = c if t is None else t
        p = np.asarray(points_cam, dtype=np.float64)
        pp = self.view_principal_points()[s, t]
        x = p[..., 0] - (t - c) * self.baseline_m
        y = p[..., 1] - (s - c) * self.baseline_m
        z = p[..., 2]
        return np.stack([self.fx * x / z + pp[0], self.fy * y / z + pp[1]], axis=-1)

    def pixel_rays(self, s: int | None = None, t: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ray origins (3,) and directions (H, W, 3) with z = 1 through the pixel centres of view (s, t).

        Pixel (u, v) integer indices are pixel centres. Directions have unit z so ``origin + Z * dir`` is the
        point at depth Z.
        """
        c = self.centre
        s = c if s is None else s
        t = c if t is None else t
        pp = self.view_principal_points()[s, t]
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        d = np.stack([(u - pp[0]) / self.fx, (v - pp[1]) / self.fy, np.ones_like(u)], axis=-1)
        return self.view_centres()[s, t], d

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def scaled(cls, width: int, grid: int = 7) -> LightFieldCamera:
        """Square views of ``width`` px with the default camera's field of view (its focal length scaled by
        ``width`` / 320, the principal point at the centre): the Lytro emulator's camera at ``--width``."""
        f = cls.fx * width / cls.width
        c = (width - 1) / 2
        return cls(width=width, height=width, fx=f, fy=f, cx=c, cy=c, grid=grid)

    @classmethod
    def from_dict(cls, data: dict) -> LightFieldCamera:
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        return cls(**known)
