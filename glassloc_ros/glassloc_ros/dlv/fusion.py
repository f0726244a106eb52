"""Multi-view fusion over a world grid (GlassLoc eq. 1) and sampling of a volume along camera rays.

For grid point p and viewpoint i, ``rho_{v_i}(p)`` is the centre-view ray through p: p is transformed into the
viewpoint's centre optical frame, projected to its pixel (u, v) and depth Z (optical axis) and Z is mapped to the
fractional depth-hypothesis index. The viewpoint's along-ray likelihood volume (eq. 3, or its per-ray
distribution option) is interpolated trilinearly at (k, v, u) and the contributions are summed over viewpoints
(``mode="mean"``, an option, divides by the number of viewpoints that see the point).

Frustum handling (explicit): a viewpoint contributes 0 to a point that lies behind it, projects outside
[0, W-1] x [0, H-1] (pixel centres) or has a depth outside the viewpoint's hypothesis range; such points are not
clamped to the border. ``seen`` counts, per voxel, the viewpoints that did contribute.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from glassloc_ros.dlv import kernels
from glassloc_ros.dlv.grid import DepthHypotheses, WorkspaceGrid
from glassloc_ros.lightfield import LightFieldCamera

FUSIONS = ("sum", "mean")


@dataclass
class ViewProjection:
    """What fusion needs from one viewpoint: its camera, pose and depth hypotheses."""

    camera: LightFieldCamera
    T_world_cam: np.ndarray
    hypotheses: DepthHypotheses


def project_points(
    view: ViewProjection, p_world: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(M, 3) float32 world points -> centre-view (u, v) pixels, fractional depth index and validity mask."""
    T_cw = np.linalg.inv(view.T_world_cam)
    R = torch.as_tensor(T_cw[:3, :3], dtype=p_world.dtype, device=p_world.device)
    t = torch.as_tensor(T_cw[:3, 3], dtype=p_world.dtype, device=p_world.device)
    pc = p_world @ R.T + t
    return _project_cam(view, pc)


