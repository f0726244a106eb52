"""Reflection suppression (GlassLoc eqs. 4-6).

Interpretation of the paper's text (it is terse; these are the choices made here):

* Candidates: voxels whose fused likelihood L(p) (eq. 1) is at least ``high_fraction * max L`` ("high
  likelihood"; with ``high_quantile`` < 1 the reference is that quantile of L over the seen voxels instead of
  the max, :func:`high_likelihood_threshold`) and whose nearest centre-view pixel is saturated (max channel
  >= ``saturation_level``) in at least one viewpoint that sees them ("saturated colour").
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
from glassloc_ros.dlv.errors import DLVInputError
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
    high_quantile: float = 1.0,
    seen: np.ndarray | None = None,
    squares_regions: list[np.ndarray | None] | None = None,
    ray_ranges: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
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
    high_fraction, high_quantile : "high likelihood" is ``high_fraction`` x the ``high_quantile`` of L over the
        seen voxels (1: the max); :func:`high_likelihood_threshold`.
    seen : (nx, ny, nz) array, optional
        Viewpoints seeing each voxel (``> 0``: seen), for the quantile; None: every voxel.
    squares_regions : per viewpoint (H, W) bool or None, optional
        Where each ``Q`` holds its sums (``CostVolume.Q_region``; None: everywhere).
    ray_ranges : per viewpoint (lo, hi) of (H, W) int arrays or None, optional
        Each pixel's hypotheses ``[lo, hi)`` (``CostVolume.ray_range``, the "workspace" ray range): eq. 6
        compares a ray's cost only over these (S is not computed at the others).

    Raises
    ------
    DLVInputError
        A candidate needs ``Q`` at a pixel outside its viewpoint's region: the cost volumes were built for
        other viewpoints' highlights (build them together, or with ``keep_squares=True``).
    """
    excluded = [np.zeros((v.camera.height, v.camera.width), dtype=bool) for v in views]
    sat_imgs = [img.max(axis=-1) >= saturation_level for img in centre_views]
    if not any(m.any() for m in sat_imgs):  # no saturated pixel: no candidate can exist (checked first: cheap)
        return SuppressionResult(excluded, variance=np.zeros(0))
    threshold = high_likelihood_threshold(volume, seen, high_fraction, high_quantile)
    if not threshold > 0:
        return SuppressionResult(excluded)
    cand = np.argwhere(volume >= threshold)  # (M, 3) voxel indices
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
        per_view.append((ui, vi, ki, sat, valid))
    n = torch.clamp(n_seen, min=1.0)
    var = sum_q - sum_s**2 / n  # eq. 4 with E of eq. 5: sum (T - E)^2 = sum T^2 - n E^2
    is_cand = any_sat & (n_seen > 0)
    for i, region in enumerate(squares_regions or [None] * len(views)):
        if region is None:
            continue
        ui, vi, _, _, valid = per_view[i]
        read = (is_cand & valid).cpu().numpy()
        missing = read & ~region[vi.cpu().numpy(), ui.cpu().numpy()]
        if missing.any():
            raise DLVInputError(
                f"viewpoint {i}'s cost volume holds Q (sum of T^2) only where its build expected highlights, and "
                f"{int(missing.sum())} candidate voxels need it elsewhere: build the viewpoints' cost volumes "
                "together (build_dlv) or with keep_squares=True"
            )
    high = is_cand & (var > tau)
    ranges = ray_ranges or [None] * len(views)
    for i, (ui, vi, ki, sat, _) in enumerate(per_view):
        sel = (high & sat).nonzero().squeeze(1)
        if sel.numel() == 0:
            continue
        cols = S[i][:, vi[sel], ui[sel]]  # (K, m) costs along each flagged ray
        if ranges[i] is not None:  # only the ray's own hypotheses (the others hold no cost)
            at_v, at_u = vi[sel].cpu().numpy(), ui[sel].cpu().numpy()
            lo, hi = (torch.as_tensor(r[at_v, at_u], device=device) for r in ranges[i])
            k = torch.arange(cols.shape[0], device=device)[:, None]
            cols = torch.where((k >= lo[None]) & (k < hi[None]), cols, torch.full_like(cols, torch.inf))
        run_min = torch.cummin(cols, dim=0).values
        at = ki[sel]
        mine = cols.gather(0, at[None]).squeeze(0)
        holds = mine <= run_min.gather(0, at[None]).squeeze(0)  # eq. 6 (interpreted): most likely up to d
        excluded[i][vi[sel][holds].cpu().numpy(), ui[sel][holds].cpu().numpy()] = True
    return SuppressionResult(
        excluded, candidates=int(is_cand.sum()), high_variance=int(high.sum()), variance=var[is_cand].cpu().numpy()
    )


