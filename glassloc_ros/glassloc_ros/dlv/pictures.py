"""PNG-ready pictures of a DLV: maximum-intensity projections and slices (uint8, scaled to a common peak).

Layout (the grid's x to the right, y up in ``xy`` pictures; z up in ``xz``/``yz`` pictures) so a person can open
them as-is; the node publishes the same arrays as mono8 ``sensor_msgs/Image`` and the benchmark writes them as
PNG (the paper's figure 5: slices before/after reflection suppression).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from glassloc_ros.dlv.grid import WorkspaceGrid


def to_u8(a: np.ndarray, peak: float | None = None) -> np.ndarray:
    """Scale to 0-255 by ``peak`` (default the array's maximum); NaN -> 0; C-contiguous uint8."""
    a = np.nan_to_num(np.asarray(a, dtype=np.float32))
    peak = float(a.max()) if peak is None and a.size else (peak or 0.0)
    scale = 255.0 / peak if peak > 0 else 0.0
    return np.ascontiguousarray(np.clip(np.round(a * scale), 0, 255).astype(np.uint8))


def projections(volume: np.ndarray, peak: float | None = None) -> dict[str, np.ndarray]:
    """Maximum-intensity projections of an (X, Y, Z) volume as uint8 images.

    ``mip_xy`` looks down z (rows = y from the top, columns = x), ``mip_xz`` along y (rows = z from the top),
    ``mip_yz`` along x (rows = z from the top, columns = y).
    """
    peak = float(volume.max()) if peak is None and volume.size else peak
    return {
        "mip_xy": to_u8(volume.max(axis=2).T[::-1], peak),
        "mip_xz": to_u8(volume.max(axis=1).T[::-1], peak),
        "mip_yz": to_u8(volume.max(axis=0).T[::-1], peak),
    }


def height_slice_indices(grid: WorkspaceGrid, heights_m: Sequence[float]) -> list[int]:
    """Grid z indices nearest to world heights (metres) on an axis-aligned grid; out-of-range heights raise."""
    out = []
    for h in heights_m:
        iz = round(float(grid.world_to_index(np.array([0.0, 0.0, float(h)]))[2]))
        if not 0 <= iz < grid.shape[2]:
            raise ValueError(f"slice height {h} m lies outside the grid (z indices 0..{grid.shape[2] - 1})")
        out.append(iz)
    return out


def height_slices(
    volume: np.ndarray, grid: WorkspaceGrid, heights_m: Sequence[float], peak: float | None = None
) -> list[np.ndarray]:
    """Horizontal (constant z) slices at world heights as uint8 (rows = y from the top, columns = x)."""
    peak = float(volume.max()) if peak is None and volume.size else peak
    return [to_u8(volume[:, :, iz].T[::-1], peak) for iz in height_slice_indices(grid, heights_m)]


def vertical_slice(volume: np.ndarray, iy: int, peak: float | None = None) -> np.ndarray:
    """The x-z slice at grid row ``iy`` as uint8 (rows = z from the top, columns = x)."""
    return to_u8(volume[:, int(iy), :].T[::-1], peak)