def _project_cam(
    view: ViewProjection, pc: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    cam, hyp = view.camera, view.hypotheses
    Z = pc[:, 2]
    front = Z > 1e-6
    Zs = torch.where(front, Z, torch.ones_like(Z))
    u = cam.fx * pc[:, 0] / Zs + cam.cx
    v = cam.fy * pc[:, 1] / Zs + cam.cy
    a, b, inverse = hyp.index_coefficients()
    k = a + b * (1.0 / Zs if inverse else Zs)
    valid = (
        front
        & (u >= 0)
        & (u <= cam.width - 1)
        & (v >= 0)
        & (v <= cam.height - 1)
        & (k >= -1e-4)
        & (k <= hyp.count - 1 + 1e-4)
    )
    return u, v, k, valid


def trilinear(volume: torch.Tensor, k: torch.Tensor, v: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Trilinear sample of a (K, H, W) volume at fractional (k, v, u) (M,) inside its index box."""
    K, H, W = volume.shape
    coords = torch.stack(
        [2.0 * u / max(W - 1, 1) - 1.0, 2.0 * v / max(H - 1, 1) - 1.0, 2.0 * k / max(K - 1, 1) - 1.0], dim=-1
    )
    out = torch.nn.functional.grid_sample(
        volume[None, None], coords.reshape(1, 1, 1, -1, 3), mode="bilinear", padding_mode="border", align_corners=True
    )
    return out.reshape(-1)


def _slab_points(grid: WorkspaceGrid, x0: int, x1: int, device: torch.device) -> torch.Tensor:
    """World points of voxels with ix in [x0, x1), C order over (x, y, z): (n, 3) float32."""
    ny, nz = grid.shape[1], grid.shape[2]
    ix = torch.arange(x0, x1, device=device, dtype=torch.float32)
    iy = torch.arange(ny, device=device, dtype=torch.float32)
    iz = torch.arange(nz, device=device, dtype=torch.float32)
    idx = torch.stack(torch.meshgrid(ix, iy, iz, indexing="ij"), dim=-1).reshape(-1, 3)
    M = torch.as_tensor(grid.T_world_grid[:3, :3] * grid.voxel_size_m, dtype=torch.float32, device=device)
    t = torch.as_tensor(grid.T_world_grid[:3, 3], dtype=torch.float32, device=device)
    return idx @ M.T + t


def fuse(
    normalised: list[torch.Tensor],
    views: list[ViewProjection],
    grid: WorkspaceGrid,
    *,
    voxel_chunk: int = 2_000_000,
    progress: Callable[[str], None] | None = None,
    mode: str = "sum",
    kernel: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 over every voxel of ``grid``.

    Parameters
    ----------
    normalised : list of (K_i, H_i, W_i) float32 tensors
        Eq. 3 volumes of each viewpoint (all on one device).
    views : list of ViewProjection
        Matching cameras, poses and hypotheses.
    grid : WorkspaceGrid
    voxel_chunk : int
        Voxels processed at once (bounds working memory to about 60 bytes per voxel).
    mode : {"sum", "mean"}
        "sum" is eq. 1; "mean" divides by the number of viewpoints that see the voxel (not the paper; an option).
    kernel : {"auto", "numba", "torch"}
        "numba" (CPU volumes): one fused pass per viewpoint (projection in float64 from the voxel index, frustum
        test, trilinear sample) with no point/index temporaries; "torch": slabs of world points through
        ``grid_sample`` (any device). "auto": numba on CPU when it imports. The two agree to float32 rounding
        (a voxel exactly on a frustum boundary may fall on the other side of it).

    Returns
    -------
    volume : (nx, ny, nz) float32
        ``L(p) = sum_i f_i(p)``; 0 where no viewpoint sees p.
    seen : (nx, ny, nz) uint8
        Number of viewpoints whose frustum and depth range contain p.
    """
    if mode not in FUSIONS:
        raise ValueError(f"mode must be one of {FUSIONS}, got {mode!r}")
    if len(normalised) != len(views) or not views:
        raise ValueError("need one normalised volume per viewpoint, at least one")
    if kernel not in ("auto", "numba", "torch"):
        raise ValueError(f"kernel must be 'auto', 'numba' or 'torch', got {kernel!r}")
    device = normalised[0].device
    cpu = all(F.device.type == "cpu" for F in normalised)
    if kernel == "numba" and not (cpu and kernels.available()):
        raise ValueError("kernel 'numba' needs CPU volumes and numba installed")
    nx, ny, nz = grid.shape
    out = np.zeros(grid.shape, dtype=np.float32)
    seen = np.zeros(grid.shape, dtype=np.uint8)
    if kernel != "torch" and cpu and kernels.available():
        for F, view in zip(normalised, views, strict=True):
            cam = view.camera
            kernels.fuse_view(
                F.contiguous().numpy(),
                kernels.index_to_camera(grid.T_world_grid, grid.voxel_size_m, view.T_world_cam),
                0,
                grid.shape,
                (cam.fx, cam.fy, cam.cx, cam.cy),
                view.hypotheses.index_coefficients(),
                out,
                seen,
            )
        if mode == "mean":
            np.divide(out, np.maximum(seen, 1).astype(np.float32), out=out)
        if progress is not None:
            progress(f"fusion: {nx}/{nx} x-slabs")
        return out, seen
    slab = max(1, voxel_chunk // (ny * nz))
    for x0 in range(0, nx, slab):
        x1 = min(nx, x0 + slab)
        pts = _slab_points(grid, x0, x1, device)
        acc = torch.zeros(pts.shape[0], dtype=torch.float32, device=device)
        cnt = torch.zeros(pts.shape[0], dtype=torch.uint8, device=device)
        for F, view in zip(normalised, views, strict=True):
            u, v, k, valid = project_points(view, pts)
            if bool(valid.any()):
                sel = valid.nonzero().squeeze(1)
                acc[sel] += trilinear(F, k[sel], v[sel], u[sel])
                cnt += valid.to(torch.uint8)
        if mode == "mean":
            acc = acc / cnt.clamp(min=1).to(acc.dtype)
        out[x0:x1] = acc.reshape(x1 - x0, ny, nz).cpu().numpy()
        seen[x0:x1] = cnt.reshape(x1 - x0, ny, nz).cpu().numpy()
        if progress is not None and (x1 == nx or (x0 // slab) % max(1, (nx // slab) // 5) == 0):
            progress(f"fusion: {x1}/{nx} x-slabs")
    return out, seen


def sample_along_rays(
    volume: np.ndarray,
    grid: WorkspaceGrid,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    depths: np.ndarray,
    *,
    rows: np.ndarray | None = None,
    cols: np.ndarray | None = None,
) -> np.ndarray:
    """Trilinear samples of a world-grid volume along centre-view rays at ``depths`` (metres).

    Returns (K, P) float32 for the P pixels (``rows``, ``cols``; all pixels in C order when None). Samples
    outside the grid are NaN, so ``nanargmax`` along axis 0 gives the DLV's depth estimate per ray.
    """
    if rows is None or cols is None:
        vv, uu = np.meshgrid(np.arange(camera.height), np.arange(camera.width), indexing="ij")
        rows, cols = vv.reshape(-1), uu.reshape(-1)
    dirs = np.stack(
        [(cols - camera.cx) / camera.fx, (rows - camera.cy) / camera.fy, np.ones(len(rows))], axis=-1
    )  # (P, 3), unit z
    depths = np.asarray(depths, dtype=np.float64)
    pc = depths[:, None, None] * dirs[None]  # (K, P, 3)
    pw = pc @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    idx = grid.world_to_index(pw).reshape(-1, 3)
    ext = np.array(grid.shape) - 1
    inside = np.all((idx >= 0) & (idx <= ext), axis=-1)
    vol = torch.as_tensor(np.ascontiguousarray(volume, dtype=np.float32))
    samples = np.full(idx.shape[0], np.nan, dtype=np.float32)
    if inside.any():
        ii = torch.as_tensor(idx[inside], dtype=torch.float32)
        coords = torch.stack(
            [2 * ii[:, 2] / max(ext[2], 1) - 1, 2 * ii[:, 1] / max(ext[1], 1) - 1, 2 * ii[:, 0] / max(ext[0], 1) - 1],
            dim=-1,
        )
        s = torch.nn.functional.grid_sample(
            vol[None, None], coords.reshape(1, 1, 1, -1, 3), mode="bilinear", align_corners=True
        )
        samples[inside] = s.reshape(-1).numpy()
    return samples.reshape(len(depths), len(rows))
