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

The shift methods and the accumulation of the ray differences are in :mod:`glassloc_ros.dlv.cost_shift`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from glassloc_ros.dlv import kernels, shift
from glassloc_ros.dlv import ray_range as ray_ranges
from glassloc_ros.dlv.cost_shift import _chebyshev_volume, _Context, _depth_chunk, _integer_shift, _shifted_ring
from glassloc_ros.dlv.grid import DepthHypotheses, WorkspaceGrid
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
        ``sum_{a != centre} T_{a,d_k}(u, v)^2`` (kept for reflection suppression, eq. 4), at the pixels of
        ``Q_region`` (0 elsewhere).
    num_subapertures : int
        Number of sub-apertures summed (N(A) - 1).
    shift_nodes : (A,) int or None
        Exact phase shifts computed per sub-aperture (K for the exact method; None for integer shifts).
    shift_error_bound : float
        Bound on |shifted pixel - exact phase shift| of the chebyshev method (0 when exact).
    Q_region : (H, W) bool array or None
        Pixels at which ``Q`` holds its sums (a superset of the mask asked for); None: every pixel.
    ray_range : (lo, hi) of (H, W) int arrays, or None
        Each pixel's hypotheses ``[lo, hi)`` inside the workspace (:mod:`glassloc_ros.dlv.ray_range`): eq. 3
        normalises each ray over these only. ``S`` and ``Q`` hold their sums at least there and for every pixel
        within ``range_margin_px`` rows and columns at those depths; None: every hypothesis of every pixel.
    range_margin_px : int
        The largest cost-window radius :meth:`normalised` may use with ``ray_range``.
    ray_range_grid : WorkspaceGrid or None
        The grid the ranges were computed for (fusion refuses another).
    """

    hypotheses: DepthHypotheses
    S: torch.Tensor
    Q: torch.Tensor | None
    num_subapertures: int
    shift_nodes: np.ndarray | None = None
    shift_error_bound: float = 0.0
    Q_region: np.ndarray | None = None
    ray_range: tuple[np.ndarray, np.ndarray] | None = None
    range_margin_px: int = 0
    ray_range_grid: WorkspaceGrid | None = None

    def supports_window(self, window_px: int) -> bool:
        """Whether the costs a ``window_px`` cost window reads are all held (always, without a ``ray_range``)."""
        return self.ray_range is None or window_px // 2 <= self.range_margin_px

    @property
    def hypotheses_used(self) -> float:
        """Mean share of the hypotheses inside each pixel's ``ray_range`` (1 without one)."""
        if self.ray_range is None:
            return 1.0
        lo, hi = self.ray_range
        return float(np.clip(hi - lo, 0, None).mean()) / self.hypotheses.count

    def normalised(self, mode: str = "eq3", window_px: int = 1) -> torch.Tensor:
        """Likelihood along each pixel's ray, (K, H, W) float32 >= 0; see :func:`normalise` (of the cost
        aggregated over ``window_px``, :func:`aggregate`), over each ray's ``ray_range`` when set."""
        if not self.supports_window(window_px):
            raise ValueError(
                f"cost window {window_px} px needs neighbours' costs {window_px // 2} px away, but this cost volume "
                f"(ray range 'workspace') holds them only {self.range_margin_px} px away: build it with that window"
            )
        return normalise(aggregate(self.S, window_px), mode, self.ray_range)


NORMALISATIONS = ("eq3", "ray_distribution")


def is_cost_window(window_px: int) -> bool:
    """True for a valid cost-aggregation window: an odd number of pixels >= 1 (1 = none)."""
    return window_px >= 1 and window_px % 2 == 1