def high_likelihood_threshold(
    volume: np.ndarray, seen: np.ndarray | None, fraction: float, quantile: float = 1.0
) -> float:
    """The "high likelihood" of eq. 4's candidates: ``fraction`` x the ``quantile`` of L over the seen voxels
    (``seen`` > 0; every voxel when None); quantile 1 is the max (the plain reading and the
    default).

    Why a quantile: the max is one voxel, and on the benchmark's glass scene it is an artifact in free space at
    the workspace's top face (docs/dlv.md, "Highlights and the volume's maximum"), so the threshold, and with it
    which highlights suppression looks at, hung on that voxel. The 99.99th percentile is the boundary of the top
    1,350 voxels there.
    """
    if volume.size == 0:
        return 0.0
    if quantile >= 1.0:
        return fraction * float(volume.max())
    values = volume[seen > 0] if seen is not None else volume.ravel().copy()  # a copy: partitioned in place
    if values.size == 0:
        return 0.0
    k = min(values.size - 1, int(np.floor(quantile * (values.size - 1))))
    values.partition(k)
    return fraction * float(values[k])


def squares_masks(
    views: list[ViewProjection],
    centre_views: list[np.ndarray],
    *,
    saturation_level: float = 0.98,
    chunk: int = 128,
) -> list[np.ndarray]:
    """Per viewpoint, the (H, W) bool pixels at which :func:`suppress_reflections` can read ``Q`` (eq. 4).

    A candidate voxel is saturated in some viewpoint j (its nearest pixel there is saturated); eq. 4 then reads
    ``Q_i`` at its nearest pixel in every viewpoint i that sees it. So viewpoint i needs its own saturated
    pixels and, for every other j, the pixels onto which the voxels behind j's saturated pixels project: each
    such pixel's frustum (the pixel square, a hair wider, between j's nearest and farthest hypotheses, 2 %
    wider) is cut into depth slices that each project onto about a pixel of i (at most 512 slices), and every
    pixel that rounds into a slice's bounding box, grown by one pixel for float32 rounding, is marked. It is
    known before any cost volume, so the cost stage accumulates ``T^2`` only there
    (``ray_difference_volume(keep_squares=mask)``). A slice behind viewpoint i (not met with viewpoints that
    look at one workspace) marks all of i.
    """
    sat = [img.max(axis=-1) >= saturation_level for img in centre_views]
    masks = [m.copy() for m in sat]
    for j, (view_j, sat_j) in enumerate(zip(views, sat, strict=True)):
        if not sat_j.any():
            continue
        cam_j, hyp = view_j.camera, view_j.hypotheses
        depth_range = np.array([0.98 * hyp.z_min, 1.02 * hyp.z_max])
        vs_all, us_all = np.nonzero(sat_j)
        for i, view_i in enumerate(views):
            if i == j:
                continue
            T_ij = np.linalg.inv(view_i.T_world_cam) @ view_j.T_world_cam
            steps = _slices_needed(T_ij, cam_j, view_i.camera, us_all, vs_all, depth_range)
            depth = np.linspace(*depth_range, steps + 1)
            for c0 in range(0, us_all.size, chunk):
                if not _mark_frusta(
                    masks[i], T_ij, cam_j, view_i.camera, us_all[c0 : c0 + chunk], vs_all[c0 : c0 + chunk], depth
                ):
                    masks[i][:] = True
                    break
    return masks


