"""The "no depth fits" cue: where no depth hypothesis explains a pixel's rays, something refracts.

Eq. 2's sums already hold it. For a Lambertian surface one depth hypothesis brings every sub-aperture ray of a
centre pixel onto the same colour, so the smallest summed ray difference over the pixel's hypotheses,
``min_k S_k(u, v)``, is small (render noise only). Through glass the sub-aperture rays are bent by different
amounts, no single depth lines them up, and that minimum stays large. The DLV (eq. 3) only asks *where along*
the ray the cost is lowest, which on glass is mostly the refracted background; this cue asks *whether any
depth fits at all*, which marks the glass pixels themselves.

Per viewpoint (:func:`nofit_map`): ``m(u, v) = min_k S_k(u, v)`` over the pixel's hypotheses (its workspace
``ray_range`` when the cost volume has one), of the cost aggregated over ``window_px`` (the DLV's cost window).
The maps of different viewpoints are on different scales (texture, exposure, how much of the image is table),
so each is replaced by its per-view rank in (0, 1) (:func:`rank_normalise`). Over the grid
(:func:`backproject`): each voxel takes, in every viewpoint that sees it (the fusion frustum rule: in front,
inside the image, inside the viewpoint's depth range), the bilinear sample of that viewpoint's rank map at the
pixel it projects to, and the volume is the mean over those viewpoints (0 where none sees it).

``masks`` (optional, one (H, W) bool per view): pixels the cue does not trust in that view, such as the outlines
of the fixed table and tray (:mod:`glassloc_ros.dlv.static_edges`). They are left out of the view's ranking, and
a voxel that projects onto them counts as unseen by that view (it is left to the others), so the view neither
marks nor clears it.

A voxel on glass projects onto a glass pixel in every viewpoint; a free-space voxel projects onto glass pixels
only from viewpoints whose ray to it passes through a glass object, and onto table pixels from the others. So
averaging over viewpoints spread around the workspace separates the two (docs/studies/dlv_cue.md). It is not in
GlassLoc: an option of the build (``DLVConfig.fusion``, :data:`CUE_FUSIONS`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.stats import rankdata

from glassloc_ros.dlv.cost import CostVolume, aggregate
from glassloc_ros.dlv.fusion import ViewProjection, fuse
from glassloc_ros.dlv.grid import DepthHypotheses, WorkspaceGrid
from glassloc_ros.dlv.ray_range import in_range_mask

#: ``DLVConfig.fusion`` modes that build the cue (besides eq. 1's ``sum`` and the ``mean`` option): ``nofit``, the
#: volume is the cue alone (mean over the seeing viewpoints of the per-view ranks, in [0, 1)). Its product with
#: eq. 1's sum separated glass worse than the cue alone on every viewpoint set measured (docs/studies/dlv_cue.md).
CUE_FUSIONS = ("nofit",)


def nofit_map(cv: CostVolume, window_px: int = 1) -> np.ndarray:
    """(H, W) float32 ``min_k S_k`` of one viewpoint, over each pixel's ``ray_range`` when set; NaN where the
    pixel's ray has no hypothesis in range. ``window_px``: the cost aggregated first (:func:`..cost.aggregate`)."""
    S = aggregate(cv.S, window_px)
    if cv.ray_range is None:
        return S.min(dim=0).values.cpu().numpy().astype(np.float32)
    inside = torch.as_tensor(in_range_mask(cv.ray_range, S.shape[0]), device=S.device)
    m = torch.where(inside, S, torch.full_like(S, torch.inf)).min(dim=0).values.cpu().numpy()
    return np.where(np.isfinite(m), m, np.nan).astype(np.float32)


