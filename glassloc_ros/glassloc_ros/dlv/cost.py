"""Per-viewpoint ray differences (GlassLoc eq. 2) and the normalised cost volume (eq. 3).

For every centre-view pixel (u, v) and depth hypothesis d_k the correspondence F_{a,d} of sub-aperture a = (s, t)
is the camera model's ``(u + (t-c) D_x(d), v + (s-c) D_y(d))`` (``LightFieldCamera.disparity_per_step``); it is
realised by shifting the whole sub-aperture image by that amount in the frequency domain (``shift``), so the
shifted image sampled at (u, v) is the sub-aperture ray matching the centre ray at depth d.

Ray difference (interpretation of the paper's "colour and colour gradient differences", after Jeon et al. 2015
eq. 4, without truncation):

    T_{a,d}(u, v) = (1 - w) * mean_c |I_c(u, v) - I'_{a,d,c}(u, v)|
                    + w * (|dx g - dx g'_{a,d}| + |dy g - dy g'_{a,d}|) / 2

with I the centre view, I' the shifted sub-aperture, g the grey (channel mean) image, dx/dy central differences
and w = ``gradient_weight``. The volume keeps ``S = sum_a T`` (the ``s`` of eq. 3) and, for eq. 4, ``Q = sum_a
T^2``. Eq. 3, ``f(s) = (max_k S_k - S) / sum_k S_k`` along each pixel's ray, is :meth:`CostVolume.normalised`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from glassloc_ros.dlv import shift
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.lightfield import LightField


@dataclass
class CostVolume:
    """One viewpoint's summed ray differences over (depth, row, column).

    Attributes
    ----------
    hypotheses : DepthHypotheses
        The K depths (metres, along the centre optical axis).
    S : (K, H, W) float32 tensor
        ``sum_{a != centre} T_{a,d_k}(u, v)``.
    Q : (K, H, W) float32 tensor or None
        ``sum_{a != centre} T_{a,d_k}(u, v)^2`` (kept for reflection suppression, eq. 4).
    num_subapertures : int
        Number of sub-apertures summed (N(A) - 1).
    """

    hypotheses: DepthHypotheses
    S: torch.Tensor
    Q: torch.Tensor | None
    num_subapertures: int

    def normalised(self) -> torch.Tensor:
        """Eq. 3 along each pixel's ray: (K, H, W) float32 in [0, 1); 0 where the ray's total cost is 0."""
        return normalise(self.S)


def normalise(S: torch.Tensor) -> torch.Tensor:
    """Eq. 3: ``(max_k S_k - S) / sum_k S_k`` over axis 0 of a (K, H, W) cost; 0 where ``sum_k S_k == 0``."""
    total = S.sum(dim=0, keepdim=True)
    top = S.max(dim=0, keepdim=True).values
    safe = torch.where(total > 0, total, torch.ones_like(total))
    return torch.where(total > 0, (top - S) / safe, torch.zeros_like(S))


def _grey_gradients(img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central differences of the channel-mean of (..., 3, h, w) -> two (..., h-2, w-2) tensors."""
    g = img.mean(dim=-3)
    gx = 0.5 * (g[..., 1:-1, 2:] - g[..., 1:-1, :-2])
    gy = 0.5 * (g[..., 2:, 1:-1] - g[..., :-2, 1:-1])
    return gx, gy