def aggregate(S: torch.Tensor, window_px: int) -> torch.Tensor:
    """Mean of each depth slice of a (K, H, W) cost over a ``window_px`` x ``window_px`` square (edge pixels
    replicated); ``window_px`` 1 returns ``S`` itself.

    Cost aggregation (an option, not in GlassLoc): Jeon et al. 2015, whose phase shift the paper uses for F,
    filter each cost slice before taking a depth; a plain box is the simplest such filter. One pixel's ray
    difference is noisy on rendered and real light fields, and averaging it with its neighbours' at the same
    depth hypothesis keeps the depth of a surface while the noise averages out.
    """
    if not is_cost_window(window_px):
        raise ValueError(f"cost window must be an odd number of pixels >= 1, got {window_px}")
    if window_px == 1:
        return S
    if S.device.type == "cpu" and S.dtype == torch.float32:
        src = S.contiguous().numpy()
        out = np.empty_like(src)
        for k in range(src.shape[0]):  # OpenCV's box filter per slice: a few ms for 100 slices of 320^2
            cv2.blur(src[k], (window_px, window_px), dst=out[k], borderType=cv2.BORDER_REPLICATE)
        return torch.from_numpy(out)
    r = window_px // 2
    padded = torch.nn.functional.pad(S[None], (r, r, r, r), mode="replicate")
    return torch.nn.functional.avg_pool2d(padded, window_px, stride=1)[0]


def normalise(
    S: torch.Tensor, mode: str = "eq3", ray_range: tuple[np.ndarray, np.ndarray] | None = None
) -> torch.Tensor:
    """Per-ray likelihood of a (K, H, W) cost along axis 0; 0 where the ray's cost is constant or 0.

    ``"eq3"``: GlassLoc eq. 3 as printed, ``(max_k S_k - S) / sum_k S_k``. Its per-ray total,
    ``K max/sum - 1``, grows with the ray's contrast, so strongly textured rays (the table) outweigh weakly
    textured ones (through glass) everywhere along them.
    ``"ray_distribution"`` (an option, not the printed equation): the same numerator divided by its own sum over
    the ray, ``(max_k S_k - S) / sum_k (max_k S_k - S_k)``, so every ray is a distribution over its depths with
    total 1 and rays are compared by where along them the likelihood lies, not by their contrast.
    ``ray_range`` (two (H, W) int arrays ``[lo, hi)``, the ``"workspace"`` ray range): the max and the sums run
    over each pixel's own n hypotheses only, and the likelihood is 0 at the others. The sum is then scaled by
    K / n: it estimates the sum over all K hypotheses of the ray from its part inside the workspace, so a ray
    that grazes the workspace (a few hypotheses) does not pile its whole distribution onto them. Without that
    factor the box's edges held the volume's maximum (measured on the reflection-suppression scene: 2-3x the
    surface's likelihood), and "high likelihood" (eq. 4's candidates) meant "near the workspace's edge".
    """
    if mode not in NORMALISATIONS:
        raise ValueError(f"normalisation must be one of {NORMALISATIONS}, got {mode!r}")
    if S.device.type == "cpu" and S.dtype == torch.float32 and S.ndim == 3 and kernels.available():
        per_ray = mode == "ray_distribution"
        return torch.from_numpy(kernels.normalise_rays(S.contiguous().numpy(), per_ray, ray_range))
    if ray_range is None:
        top = S.max(dim=0, keepdim=True).values
        num = top - S
        total = S.sum(dim=0, keepdim=True) if mode == "eq3" else num.sum(dim=0, keepdim=True)
    else:  # max and sums over each ray's own n hypotheses, the sum scaled by K / n
        inside = torch.as_tensor(ray_ranges.in_range_mask(ray_range, S.shape[0]), device=S.device)
        top = torch.where(inside, S, torch.full_like(S, -torch.inf)).max(dim=0, keepdim=True).values
        num = torch.where(inside, top - S, torch.zeros_like(S))
        total = torch.where(inside, S, torch.zeros_like(S)) if mode == "eq3" else num
        total = total.sum(dim=0, keepdim=True) * S.shape[0] / inside.sum(dim=0, keepdim=True).clamp(min=1)
    safe = torch.where(total > 0, total, torch.ones_like(total))
    return torch.where(total > 0, num / safe, torch.zeros_like(S))


