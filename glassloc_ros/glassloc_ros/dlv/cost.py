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
T^2``. Eq. 3, ``f(s) = (max_k S_k - S) / sum_k S_k`` along each pixel's ray, is :meth:`CostVolume.normalised`
(with a per-ray distribution as an option, see :func:`normalise`).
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

    def normalised(self, mode: str = "eq3") -> torch.Tensor:
        """Likelihood along each pixel's ray, (K, H, W) float32 >= 0; see :func:`normalise`."""
        return normalise(self.S, mode)


NORMALISATIONS = ("eq3", "ray_distribution")


def normalise(S: torch.Tensor, mode: str = "eq3") -> torch.Tensor:
    """Per-ray likelihood of a (K, H, W) cost along axis 0; 0 where the ray's cost is constant or 0.

    ``"eq3"``: GlassLoc eq. 3 as printed, ``(max_k S_k - S) / sum_k S_k``. Its per-ray total,
    ``K max/sum - 1``, grows with the ray's contrast, so strongly textured rays (the table) outweigh weakly
    textured ones (through glass) everywhere along them.
    ``"ray_distribution"`` (an option, not the printed equation): the same numerator divided by its own sum over
    the ray, ``(max_k S_k - S) / sum_k (max_k S_k - S_k)``, so every ray is a distribution over its depths with
    total 1 and rays are compared by where along them the likelihood lies, not by their contrast.
    """
    if mode not in NORMALISATIONS:
        raise ValueError(f"normalisation must be one of {NORMALISATIONS}, got {mode!r}")
    top = S.max(dim=0, keepdim=True).values
    num = top - S
    total = S.sum(dim=0, keepdim=True) if mode == "eq3" else num.sum(dim=0, keepdim=True)
    safe = torch.where(total > 0, total, torch.ones_like(total))
    return torch.where(total > 0, num / safe, torch.zeros_like(S))


def _ray_difference(shifted: torch.Tensor, centre_ring: torch.Tensor, w_col: float, w_grad: float) -> torch.Tensor:
    """T of eq. 2 for (..., 3, H+2, W+2) shifted sub-apertures against the (3, H+2, W+2) centre view.

    By linearity the grey gradient difference is the gradient of the grey difference image, so one difference
    image serves both terms (fewer temporaries than differencing two gradients).
    """
    diff = shifted - centre_ring  # (..., 3, H+2, W+2)
    grey = diff.mean(dim=-3)  # (..., H+2, W+2)
    T = diff[..., 1:-1, 1:-1].abs_().sum(dim=-3).mul_(w_col)
    del diff
    gx = grey[..., 1:-1, 2:] - grey[..., 1:-1, :-2]
    gy = grey[..., 2:, 1:-1] - grey[..., :-2, 1:-1]
    return T.add_(gx.abs_().add_(gy.abs_()), alpha=0.5 * w_grad)


def _integer_shift(padded: torch.Tensor, sx: torch.Tensor, sy: torch.Tensor, ring: tuple[slice, slice]) -> torch.Tensor:
    """Whole-pixel shifts ``I(x + sx, y + sy)`` of (A, 3, Hp, Wp) padded images, cropped to ``ring``.

    The crude plane sweep's correspondence (no sub-pixel phase shift); ``sx``, ``sy`` are (kc, A) integers no
    larger than the padding.
    """
    kc, A = sx.shape
    r0, c0 = ring[0].start, ring[1].start
    h, w = ring[0].stop - r0, ring[1].stop - c0
    out = torch.empty((kc, A, 3, h, w), dtype=padded.dtype, device=padded.device)
    for k in range(kc):
        for a in range(A):
            y0, x0 = r0 + int(sy[k, a]), c0 + int(sx[k, a])
            out[k, a] = padded[a, :, y0 : y0 + h, x0 : x0 + w]
    return out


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
    integer_shifts: bool = False,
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
    integer_shifts : bool
        Round every correspondence to whole pixels and shift by slicing instead of the frequency-domain phase
        shift: the crude plane sweep that the issue compares against (a baseline, not the method).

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
    if integer_shifts:
        X = None
        if disparity_range_px(lf, hypotheses) + 0.5 > pad - 1:
            raise ValueError(f"pad {pad} px is smaller than the largest integer shift plus the gradient ring")
    else:
        X = shift.spectra(padded)  # (A, 3, Hp, Wr) complex64
        del padded
    centre_p, _, _ = shift.pad_images(views[c, c], pad)
    ring = (slice(top - 1, top + H + 1), slice(left - 1, left + W + 1))
    centre_ring = centre_p[..., ring[0], ring[1]]  # (3, H+2, W+2)

    dx_step, dy_step = cam.disparity_per_step(hypotheses.depths)
    dx_step = torch.as_tensor(dx_step, device=dev)
    dy_step = torch.as_tensor(dy_step, device=dev)

    K = hypotheses.count
    S = torch.empty((K, H, W), dtype=torch.float32, device=dev)
    Q = torch.empty((K, H, W), dtype=torch.float32, device=dev) if keep_squares else None
    per_depth = A * 3 * Hp * Wp * 4 * 4  # spectrum product, real images and the difference, bytes
    chunk = int(max(1, min(K, memory_budget_bytes // per_depth)))
    w_col, w_grad = (1.0 - gradient_weight) / 3.0, gradient_weight / 2.0
    next_report = 0.0
    for k0 in range(0, K, chunk):
        k1 = min(K, k0 + chunk)
        sx = dt[None, :] * dx_step[k0:k1, None]  # (kc, A) pixels
        sy = ds[None, :] * dy_step[k0:k1, None]
        if integer_shifts:
            shifted = _integer_shift(padded, sx.round().long(), sy.round().long(), ring)
        else:
            ey, ex = shift.phase_ramps(sx, sy, Hp, Wp)  # (kc, A, Hp, 1), (kc, A, 1, Wr)
            Y = X[None] * (ey * ex)[:, :, None]  # (kc, A, 3, Hp, Wr)
            shifted = shift.irfft2(Y, (Hp, Wp))[..., ring[0], ring[1]]  # (kc, A, 3, H+2, W+2)
            del Y
        T = _ray_difference(shifted, centre_ring, w_col, w_grad)  # (kc, A, H, W)
        del shifted
        S[k0:k1] = T.sum(dim=1)
        if Q is not None:
            Q[k0:k1] = T.square_().sum(dim=1)
        del T
        if progress is not None and k1 / K >= next_report:
            progress(f"ray differences: {k1}/{K} depths")
            next_report = k1 / K + 0.1
    return CostVolume(hypotheses, S, Q, A)


def disparity_range_px(lf: LightField, hypotheses: DepthHypotheses) -> float:
    """Largest |correspondence shift| (pixels) of the outermost sub-aperture over the hypotheses."""
    dx, dy = lf.camera.disparity_per_step(hypotheses.depths)
    return float(lf.camera.centre * max(np.abs(dx).max(), np.abs(dy).max()))