def rank_normalise(values: np.ndarray) -> np.ndarray:
    """Per-view rank of each finite value in (0, 1): ``(rank - 1/2) / n`` (ties share their mean rank); NaN -> 0.

    0 for a pixel without a value says "some depth fits" (the weakest evidence of glass).
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.zeros(values.shape, dtype=np.float32)
    ok = np.isfinite(values)
    n = int(ok.sum())
    if n:
        out[ok] = ((rankdata(values[ok]) - 0.5) / n).astype(np.float32)
    return out


def backproject(
    maps: Sequence[np.ndarray],
    views: Sequence[ViewProjection],
    grid: WorkspaceGrid,
    *,
    masks: Sequence[np.ndarray | None] | None = None,
    kernel: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Mean over the viewpoints that see each voxel of their (H, W) maps sampled where the voxel projects.

    "Sees" is fusion's frustum rule with the viewpoint's depth range (:func:`..fusion.fuse`); the sample is
    bilinear in (u, v). With ``masks``, a view also does not see a voxel whose bilinear sample is mostly (>= half
    its weight) on masked pixels; the rest of its sample is renormalised over the unmasked ones. Returns the
    (nx, ny, nz) float32 volume (0 where no viewpoint sees) and ``seen``.
    """
    if len(maps) != len(views) or not views:
        raise ValueError("need one map per viewpoint, at least one")
    if masks is not None and len(masks) != len(views):
        raise ValueError("need one mask (or None) per viewpoint")
    stacks, flat_views, weights = [], [], []
    for k, (m, view) in enumerate(zip(maps, views, strict=True)):
        m = np.asarray(m, dtype=np.float32)
        if m.shape != (view.camera.height, view.camera.width):
            raise ValueError(f"map shape {m.shape} differs from the camera's {(view.camera.height, view.camera.width)}")
        mask = None if masks is None or masks[k] is None or not np.any(masks[k]) else np.asarray(masks[k], dtype=bool)
        if mask is not None and mask.shape != m.shape:
            raise ValueError(f"mask shape {mask.shape} differs from the map's {m.shape}")
        # Two equal depth slices over the viewpoint's depth range: the frustum and depth test of fusion, and a
        # trilinear read that is bilinear in (u, v).
        h = view.hypotheses
        flat = ViewProjection(view.camera, view.T_world_cam, DepthHypotheses(h.z_min, h.z_max, 2, h.spacing))
        if mask is None:
            stacks.append(_two_slices(m))
        else:
            stacks.append(_two_slices(np.where(mask, 0.0, m)))
        weights.append(None if mask is None else _two_slices((~mask).astype(np.float32)))
        flat_views.append(flat)
    if all(w is None for w in weights):
        return fuse(stacks, flat_views, grid, mode="mean", kernel=kernel)
    acc = np.zeros(grid.shape, dtype=np.float32)
    seen = np.zeros(grid.shape, dtype=np.uint8)
    for stack, flat, w in zip(stacks, flat_views, weights, strict=True):
        value, sees = fuse([stack], [flat], grid, mode="sum", kernel=kernel)
        sees = sees > 0
        if w is not None:
            weight, _ = fuse([w], [flat], grid, mode="sum", kernel=kernel)
            sees &= weight >= 0.5
            value = np.divide(value, weight, out=np.zeros_like(value), where=sees)
        acc[sees] += value[sees]
        seen += sees.astype(np.uint8)
    np.divide(acc, np.maximum(seen, 1).astype(np.float32), out=acc)
    return acc, seen


def _two_slices(m: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(np.stack([m, m]).astype(np.float32)))


def cue_volume(
    costs: Sequence[CostVolume], views: Sequence[ViewProjection], grid: WorkspaceGrid, *, window_px: int = 1,
    masks: Sequence[np.ndarray | None] | None = None, kernel: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The cue over ``grid`` from per-viewpoint cost volumes: :func:`nofit_map`, :func:`rank_normalise` (over
    each view's unmasked pixels), :func:`backproject`. Returns (volume in [0, 1), seen)."""
    maps = []
    for k, cv in enumerate(costs):
        m = nofit_map(cv, window_px)
        if masks is not None and masks[k] is not None:
            m = np.where(masks[k], np.nan, m)  # out of the ranking; backproject leaves these pixels unseen
        maps.append(rank_normalise(m))
    return backproject(maps, views, grid, masks=masks, kernel=kernel)