SHIFT_METHODS = ("chebyshev", "exact")
# Node images per group of views on the numba path (bytes): small enough that the one reused buffer's first-touch
# page faults cost little (600 MB of fresh 4 KiB pages took 0.19 s here), large enough for a few views.
NODE_GROUP_BYTES = 48 * 2**20
KERNELS = ("auto", "numba", "torch")


def ray_difference_volume(
    lf: LightField,
    hypotheses: DepthHypotheses,
    *,
    gradient_weight: float = 0.5,
    pad: int = 8,
    device: str | torch.device = "cpu",
    keep_squares: bool | np.ndarray = True,
    memory_budget_bytes: int = 512 * 2**20,
    progress: Callable[[str], None] | None = None,
    integer_shifts: bool = False,
    shift_method: str = "chebyshev",
    shift_tolerance: float = 1e-3,
    kernel: str = "auto",
    ray_range: tuple[np.ndarray, np.ndarray] | None = None,
    range_margin_px: int = ray_ranges.RANGE_MARGIN_PX,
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
    keep_squares : bool or (H, W) bool array
        Also accumulate ``Q = sum_a T^2`` (needed by reflection suppression): True at every pixel, or only where
        the mask is set (:func:`glassloc_ros.dlv.suppression.squares_masks`: the pixels eq. 4 can read). The
        numba kernel then skips the other pixels' squares (rows outside the mask's per-row column span); the
        result says where ``Q`` holds (``CostVolume.Q_region``).
    memory_budget_bytes : int
        Bound on the working memory of one depth chunk (exact) or one group of views' node images (chebyshev).
    progress : callable, optional
        Receives a short text line every ~10 % of the work.
    integer_shifts : bool
        Round every correspondence to whole pixels and shift by slicing instead of the frequency-domain phase
        shift: the crude plane sweep the method is compared against (a baseline, not the method).
    shift_method : {"chebyshev", "exact"}
        "exact": one phase shift (inverse FFT) per (depth, view, channel). "chebyshev" (default): exact phase
        shifts at a few Chebyshev nodes of each view's shift segment, interpolated to every depth; the number of
        nodes per view is the smallest whose error bound (:mod:`glassloc_ros.dlv.chebyshev`) is at most
        ``shift_tolerance``; a view that would need as many nodes as depths is shifted exactly.
    shift_tolerance : float
        Bound on |interpolated - exact| shifted pixel value (image units, [0, 1] images), chebyshev only.
    kernel : {"auto", "numba", "torch"}
        Ray-difference arithmetic: the fused numba kernel (CPU only), or torch (any device). "auto": numba on CPU
        when it imports, torch otherwise.
    ray_range : (lo, hi) of (H, W) int arrays, optional
        Each pixel's hypotheses ``[lo, hi)`` that fusion can read (:func:`..ray_range.workspace_ray_ranges`).
        The numba kernel then computes, per block of rows, only the union of the ranges of the rows within
        ``range_margin_px`` of the block (the other entries of S and Q stay 0), and the result normalises each
        ray over its own range. The torch kernel computes every depth (same values where the range holds).
    range_margin_px : int
        Rows (and columns) of neighbours whose ranges the computed depths include: the largest cost-window
        radius the cost volume then supports (:meth:`CostVolume.normalised`).

    Returns
    -------
    CostVolume
        With ``shift_nodes`` (nodes per sub-aperture) and ``shift_error_bound`` (max bound, 0 for exact).

    Raises
    ------
    ValueError
        Bad option (weight, pad, method, tolerance, kernel; numba requested where it cannot run).
    """
    if not 0.0 <= gradient_weight <= 1.0:
        raise ValueError(f"gradient_weight must be in [0, 1], got {gradient_weight}")
    if pad < 1:
        raise ValueError(f"pad must be >= 1, got {pad}")
    if shift_method not in SHIFT_METHODS:
        raise ValueError(f"shift_method must be one of {SHIFT_METHODS}, got {shift_method!r}")
    if not (np.isfinite(shift_tolerance) and shift_tolerance > 0):
        raise ValueError(f"shift_tolerance must be finite and > 0, got {shift_tolerance}")
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    if range_margin_px < 0:
        raise ValueError(f"range_margin_px must be >= 0, got {range_margin_px}")
    dev = torch.device(device)
    if kernel == "numba" and (dev.type != "cpu" or not kernels.available()):
        raise ValueError(
            f"kernel 'numba' needs device 'cpu' and numba installed (device {dev}, numba "
            f"{'available' if kernels.available() else 'missing'})"
        )
    use_numba = kernel != "torch" and dev.type == "cpu" and kernels.available() and not integer_shifts
    cam = lf.camera
    g, c, H, W = cam.grid, cam.centre, cam.height, cam.width
    views = torch.as_tensor(lf.views, device=dev).permute(0, 1, 4, 2, 3)  # (g, g, 3, H, W)
    offsets = cam.view_offsets().reshape(-1, 2)  # (g*g, 2) = (dt, ds)
    keep = [i for i in range(g * g) if i != c * g + c]
    A = len(keep)
    dt_np, ds_np = offsets[keep, 0], offsets[keep, 1]

    if dev.type == "cpu":
        padded, top, left = shift.pad_subapertures(np.asarray(lf.views, dtype=np.float32), keep, pad)
        padded = torch.from_numpy(padded)
    else:
        padded, top, left = shift.pad_images(views.reshape(g * g, 3, H, W)[keep], pad)  # (A, 3, Hp, Wp)
    Hp, Wp = padded.shape[-2:]
    centre_p, _, _ = shift.pad_images(views[c, c], pad)
    ring = (slice(top - 1, top + H + 1), slice(left - 1, left + W + 1))
    centre_ring = centre_p[..., ring[0], ring[1]].contiguous()  # (3, H+2, W+2)
    dx_step, dy_step = cam.disparity_per_step(hypotheses.depths)  # (K,) pixels per view step

    K = hypotheses.count
    S = torch.zeros((K, H, W), dtype=torch.float32, device=dev)
    squares_mask = _squares_mask(keep_squares, H, W)
    columns, region = None, None
    if isinstance(squares_mask, np.ndarray) and use_numba:
        columns, region = _column_spans(squares_mask)
    if squares_mask is False:
        Q = None
    elif columns is not None:  # calloc'd pages: rows the kernel never writes cost nothing
        Q = torch.from_numpy(np.zeros((K, H, W), dtype=np.float32))
    else:
        Q = torch.zeros((K, H, W), dtype=torch.float32, device=dev)
    w_col, w_grad = (1.0 - gradient_weight) / 3.0, gradient_weight / 2.0
    depth_rows = None
    if ray_range is not None:
        lo, hi = (np.asarray(r) for r in ray_range)
        if lo.shape != (H, W) or hi.shape != (H, W) or not (np.issubdtype(lo.dtype, np.integer) and
                                                             np.issubdtype(hi.dtype, np.integer)):  # fmt: skip
            raise ValueError(f"ray_range must be two ({H}, {W}) integer arrays, got {lo.shape}, {hi.shape}")
        ray_range = (np.clip(lo, 0, K).astype(np.int64), np.clip(hi, 0, K).astype(np.int64))
        depth_rows = ray_ranges.row_ranges(*ray_range, range_margin_px, K)
    ctx = _Context(
        S, Q, centre_ring, gradient_weight, w_col, w_grad, use_numba, progress, squares_columns=columns,
        depth_rows=depth_rows,
    )  # fmt: skip
    ranged = {"ray_range": ray_range, "range_margin_px": range_margin_px if ray_range is not None else 0}
    if integer_shifts:
        if disparity_range_px(lf, hypotheses) + 0.5 > pad - 1:
            raise ValueError(f"pad {pad} px is smaller than the largest integer shift plus the gradient ring")
        sx = np.rint(dt_np[None, :] * dx_step[:, None]).astype(np.int64)  # (K, A)
        sy = np.rint(ds_np[None, :] * dy_step[:, None]).astype(np.int64)
        chunk = _depth_chunk(K, A, Hp, Wp, memory_budget_bytes)
        for k0 in range(0, K, chunk):
            k1 = min(K, k0 + chunk)
            ctx.torch_add(k0, _integer_shift(padded, torch.as_tensor(sx[k0:k1]), torch.as_tensor(sy[k0:k1]), ring))
            ctx.report(k1 / K, f"ray differences: {k1}/{K} depths")
        return CostVolume(hypotheses, S, Q, A, Q_region=region, **ranged)
    X = shift.spectra(padded)  # (A, 3, Hp, Wr) complex64
    del padded
    if shift_method == "exact":
        sx = dt_np[None, :] * dx_step[:, None]  # (K, A) pixels
        sy = ds_np[None, :] * dy_step[:, None]
        chunk = _depth_chunk(K, A, Hp, Wp, memory_budget_bytes)
        for k0 in range(0, K, chunk):
            k1 = min(K, k0 + chunk)
            shifted = _shifted_ring(X, sx[k0:k1], sy[k0:k1], ring, (Hp, Wp))  # (kc, A, 3, H+2, W+2)
            if use_numba:
                kc = k1 - k0
                nodes = shifted.transpose(0, 1).contiguous().reshape(A * kc, 3, H + 2, W + 2)
                eye = np.broadcast_to(np.eye(kc, dtype=np.float32), (A, kc, kc)).copy()
                ctx.numba_add(k0, k1, nodes, np.arange(A) * kc, np.full(A, kc), eye)
            else:
                ctx.torch_add(k0, shifted)
            del shifted
            ctx.report(k1 / K, f"ray differences: {k1}/{K} depths")
        return CostVolume(
            hypotheses, S, Q, A, shift_nodes=np.full(A, K), shift_error_bound=0.0, Q_region=region, **ranged
        )
    counts, bound = _chebyshev_volume(
        ctx, X, hypotheses, dt_np, ds_np, dx_step, dy_step, ring, (Hp, Wp), shift_tolerance, memory_budget_bytes,
        NODE_GROUP_BYTES,
    )  # fmt: skip
    return CostVolume(hypotheses, S, Q, A, shift_nodes=counts, shift_error_bound=bound, Q_region=region, **ranged)


def _squares_mask(keep_squares: bool | np.ndarray, H: int, W: int) -> np.ndarray | bool | None:
    """False: no Q; None: Q at every pixel; else the (H, W) bool mask of pixels that need it."""
    if isinstance(keep_squares, (bool, np.bool_)):
        return None if keep_squares else False
    mask = np.asarray(keep_squares)
    if mask.shape != (H, W) or mask.dtype != bool:
        raise ValueError(f"keep_squares must be a bool or an ({H}, {W}) bool mask, got {mask.dtype} {mask.shape}")
    return mask


def _column_spans(mask: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Per-row [lo, hi) span of a (H, W) mask's columns (empty rows: 0, 0) and the region the spans cover."""
    W = mask.shape[1]
    rows = mask.any(axis=1)
    lo = np.where(rows, mask.argmax(axis=1), 0).astype(np.int64)
    hi = np.where(rows, W - mask[:, ::-1].argmax(axis=1), 0).astype(np.int64)
    cols = np.arange(W)[None, :]
    return (lo, hi), (cols >= lo[:, None]) & (cols < hi[:, None])


def disparity_range_px(lf: LightField, hypotheses: DepthHypotheses) -> float:
    """Largest |correspondence shift| (pixels) of the outermost sub-aperture over the hypotheses."""
    dx, dy = lf.camera.disparity_per_step(hypotheses.depths)
    return float(lf.camera.centre * max(np.abs(dx).max(), np.abs(dy).max()))
