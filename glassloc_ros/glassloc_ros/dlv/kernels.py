"""Fused CPU kernel for the ray differences (numba): interpolate, difference, accumulate in one pass.

Why a compiled kernel: per viewpoint the ray difference touches 100 depths x 48 views x 3 channels x 322^2
samples (1.5e9); in torch every elementwise step (difference, abs, channel mean, gradients, sums, squares) is a
separate pass over memory, which made the stage memory-bound. Here each (row block, view, depth) is interpolated
from the view's node images into an L1/L2-sized buffer and reduced to ``S`` and ``Q`` at once.

Numba is optional: :func:`available` says whether it imports; callers fall back to the torch path otherwise.
"""

from __future__ import annotations

import numpy as np

try:  # numba is a pinned dependency, but the torch path must keep working without it
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None


def available() -> bool:
    """True if the numba kernel can be used."""
    return numba is not None


if numba is not None:

    @njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
    def _accumulate(nodes, start, count, weights, centre, w_col, w_grad, S, Q, keep_q, rows):  # pragma: no cover
        A = start.shape[0]
        K, H, W = S.shape
        Wr = W + 2
        nblocks = (H + rows - 1) // rows
        for b in prange(nblocks):
            r0 = b * rows
            nr = min(H, r0 + rows) - r0
            buf = np.empty((3, rows + 2, Wr), dtype=np.float32)
            grey = np.empty((rows + 2, Wr), dtype=np.float32)
            for a in range(A):
                s0 = start[a]
                n = count[a]
                for k in range(K):
                    for c in range(3):
                        for i in range(nr + 2):
                            row = buf[c, i]
                            cen = centre[c, r0 + i]
                            first = True
                            for j in range(n):
                                wj = weights[a, k, j]
                                if wj == 0.0:
                                    continue
                                src = nodes[s0 + j, c, r0 + i]
                                if first:
                                    for x in range(Wr):
                                        row[x] = wj * src[x] - cen[x]
                                    first = False
                                else:
                                    for x in range(Wr):
                                        row[x] += wj * src[x]
                            if first:
                                for x in range(Wr):
                                    row[x] = -cen[x]
                    for i in range(nr + 2):
                        for x in range(Wr):
                            grey[i, x] = buf[0, i, x] + buf[1, i, x] + buf[2, i, x]
                    for i in range(1, nr + 1):
                        srow = S[k, r0 + i - 1]
                        qrow = Q[k, r0 + i - 1]
                        for x in range(1, W + 1):
                            t = w_col * (abs(buf[0, i, x]) + abs(buf[1, i, x]) + abs(buf[2, i, x])) + w_grad * (
                                abs(grey[i, x + 1] - grey[i, x - 1]) + abs(grey[i + 1, x] - grey[i - 1, x])
                            )
                            srow[x - 1] += t
                            if keep_q:
                                qrow[x - 1] += t * t


def accumulate_ray_differences(
    nodes: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    weights: np.ndarray,
    centre_ring: np.ndarray,
    gradient_weight: float,
    S: np.ndarray,
    Q: np.ndarray | None,
    *,
    rows_per_block: int = 8,
) -> None:
    """Add ``sum_a T_a`` to ``S`` and ``sum_a T_a^2`` to ``Q`` (in place) for views given by node images.

    The shifted ring image of view a at depth k is ``sum_j weights[a, k, j] nodes[start[a] + j]`` (Chebyshev
    interpolation, or exact shifts with one-hot weights); T is eq. 2's ray difference (``cost`` module doc).

    Parameters
    ----------
    nodes : (M, 3, H + 2, W + 2) float32, C-contiguous
        Node images of all views, cropped to the 1 px ring around the centre image.
    start, count : (A,) int64
        First node and number of nodes of each view.
    weights : (A, K, max count) float32
        Interpolation weights per view and depth (zeros are skipped).
    centre_ring : (3, H + 2, W + 2) float32
        Centre view with the same ring.
    gradient_weight : float
        w of eq. 2 (colour weight 1 - w).
    S, Q : (K, H, W) float32, C-contiguous
        Accumulators (Q may be None).
    rows_per_block : int
        Output rows per parallel work item (the buffers of one item stay in cache).
    """
    if numba is None:
        raise RuntimeError("numba is not installed: use the torch path (kernel='torch')")
    for name, arr in (("nodes", nodes), ("weights", weights), ("centre_ring", centre_ring), ("S", S)):
        if arr.dtype != np.float32 or not arr.flags.c_contiguous:
            raise TypeError(f"{name} must be C-contiguous float32, got {arr.dtype}")
    if Q is not None and (Q.dtype != np.float32 or not Q.flags.c_contiguous or Q.shape != S.shape):
        raise TypeError("Q must be C-contiguous float32 with the shape of S")
    K, H, W = S.shape
    if nodes.shape[1:] != (3, H + 2, W + 2) or centre_ring.shape != (3, H + 2, W + 2):
        raise ValueError(f"node/centre images must be (3, {H + 2}, {W + 2}), got {nodes.shape[1:]}")
    if weights.shape[:2] != (start.size, K) or count.size != start.size:
        raise ValueError(f"weights must be (A, {K}, n) with A = {start.size}, got {weights.shape}")
    if int((start + count).max(initial=0)) > nodes.shape[0] or int(count.max(initial=0)) > weights.shape[2]:
        raise ValueError("start/count point outside the node images or weights")
    w_col = np.float32((1.0 - gradient_weight) / 3.0)
    w_grad = np.float32(gradient_weight / 4.0 / 3.0)  # central differences /2, (|dx| + |dy|) / 2, grey = sum / 3
    _accumulate(
        nodes,
        start.astype(np.int64),
        count.astype(np.int64),
        weights,
        centre_ring,
        w_col,
        w_grad,
        S,
        Q if Q is not None else S,  # not written when keep_q is False
        Q is not None,
        int(rows_per_block),
    )
