"""Reflection suppression (GlassLoc eqs. 4-6).

Interpretation of the paper's text (it is terse; these are the choices made here):

* Candidates: voxels whose fused likelihood L(p) (eq. 1) is at least ``high_fraction * max L`` ("high
  likelihood") and whose nearest centre-view pixel is saturated (max channel >= ``saturation_level``) in at least
  one viewpoint that sees them ("saturated colour").
* Eq. 4/5: per-sub-aperture ray differences are taken at the grid node nearest to p's projection in each
  viewpoint (pixel and depth hypothesis), so that the volumes ``S = sum_a T`` and ``Q = sum_a T^2`` give the
  variance exactly: ``var = sum_i Q_i - n E^2`` with ``E = sum_i S_i / n`` and ``n = N_seen * (N(A) - 1)``. The
  variance is the *sum* of squared deviations, as eq. 4 is written (not divided by n), and N counts only the
  viewpoints that see p. ``tau`` is compared with that sum.
* Eq. 6 as printed (``max_k sum_a T_{a,k} = sum_a T_{a,d}``) would single out the *least* likely depth, whose
  eq. 3 likelihood is already 0; the sentence before it says the check is whether p "has the largest likelihood
  value among all other points" on the ray nearer than d. We implement that: the ray of viewpoint i through p is
  flagged when p's cost is the minimum (its likelihood the maximum) over all hypotheses with depth <= d.
* "Excluded from the calculation of DLV": a flagged ray (pixel of viewpoint i) contributes nothing: its eq. 3
  column is set to 0 and the volume is fused again. Only rays whose own pixel is saturated are flagged, so a
  viewpoint that sees p without a highlight keeps its evidence.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.ndimage import binary_dilation

from glassloc_ros.dlv import kernels
from glassloc_ros.dlv.fusion import ViewProjection, project_points
from glassloc_ros.dlv.grid import WorkspaceGrid


@dataclass
class SuppressionResult:
    """Which rays eq. 6 excluded, and counts for the report."""

    excluded: list[np.ndarray]  # per viewpoint (H, W) bool
    candidates: int = 0
    high_variance: int = 0
    variance: np.ndarray = field(default_factory=lambda: np.zeros(0))  # of the candidates

    @property
    def excluded_rays(self) -> int:
        return int(sum(int(m.sum()) for m in self.excluded))


def suppress_reflections(
    volume: np.ndarray,
    grid: WorkspaceGrid,
    views: list[ViewProjection],
    S: list[torch.Tensor],
    Q: list[torch.Tensor],
    centre_views: list[np.ndarray],
    num_subapertures: int,
    *,
    tau: float,
    saturation_level: float = 0.98,
    high_fraction: float = 0.5,
) -> SuppressionResult:
    """Find the rays eqs. 4-6 exclude. See the module docstring for the interpretation.

    Parameters
    ----------
    volume : (nx, ny, nz) float32
        Fused eq. 1 likelihoods before suppression.
    grid, views : the grid and the viewpoints' projections.
    S, Q : per viewpoint (K, H, W) float32 tensors, ``sum_a T`` and ``sum_a T^2``.
    centre_views : per viewpoint (H, W, 3) float32 centre images (saturation test).
    num_subapertures : N(A) - 1.
    tau : variance threshold of eq. 4 (same units as the sum of squared ray differences).
    """
    excluded = [np.zeros((v.camera.height, v.camera.width), dtype=bool) for v in views]
    sat_imgs = [img.max(axis=-1) >= saturation_level for img in centre_views]
    if not any(m.any() for m in sat_imgs):  # no saturated pixel: no candidate can exist (checked first: cheap)
        return SuppressionResult(excluded, variance=np.zeros(0))
    peak = float(volume.max()) if volume.size else 0.0
    if peak <= 0:
        return SuppressionResult(excluded)
    cand = np.argwhere(volume >= high_fraction * peak)  # (M, 3) voxel indices
    if cand.size == 0:
        return SuppressionResult(excluded)
    device = S[0].device
    if kernels.available() and device.type == "cpu":
        cand = cand[_near_saturated(cand, grid, views, sat_imgs)]
        if cand.size == 0:
            return SuppressionResult(excluded, variance=np.zeros(0))
    pts = torch.as_tensor(grid.index_to_world(cand), dtype=torch.float32, device=device)
    M = len(cand)
    sum_s = torch.zeros(M, dtype=torch.float64, device=device)
    sum_q = torch.zeros(M, dtype=torch.float64, device=device)
    n_seen = torch.zeros(M, dtype=torch.float64, device=device)
    per_view = []
    any_sat = torch.zeros(M, dtype=torch.bool, device=device)
    for view, Si, Qi, img in zip(views, S, Q, centre_views, strict=True):
        u, v, k, valid = project_points(view, pts)
        ui = u.round().long().clamp(0, view.camera.width - 1)
        vi = v.round().long().clamp(0, view.camera.height - 1)
        ki = k.round().long().clamp(0, view.hypotheses.count - 1)
        sat_img = torch.as_tensor(img.max(axis=-1) >= saturation_level, device=device)
        sat = valid & sat_img[vi, ui]
        s_val, q_val = Si[ki, vi, ui].double(), Qi[ki, vi, ui].double()
        sum_s += torch.where(valid, s_val, 0.0)
        sum_q += torch.where(valid, q_val, 0.0)
        n_seen += valid.double() * num_subapertures
        any_sat |= sat
        per_view.append((ui, vi, ki, sat))
    n = torch.clamp(n_seen, min=1.0)
    var = sum_q - sum_s**2 / n  # eq. 4 with E of eq. 5: sum (T - E)^2 = sum T^2 - n E^2
    is_cand = any_sat & (n_seen > 0)
    high = is_cand & (var > tau)
    for i, (ui, vi, ki, sat) in enumerate(per_view):
        sel = (high & sat).nonzero().squeeze(1)
        if sel.numel() == 0:
            continue
        cols = S[i][:, vi[sel], ui[sel]]  # (K, m) costs along each flagged ray
        run_min = torch.cummin(cols, dim=0).values
        at = ki[sel]
        mine = cols.gather(0, at[None]).squeeze(0)
        holds = mine <= run_min.gather(0, at[None]).squeeze(0)  # eq. 6 (interpreted): most likely up to d
        excluded[i][vi[sel][holds].cpu().numpy(), ui[sel][holds].cpu().numpy()] = True
    return SuppressionResult(
        excluded, candidates=int(is_cand.sum()), high_variance=int(high.sum()), variance=var[is_cand].cpu().numpy()
    )


def _near_saturated(
    cand: np.ndarray, grid: WorkspaceGrid, views: list[ViewProjection], sat_imgs: list[np.ndarray]
) -> np.ndarray:
    """(M,) bool pre-filter: voxels whose rounded projection lies within 1 px of a saturated pixel in some view.

    Conservative (a superset of the voxels the exact float32 test below can find saturated, whose rounding may
    differ by one pixel at half-pixel positions), so filtering with it leaves the result unchanged; it avoids
    projecting the millions of high-likelihood voxels of a textured scene in torch.
    """
    keep = np.zeros(len(cand), dtype=bool)
    for view, sat in zip(views, sat_imgs, strict=True):
        if not sat.any():
            continue
        near = binary_dilation(sat, structure=np.ones((3, 3), dtype=bool))
        cam = view.camera
        keep |= kernels.near_mask(
            cand,
            kernels.index_to_camera(grid.T_world_grid, grid.voxel_size_m, view.T_world_cam),
            (cam.fx, cam.fy, cam.cx, cam.cy),
            (cam.width, cam.height),
            near,
        )
    return keep


def saturated_voxel_mask(
    grid: WorkspaceGrid,
    views: list[ViewProjection],
    centre_views: list[np.ndarray],
    *,
    saturation_level: float = 0.98,
    chunk: int = 2_000_000,
) -> np.ndarray:
    """(nx, ny, nz) bool: voxels whose nearest centre-view pixel is saturated in at least one viewpoint.

    The "at specular highlights" region of the suppression measurements.
    """
    out = np.zeros(grid.num_voxels, dtype=bool)
    flat_idx = np.stack(np.unravel_index(np.arange(grid.num_voxels), grid.shape), axis=-1)
    for i0 in range(0, grid.num_voxels, chunk):
        pts = torch.as_tensor(grid.index_to_world(flat_idx[i0 : i0 + chunk]), dtype=torch.float32)
        for view, img in zip(views, centre_views, strict=True):
            u, v, _, valid = project_points(view, pts)
            ui = u.round().long().clamp(0, view.camera.width - 1)
            vi = v.round().long().clamp(0, view.camera.height - 1)
            sat = torch.as_tensor(img.max(axis=-1) >= saturation_level)[vi, ui] & valid
            out[i0 : i0 + chunk] |= sat.numpy()
    return out.reshape(grid.shape)