def ray_difference_volume(
    lf: LightField,
    hypotheses: DepthHypotheses,
    *,
    gradient_weight: float = 0.5,
    pad: int = 8,
    device: str | torch.device = "cpu",
    keep_squares: bool = True,
    memory_budget_bytes: int = 512 * 2**20,
    progress: Callable[[str], None] | None = None,
) -> CostVolume:
    """Summed ray differences of one light field over its centre-view pixels and ``hypotheses``.

    Parameters
    ----------
    lf : LightField
        Views (g, g, H, W, 3) float32 and camera model.
    hypotheses : DepthHypotheses
        Depths (metres) to test.
    gradient_weight : float
        w in [0, 1] of the ray difference (see module docstring).
    pad : int
        Reflect padding (pixels) before the FFT; must be >= 1 (the gradient needs a 1 px ring).
    device : str or torch.device
        Torch device for the computation ("cpu", "cuda", ...).
    keep_squares : bool
        Also accumulate ``Q = sum_a T^2`` (needed by reflection suppression).
    memory_budget_bytes : int
        Bound on the working memory of one depth chunk; depths are processed in chunks that fit.
    progress : callable, optional
        Receives a short text line every ~10 % of the depths.

    Returns
    -------
    CostVolume
    """
    if not 0.0 <= gradient_weight <= 1.0:
        raise ValueError(f"gradient_weight must be in [0, 1], got {gradient_weight}")
    if pad < 1:
        raise ValueError(f"pad must be >= 1, got {pad}")
    dev = torch.device(device)
    cam = lf.camera
    g, c, H, W = cam.grid, cam.centre, cam.height, cam.width
    views = torch.as_tensor(lf.views, device=dev).permute(0, 1, 4, 2, 3)  # (g, g, 3, H, W)
    offsets = cam.view_offsets().reshape(-1, 2)  # (g*g, 2) = (dt, ds)
    keep = [i for i in range(g * g) if i != c * g + c]
    subs = views.reshape(g * g, 3, H, W)[keep]  # (A, 3, H, W)
    A = len(keep)
    dt = torch.as_tensor(offsets[keep, 0], device=dev, dtype=torch.float64)
    ds = torch.as_tensor(offsets[keep, 1], device=dev, dtype=torch.float64)

    padded, top, left = shift.pad_images(subs, pad)
    Hp, Wp = padded.shape[-2:]
    X = shift.spectra(padded)  # (A, 3, Hp, Wr) complex64
    del padded
    centre_p, _, _ = shift.pad_images(views[c, c], pad)
    ring = (slice(top - 1, top + H + 1), slice(left - 1, left + W + 1))
    centre_ring = centre_p[..., ring[0], ring[1]]  # (3, H+2, W+2)
    I0 = centre_ring[..., 1:-1, 1:-1]
    gx0, gy0 = _grey_gradients(centre_ring)

    dx_step, dy_step = cam.disparity_per_step(hypotheses.depths)
    dx_step = torch.as_tensor(dx_step, device=dev)
    dy_step = torch.as_tensor(dy_step, device=dev)

    K = hypotheses.count
    S = torch.empty((K, H, W), dtype=torch.float32, device=dev)
    Q = torch.empty((K, H, W), dtype=torch.float32, device=dev) if keep_squares else None
    per_depth = A * 3 * Hp * Wp * 4 * 5  # spectrum product, real images and temporaries, bytes
    chunk = int(max(1, min(K, memory_budget_bytes // per_depth)))
    w_col, w_grad = (1.0 - gradient_weight) / 3.0, gradient_weight / 2.0
    next_report = 0.0
    for k0 in range(0, K, chunk):
        k1 = min(K, k0 + chunk)
        sx = dt[None, :] * dx_step[k0:k1, None]  # (kc, A) pixels
        sy = ds[None, :] * dy_step[k0:k1, None]
        ey, ex = shift.phase_ramps(sx, sy, Hp, Wp)  # (kc, A, Hp, 1), (kc, A, 1, Wr)
        Y = X[None] * (ey * ex)[:, :, None]  # (kc, A, 3, Hp, Wr)
        shifted = shift.irfft2(Y, (Hp, Wp))[..., ring[0], ring[1]]  # (kc, A, 3, H+2, W+2)
        del Y
        gx, gy = _grey_gradients(shifted)
        T = (shifted[..., 1:-1, 1:-1] - I0).abs_().sum(dim=-3).mul_(w_col)
        T.add_((gx - gx0).abs_().add_((gy - gy0).abs_()), alpha=w_grad)  # (kc, A, H, W)
        S[k0:k1] = T.sum(dim=1)
        if Q is not None:
            Q[k0:k1] = T.square_().sum(dim=1)
        if progress is not None and k1 / K >= next_report:
            progress(f"ray differences: {k1}/{K} depths")
            next_report = k1 / K + 0.1
    return CostVolume(hypotheses, S, Q, A)


def disparity_range_px(lf: LightField, hypotheses: DepthHypotheses) -> float:
    """Largest |correspondence shift| (pixels) of the outermost sub-aperture over the hypotheses."""
    dx, dy = lf.camera.disparity_per_step(hypotheses.depths)
    return float(lf.camera.centre * max(np.abs(dx).max(), np.abs(dy).max()))
