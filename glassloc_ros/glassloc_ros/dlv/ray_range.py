"""Each centre pixel's depth hypotheses that fusion can read: the part of its ray inside the workspace.

A viewpoint's hypotheses span the nearest to the farthest workspace point it sees (``builder.hypotheses_for``),
but one pixel's ray crosses the workspace box for only part of that span (about three quarters of it for the
benchmark's viewpoints), and eq. 1 never reads the rest. With ``DLVConfig.ray_range = "workspace"`` the cost
kernel skips those depths and eq. 3 normalises each ray over its own range (``cost.normalise``).

The range of pixel (u, v) is every hypothesis that a trilinear read of fusion (``fusion.fuse``) can touch from a
voxel centre of the grid: a voxel centre P projects to a continuous (u', v', k') and fusion reads the pixels
floor/ceil of (u', v') at the hypotheses floor/ceil of k'. Such a pixel's ray passes P at P's depth within
``depth * sqrt(1/fx^2 + 1/fy^2)`` (less than a pixel in u and in v). So the range is the ray's depth interval
inside the hull of the voxel centres grown by that distance at the farthest hypothesis, widened to the enclosing
hypotheses (floor of its near end, ceil of its far end). Computed per pixel by the slab method, in the grid's own
axes (it may be rotated).
"""

from __future__ import annotations

import numpy as np

from glassloc_ros.dlv.grid import DepthHypotheses, WorkspaceGrid
from glassloc_ros.lightfield import LightFieldCamera

RAY_RANGES = ("viewpoint", "workspace")
# Cost-window radius (px) that workspace-ranged cost volumes support at least (re-fusing with windows up to 9 px).
RANGE_MARGIN_PX = 4


def workspace_ray_ranges(
    camera: LightFieldCamera, T_world_cam: np.ndarray, hypotheses: DepthHypotheses, grid: WorkspaceGrid
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel half-open hypothesis ranges ``[lo, hi)`` inside the workspace, two (H, W) int64 arrays.

    ``lo >= hi`` where the pixel's ray misses the workspace (no voxel's read reaches it).
    """
    H, W = camera.height, camera.width
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1)
    T = np.asarray(T_world_cam, dtype=np.float64)
    R_g, t_g = grid.T_world_grid[:3, :3], grid.T_world_grid[:3, 3]
    # Grid coordinates (metres from voxel 0's centre, along the grid axes) of the point at depth d: d * g + h.
    g = rays_cam @ T[:3, :3].T @ R_g  # (H, W, 3)
    h = (T[:3, 3] - t_g) @ R_g  # (3,)
    # (1 + 1e-3) and 1e-6 m, and 1e-3 of a hypothesis below: slack for the float32 projections of the torch fusion.
    grow = float(hypotheses.depths[-1]) * np.hypot(1.0 / camera.fx, 1.0 / camera.fy) * (1 + 1e-3) + 1e-6
    box_lo = np.full(3, -grow)
    box_hi = (np.asarray(grid.shape, dtype=np.float64) - 1.0) * grid.voxel_size_m + grow
    near = np.full((H, W), float(hypotheses.depths[0]))
    far = np.full((H, W), float(hypotheses.depths[-1]))
    for axis in range(3):
        ga = g[..., axis]
        moving = np.abs(ga) > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (box_lo[axis] - h[axis]) / ga
            t1 = (box_hi[axis] - h[axis]) / ga
        enter, leave = np.minimum(t0, t1), np.maximum(t0, t1)
        inside_always = (box_lo[axis] <= h[axis]) & (h[axis] <= box_hi[axis])
        near = np.where(moving, np.maximum(near, enter), np.where(inside_always, near, np.inf))
        far = np.where(moving, np.minimum(far, leave), np.where(inside_always, far, -np.inf))
    hit = near <= far
    K = hypotheses.count
    with np.errstate(invalid="ignore"):
        lo = np.floor(hypotheses.index(np.where(hit, near, hypotheses.z_min)) - 1e-3)
        hi = np.ceil(hypotheses.index(np.where(hit, far, hypotheses.z_min)) + 1e-3) + 1
    lo = np.clip(lo, 0, K).astype(np.int64)
    hi = np.clip(hi, 0, K).astype(np.int64)
    return np.where(hit, lo, 0), np.where(hit, hi, 0)


def row_ranges(lo: np.ndarray, hi: np.ndarray, margin_px: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-row union ``[row_lo, row_hi)`` of the pixels' ranges within ``margin_px`` rows, two (H,) int64 arrays.

    What the cost kernel computes for each row: a row's every pixel at every depth of the union, so a cost window
    of up to ``2 margin_px + 1`` pixels finds its neighbours' costs at each depth of a pixel's own range.
    """
    empty = hi <= lo
    row_lo = np.where(empty, count, lo).min(axis=1)
    row_hi = np.where(empty, 0, hi).max(axis=1)
    H = lo.shape[0]
    out_lo, out_hi = row_lo.copy(), row_hi.copy()
    for shift in range(1, margin_px + 1):
        out_lo[shift:] = np.minimum(out_lo[shift:], row_lo[: H - shift])
        out_lo[: H - shift] = np.minimum(out_lo[: H - shift], row_lo[shift:])
        out_hi[shift:] = np.maximum(out_hi[shift:], row_hi[: H - shift])
        out_hi[: H - shift] = np.maximum(out_hi[: H - shift], row_hi[shift:])
    return out_lo.astype(np.int64), out_hi.astype(np.int64)


def in_range_mask(ranges: tuple[np.ndarray, np.ndarray], count: int) -> np.ndarray:
    """(K, H, W) bool: hypothesis k lies in its pixel's range."""
    k = np.arange(count)[:, None, None]
    return (k >= ranges[0][None]) & (k < ranges[1][None])
