"""The shift methods of :func:`glassloc_ros.dlv.cost.ray_difference_volume`: the ray differences (eq. 2) of
shifted sub-apertures, accumulated into ``S`` and ``Q``.

:class:`_Context` holds the accumulators and adds a block of shifted images (torch) or of interpolated node images
(the fused numba kernel, :func:`glassloc_ros.dlv.kernels.accumulate_ray_differences`); the integer and exact
methods shift at every depth (:func:`_integer_shift`, :func:`_shifted_ring`), the chebyshev method at a few nodes
per view (:func:`_chebyshev_volume`, :func:`_node_images`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from glassloc_ros.dlv import chebyshev, kernels, shift
from glassloc_ros.dlv.grid import DepthHypotheses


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


@dataclass
class _Context:
    """Accumulators and options shared by the shift methods of :func:`~glassloc_ros.dlv.cost.ray_difference_volume`."""

    S: torch.Tensor
    Q: torch.Tensor | None
    centre_ring: torch.Tensor
    gradient_weight: float
    w_col: float
    w_grad: float
    use_numba: bool
    progress: Callable[[str], None] | None
    next_report: float = 0.0
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    squares_columns: tuple[np.ndarray, np.ndarray] | None = None  # numba path: Q only in these per-row spans
    depth_rows: tuple[np.ndarray, np.ndarray] | None = None  # numba path: per-row depths [lo, hi) to compute

    def torch_add(self, k0: int, shifted: torch.Tensor) -> None:
        """Add the ray differences of (kc, A, 3, H+2, W+2) shifted ring images to depths k0.. (torch path)."""
        k1 = k0 + shifted.shape[0]
        T = _ray_difference(shifted, self.centre_ring, self.w_col, self.w_grad)  # (kc, A, H, W)
        self.S[k0:k1] += T.sum(dim=1)
        if self.Q is not None:
            self.Q[k0:k1] += T.square_().sum(dim=1)

    def numba_add(
        self, k0: int, k1: int, nodes: torch.Tensor | np.ndarray, start, count, weights: np.ndarray, origin=(0, 0)
    ) -> None:
        """Add the ray differences of interpolated node images to depths k0..k1 (fused numba kernel)."""
        if self.scratch is None:
            self.scratch = kernels.ray_difference_scratch(*self.S.shape[1:])
        rows = None
        if self.depth_rows is not None:  # this call's depths are k0..k1: its own indices
            rows = tuple(np.clip(r - k0, 0, k1 - k0) for r in self.depth_rows)
        kernels.accumulate_ray_differences(
            nodes.numpy() if isinstance(nodes, torch.Tensor) else nodes,
            np.asarray(start, dtype=np.int64),
            np.asarray(count, dtype=np.int64),
            np.ascontiguousarray(weights, dtype=np.float32),
            self.centre_ring.numpy(),
            self.gradient_weight,
            self.S.numpy()[k0:k1],
            None if self.Q is None else self.Q.numpy()[k0:k1],
            origin=origin,
            scratch=self.scratch,
            squares_columns=self.squares_columns,
            depth_rows=rows,
        )

    def report(self, fraction: float, text: str) -> None:
        if self.progress is not None and fraction >= self.next_report:
            self.progress(text)
            self.next_report = fraction + 0.1


def _depth_chunk(K: int, A: int, Hp: int, Wp: int, budget: int) -> int:
    per_depth = A * 3 * Hp * Wp * 4 * 4  # spectrum product, real images and the difference, bytes
    return int(max(1, min(K, budget // per_depth)))


def _shifted_ring(
    X: torch.Tensor, sx: np.ndarray, sy: np.ndarray, ring: tuple[slice, slice], size: tuple[int, int]
) -> torch.Tensor:
    """Exact phase shifts of the (A, 3, Hp, Wr) spectra by (m, A) shifts, cropped: (m, A, 3, H+2, W+2)."""
    dev = X.device
    ey, ex = shift.phase_ramps(torch.as_tensor(sx, device=dev), torch.as_tensor(sy, device=dev), *size)
    Y = X[None] * (ey * ex)[:, :, None]  # (m, A, 3, Hp, Wr)
    return shift.irfft2(Y, size)[..., ring[0], ring[1]]


def _chebyshev_volume(
    ctx: _Context,
    X: torch.Tensor,
    hypotheses: DepthHypotheses,
    dt: np.ndarray,
    ds: np.ndarray,
    dx_step: np.ndarray,
    dy_step: np.ndarray,
    ring: tuple[slice, slice],
    size: tuple[int, int],
    tolerance: float,
    budget: int,
    node_group_bytes: int,
) -> tuple[np.ndarray, float]:
    """The chebyshev shift method of :func:`~glassloc_ros.dlv.cost.ray_difference_volume` (see there and
    :mod:`.chebyshev`), into ``ctx``; returns (nodes per view, the largest error bound). ``node_group_bytes``:
    node images per group of views on the numba path."""
    K, A = hypotheses.count, len(dt)
    Hr, Wr = ring[0].stop - ring[0].start, ring[1].stop - ring[1].start
    # Shifts are dt * Dx(d), ds * Dy(d) with Dy affine in Dx (the camera model: Dy = fy/fx Dx): one scalar tau.
    p = dx_step if np.ptp(dx_step) > 0 else dy_step
    lo, hi = float(p.min()), float(p.max())
    tau = (2.0 * p - (hi + lo)) / (hi - lo) if hi > lo else np.zeros(K)
    basis = np.stack([np.ones(K), tau], axis=1)
    fx_, *_ = np.linalg.lstsq(basis, dx_step, rcond=None)
    fy_, *_ = np.linalg.lstsq(basis, dy_step, rcond=None)
    scale = 1e-9 * (1.0 + np.abs(dx_step).max() + np.abs(dy_step).max())
    if np.abs(basis @ fx_ - dx_step).max() > scale or np.abs(basis @ fy_ - dy_step).max() > scale:
        raise ValueError("chebyshev shifts need Dx, Dy affine in one parameter; use shift_method='exact'")
    counts, node_tau, bounds = np.zeros(A, dtype=np.int64), [], np.zeros(A)
    half_ranges = np.stack([dt * fx_[1], ds * fy_[1]], axis=1)  # (A, 2) pixels
    if ctx.use_numba:  # every view's |omega| histogram in one parallel pass (no |X| array)
        hists, xmaxes = kernels.omega_histograms(X.numpy(), half_ranges, size)
    else:
        mag = np.abs(X.numpy()) if X.device.type == "cpu" else X.abs().cpu().numpy()  # (A, 3, Hp, Wr)
        hists, xmaxes = zip(
            *(chebyshev.omega_histogram(mag[a], tuple(half_ranges[a]), full_size=size) for a in range(A)), strict=True
        )
        del mag
    for a in range(A):
        n, bounds[a] = chebyshev.nodes_from_histogram(hists[a], float(xmaxes[a]), tolerance, max_nodes=K - 1)
        if n >= K:  # no saving: shift exactly at the hypotheses themselves (one-hot weights)
            n, bounds[a] = K, 0.0
            node_tau.append(tau.copy())
        else:
            node_tau.append(chebyshev.lobatto_nodes(n))
        counts[a] = n
    nmax = int(counts.max())
    weights = np.zeros((A, K, nmax), dtype=np.float32)
    for a in range(A):
        weights[a, :, : counts[a]] = chebyshev.lagrange_weights(node_tau[a], tau)
    # numba: full padded node images in one buffer reused by every group (no crop copy; the kernel reads the ring
    # in place). Small groups keep that buffer, and so its first-touch page faults, small: the kernel streams the
    # S and Q rows once per view whatever the grouping.
    per_node = 3 * (size[0] * size[1] if ctx.use_numba else Hr * Wr) * 4
    group_budget = min(budget, node_group_bytes) if ctx.use_numba else budget
    groups, cur, used = [], [], 0
    for a in range(A):  # groups of views whose node images fit the budget
        if cur and used + counts[a] * per_node > group_budget:
            groups.append(cur)
            cur, used = [], 0
        cur.append(a)
        used += int(counts[a]) * per_node
    groups.append(cur)
    storage = None
    if ctx.use_numba:
        storage = np.empty((max(int(counts[g].sum()) for g in groups), 3, *size), dtype=np.float32)
    done = 0
    for members in groups:
        nodes = _node_images(X, members, counts, node_tau, fx_, fy_, dt, ds, ring, size, out=storage)
        start = np.concatenate([[0], np.cumsum(counts[members])[:-1]])
        if ctx.use_numba:
            origin = (ring[0].start, ring[1].start)
            ctx.numba_add(0, K, nodes, start, counts[members], weights[members], origin=origin)
        else:
            kc = _depth_chunk(K, len(members), *size, budget)
            w = torch.as_tensor(weights[members], device=X.device)
            for k0 in range(0, K, kc):
                k1 = min(K, k0 + kc)
                shifted = torch.empty((k1 - k0, len(members), 3, Hr, Wr), dtype=torch.float32, device=X.device)
                for m, a in enumerate(members):
                    n = int(counts[a])
                    block = nodes[start[m] : start[m] + n].reshape(n, -1)
                    shifted[:, m] = (w[m, k0:k1, :n] @ block).reshape(k1 - k0, 3, Hr, Wr)
                ctx.torch_add(k0, shifted)
                del shifted
        done += len(members)
        ctx.report(done / A, f"ray differences: {done}/{A} sub-apertures ({int(counts[members].sum())} nodes)")
    return counts, float(bounds.max(initial=0.0))


def _node_images(
    X: torch.Tensor,
    members: list[int],
    counts: np.ndarray,
    node_tau: list[np.ndarray],
    fx_: np.ndarray,
    fy_: np.ndarray,
    dt: np.ndarray,
    ds: np.ndarray,
    ring: tuple[slice, slice],
    size: tuple[int, int],
    batch: int = 16,
    out: np.ndarray | None = None,
) -> torch.Tensor | np.ndarray:
    """Exact phase-shifted images at each member view's nodes, in member order.

    Returns (sum of counts, 3, H+2, W+2) float32 ring crops, or, when ``out`` (a CPU float32 buffer of at least
    that many (3, Hp, Wp) images) is given, the full padded images written into it (a view of ``out``).
    """
    Hr, Wr = ring[0].stop - ring[0].start, ring[1].stop - ring[1].start
    dev = X.device
    total = int(counts[members].sum())
    cpu = dev.type == "cpu"
    if out is not None:
        if not cpu or out.dtype != np.float32 or out.shape[0] < total or out.shape[1:] != (X.shape[1], *size):
            raise ValueError(f"out must be a CPU float32 buffer of >= {total} x {(X.shape[1], *size)} images")
        full = out[:total]
    else:
        full = None
        out = torch.empty((total, 3, Hr, Wr), dtype=torch.float32, device=dev)
    # Every member's node shifts in member order: view index and the correspondence (pixels) at each node.
    view = np.concatenate([np.full(int(counts[a]), a, dtype=np.int64) for a in members])
    tau = np.concatenate([node_tau[a] for a in members])
    sx, sy = dt[view] * (fx_[0] + fx_[1] * tau), ds[view] * (fy_[0] + fy_[1] * tau)
    if cpu:
        _node_images_cpu(X.numpy(), view, sx, sy, ring, size, batch, full, out)
        return full if full is not None else out
    i0 = 0
    for a in members:
        i1 = i0 + int(counts[a])
        for i in range(i0, i1, batch):  # one view's spectra times a batch of its node ramps: no gather copy
            j = slice(i, min(i + batch, i1))
            ey, ex = shift.phase_ramps(torch.as_tensor(sx[j], device=dev), torch.as_tensor(sy[j], device=dev), *size)
            Y = X[a][None] * (ey * ex)[:, None]  # (b, 3, Hp, Wr)
            out[j] = shift.irfft2(Y, size)[..., ring[0], ring[1]]
        i0 = i1
    return out  # not CPU: ``out`` was not given (checked above)


def _node_images_cpu(
    X: np.ndarray,
    view: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    ring: tuple[slice, slice],
    size: tuple[int, int],
    batch: int,
    full: np.ndarray | None,
    cropped: torch.Tensor | None,
) -> None:
    """CPU part of :func:`_node_images`: into ``full`` (padded images) if given, else ring crops into ``cropped``.

    ``view``, ``sx``, ``sy``: each node's view index into X and its shift (pixels). The nodes go through in
    batches that cross view boundaries (one ramp computation for the group, no per-view Python overhead, full
    batches for the threads). Per batch: the spectra times the separable ramps (one numba pass; numpy without
    numba) into one reused buffer, then ducc0's inverse transform using that buffer as its scratch.
    """
    ey, ex = shift.phase_ramps(torch.as_tensor(sx), torch.as_tensor(sy), *size)
    ey, ex = ey.numpy()[..., 0], ex.numpy()[:, 0]  # (M, Hp), (M, Wr)
    buf = np.empty((batch, *X.shape[1:]), dtype=np.complex64)
    img = np.empty((batch, X.shape[1], *size), dtype=np.float32) if full is None else None
    for i in range(0, view.size, batch):
        b = min(batch, view.size - i)
        if kernels.available():
            kernels.phase_products(X, view[i : i + b], ey[i : i + b], ex[i : i + b], buf)
        else:
            for m in range(b):
                np.multiply(X[view[i + m]], ey[i + m, :, None] * ex[i + m, None, :], out=buf[m])
        if full is not None:
            shift.irfft2_cpu(buf[:b], size, out=full[i : i + b], overwrite_input=True)
        else:
            shift.irfft2_cpu(buf[:b], size, out=img[:b], overwrite_input=True)
            cropped[i : i + b] = torch.from_numpy(img[:b, :, ring[0], ring[1]])