def _mark_frusta(mask: np.ndarray, T_ij: np.ndarray, cam_j, cam_i, us: np.ndarray, vs: np.ndarray, depth) -> bool:
    """Mark in view i's ``mask`` the pixels the sliced frusta of view j's pixels (us, vs) round into; False if a
    slice reaches behind view i (nothing marked)."""
    half = 0.5 + 1e-2
    cu = (us[:, None] + half * np.array([-1.0, 1.0, 1.0, -1.0])[None, :] - cam_j.cx) / cam_j.fx  # (n, 4)
    cv = (vs[:, None] + half * np.array([-1.0, -1.0, 1.0, 1.0])[None, :] - cam_j.cy) / cam_j.fy
    d = depth[None, None, :]
    x, y = cu[:, :, None] * d, cv[:, :, None] * d  # (n, 4, m + 1) points in j's optical frame
    R, t = T_ij[:3, :3], T_ij[:3, 3]
    X = R[0, 0] * x + R[0, 1] * y + R[0, 2] * d + t[0]
    Y = R[1, 0] * x + R[1, 1] * y + R[1, 2] * d + t[1]
    Z = R[2, 0] * x + R[2, 1] * y + R[2, 2] * d + t[2]
    if (Z <= 1e-6).any():
        return False
    u = cam_i.fx * X / Z + cam_i.cx
    v = cam_i.fy * Y / Z + cam_i.cy
    u_lo = np.minimum(u[:, :, :-1], u[:, :, 1:]).min(axis=1)  # (n, m): the 8 corners of each slice
    u_hi = np.maximum(u[:, :, :-1], u[:, :, 1:]).max(axis=1)
    v_lo = np.minimum(v[:, :, :-1], v[:, :, 1:]).min(axis=1)
    v_hi = np.maximum(v[:, :, :-1], v[:, :, 1:]).max(axis=1)
    # Pixel x takes the points with round(u) = x, i.e. u in [x - 0.5, x + 0.5]; one more pixel either side.
    _mark_boxes(
        mask, np.ceil(u_lo - 0.5) - 1, np.floor(u_hi + 0.5) + 1, np.ceil(v_lo - 0.5) - 1, np.floor(v_hi + 0.5) + 1
    )
    return True


def _slices_needed(T_ij: np.ndarray, cam_j, cam_i, us: np.ndarray, vs: np.ndarray, z: np.ndarray) -> int:
    """Depth slices so that one slice of the longest saturated ray moves by about a pixel in view i."""
    ray = np.stack([(us - cam_j.cx) / cam_j.fx, (vs - cam_j.cy) / cam_j.fy, np.ones(us.size)], axis=-1)
    ends = [ray * zz for zz in z]
    pix = []
    for e in ends:
        pc = e @ T_ij[:3, :3].T + T_ij[:3, 3]
        zc = np.where(pc[:, 2] > 1e-6, pc[:, 2], 1e-6)
        pix.append(np.stack([cam_i.fx * pc[:, 0] / zc, cam_i.fy * pc[:, 1] / zc], axis=-1))
    length = float(np.linalg.norm(pix[1] - pix[0], axis=-1).max(initial=0.0))
    return int(np.clip(np.ceil(length), 1, 512))  # longer rays get longer slices (still covered by their boxes)


def _mark_boxes(mask: np.ndarray, x0, x1, y0, y1) -> None:
    """Set every pixel of the inclusive integer boxes [x0, x1] x [y0, y1] (clipped to the image) in ``mask``."""
    H, W = mask.shape
    x0, x1, y0, y1 = (np.ravel(a) for a in (x0, x1, y0, y1))
    meets = (x0 <= x1) & (y0 <= y1) & (x1 >= 0) & (x0 <= W - 1) & (y1 >= 0) & (y0 <= H - 1)
    x0, x1 = (np.clip(a[meets], 0, W - 1).astype(np.int64) for a in (x0, x1))
    y0, y1 = (np.clip(a[meets], 0, H - 1).astype(np.int64) for a in (y0, y1))
    diff = np.zeros((H + 1, W + 1), dtype=np.int64)  # 2D difference array: one add per box corner
    np.add.at(diff, (y0, x0), 1)
    np.add.at(diff, (y0, x1 + 1), -1)
    np.add.at(diff, (y1 + 1, x0), -1)
    np.add.at(diff, (y1 + 1, x1 + 1), 1)
    mask |= diff.cumsum(axis=0).cumsum(axis=1)[:H, :W] > 0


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
