"""Fused CPU kernels (numba) of the cost stage: the ray differences (interpolate, difference, accumulate in one
pass) and the per-ray normalisation of eq. 3.

Why a compiled kernel: per viewpoint the ray difference touches 100 depths x 48 views x 3 channels x 322^2
samples (1.5e9); in torch every elementwise step (difference, abs, channel mean, gradients, sums, squares) is a
separate pass over memory, which made the stage memory-bound. Here each (row block, view, depth) is interpolated
from the view's node images into an L1/L2-sized buffer and reduced to ``S`` and ``Q`` at once.

Numba is optional: :func:`available` says whether it imports; callers fall back to the torch path otherwise.
The shift stage's kernels are in :mod:`glassloc_ros.dlv.shift_kernels`, the fusion stage's in
:mod:`glassloc_ros.dlv.fusion_kernels`; their public functions are importable from here too.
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

    @njit(inline="always", fastmath=True, boundscheck=False)
    def _interp1(row, cen, nodes, s0, c, y, ox, w, lo, hi):  # pragma: no cover
        # row = sum_j w[j] node_j - centre over the window [lo, hi), four nodes per pass
        Wr = row.shape[0]
        for x in range(Wr):
            row[x] = -cen[x]
        j = lo
        while j + 3 < hi:
            w0, w1, w2, w3 = w[j], w[j + 1], w[j + 2], w[j + 3]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            sb = nodes[s0 + j + 1, c, y, ox : ox + Wr]
            sc = nodes[s0 + j + 2, c, y, ox : ox + Wr]
            sd = nodes[s0 + j + 3, c, y, ox : ox + Wr]
            for x in range(Wr):
                row[x] += (w0 * sa[x] + w1 * sb[x]) + (w2 * sc[x] + w3 * sd[x])
            j += 4
        while j < hi:
            w0 = w[j]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            for x in range(Wr):
                row[x] += w0 * sa[x]
            j += 1

    @njit(inline="always", fastmath=True, boundscheck=False)
    def _interp4(ra, rb, rc, rd, cen, nodes, s0, c, y, ox, wa, wb, wc, wd, lo, hi):  # pragma: no cover
        # Four depths' rows from the same node rows (weights are 0 outside each depth's own window): per x, four
        # node loads feed sixteen FMAs, against one load/store of the row per four FMAs one depth at a time.
        Wr = ra.shape[0]
        j = lo
        if j + 3 < hi:  # the first four nodes also write the -centre start (one pass fewer over the rows)
            a0, a1, a2, a3 = wa[j], wa[j + 1], wa[j + 2], wa[j + 3]
            b0, b1, b2, b3 = wb[j], wb[j + 1], wb[j + 2], wb[j + 3]
            c0, c1, c2, c3 = wc[j], wc[j + 1], wc[j + 2], wc[j + 3]
            d0, d1, d2, d3 = wd[j], wd[j + 1], wd[j + 2], wd[j + 3]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            sb = nodes[s0 + j + 1, c, y, ox : ox + Wr]
            sc = nodes[s0 + j + 2, c, y, ox : ox + Wr]
            sd = nodes[s0 + j + 3, c, y, ox : ox + Wr]
            for x in range(Wr):
                v0, v1, v2, v3 = sa[x], sb[x], sc[x], sd[x]
                v = -cen[x]
                ra[x] = v + ((a0 * v0 + a1 * v1) + (a2 * v2 + a3 * v3))
                rb[x] = v + ((b0 * v0 + b1 * v1) + (b2 * v2 + b3 * v3))
                rc[x] = v + ((c0 * v0 + c1 * v1) + (c2 * v2 + c3 * v3))
                rd[x] = v + ((d0 * v0 + d1 * v1) + (d2 * v2 + d3 * v3))
            j += 4
        else:
            for x in range(Wr):
                v = -cen[x]
                ra[x] = v
                rb[x] = v
                rc[x] = v
                rd[x] = v
        while j + 3 < hi:
            a0, a1, a2, a3 = wa[j], wa[j + 1], wa[j + 2], wa[j + 3]
            b0, b1, b2, b3 = wb[j], wb[j + 1], wb[j + 2], wb[j + 3]
            c0, c1, c2, c3 = wc[j], wc[j + 1], wc[j + 2], wc[j + 3]
            d0, d1, d2, d3 = wd[j], wd[j + 1], wd[j + 2], wd[j + 3]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            sb = nodes[s0 + j + 1, c, y, ox : ox + Wr]
            sc = nodes[s0 + j + 2, c, y, ox : ox + Wr]
            sd = nodes[s0 + j + 3, c, y, ox : ox + Wr]
            for x in range(Wr):
                v0, v1, v2, v3 = sa[x], sb[x], sc[x], sd[x]
                ra[x] += (a0 * v0 + a1 * v1) + (a2 * v2 + a3 * v3)
                rb[x] += (b0 * v0 + b1 * v1) + (b2 * v2 + b3 * v3)
                rc[x] += (c0 * v0 + c1 * v1) + (c2 * v2 + c3 * v3)
                rd[x] += (d0 * v0 + d1 * v1) + (d2 * v2 + d3 * v3)
            j += 4
        while j + 1 < hi:
            a0, a1, b0, b1 = wa[j], wa[j + 1], wb[j], wb[j + 1]
            c0, c1, d0, d1 = wc[j], wc[j + 1], wd[j], wd[j + 1]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            sb = nodes[s0 + j + 1, c, y, ox : ox + Wr]
            for x in range(Wr):
                v0, v1 = sa[x], sb[x]
                ra[x] += a0 * v0 + a1 * v1
                rb[x] += b0 * v0 + b1 * v1
                rc[x] += c0 * v0 + c1 * v1
                rd[x] += d0 * v0 + d1 * v1
            j += 2
        while j < hi:
            a0, b0, c0, d0 = wa[j], wb[j], wc[j], wd[j]
            sa = nodes[s0 + j, c, y, ox : ox + Wr]
            for x in range(Wr):
                v0 = sa[x]
                ra[x] += a0 * v0
                rb[x] += b0 * v0
                rc[x] += c0 * v0
                rd[x] += d0 * v0
            j += 1


if numba is not None:

    @njit(inline="always", fastmath=True, boundscheck=False)
    def _ray_t(c0, c1, c2, gm, g0, gp, x, w_col, w_grad):  # pragma: no cover
        # eq. 2 at column x: colour differences (buffers hold shifted - centre) and the grey gradient difference
        return w_col * (abs(c0[x]) + abs(c1[x]) + abs(c2[x])) + w_grad * (abs(g0[x + 2] - g0[x]) + abs(gp[x] - gm[x]))

    @njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
    def _accumulate(
        nodes,
        oy,
        ox,
        start,
        jlo,
        jhi,
        weights,
        centre,
        w_col,
        w_grad,
        S,
        Q,
        q_lo,
        q_hi,
        k_lo,
        k_hi,
        order,
        bufs,
        greys,
        trows,
    ):  # pragma: no cover
        # Loop order: for one (row block, view), the node rows of one (channel, row) stay in L1 while they are
        # combined for a block of kb depths; the depth block's buffers stay in L2 for the T pass. Row block b
        # computes only the depths k_lo[b] <= k < k_hi[b] (its rays' range inside the workspace, or all); blocks
        # run in ``order``, which spreads unequal blocks evenly over the threads' static chunks.
        A = start.shape[0]
        H, W = S.shape[1], S.shape[2]
        Wr = W + 2
        nblocks, kb = bufs.shape[0], bufs.shape[1]
        rows = bufs.shape[3] - 2
        for ib in prange(nblocks):
            b = order[ib]
            r0 = b * rows
            nr = min(H, r0 + rows) - r0
            buf = bufs[b]  # caller-owned scratch: no allocation (and page faults) per call and block
            grey = greys[b]
            kb_lo, kb_hi = k_lo[b], k_hi[b]
            for a in range(A):
                s0 = start[a]
                for k0 in range(kb_lo, kb_hi, kb):
                    nk = min(kb_hi, k0 + kb) - k0
                    for c in range(3):
                        for i in range(nr + 2):
                            cen = centre[c, r0 + i]
                            y = oy + r0 + i
                            kk = 0
                            while kk + 3 < nk:  # four depths at once: each node row loaded once for all four
                                k = k0 + kk
                                lo = min(min(jlo[a, k], jlo[a, k + 1]), min(jlo[a, k + 2], jlo[a, k + 3]))
                                hi = max(max(jhi[a, k], jhi[a, k + 1]), max(jhi[a, k + 2], jhi[a, k + 3]))
                                _interp4(
                                    buf[kk, c, i],
                                    buf[kk + 1, c, i],
                                    buf[kk + 2, c, i],
                                    buf[kk + 3, c, i],
                                    cen,
                                    nodes,
                                    s0,
                                    c,
                                    y,
                                    ox,
                                    weights[a, k],
                                    weights[a, k + 1],
                                    weights[a, k + 2],
                                    weights[a, k + 3],
                                    lo,
                                    hi,
                                )
                                kk += 4
                            while kk < nk:
                                k = k0 + kk
                                _interp1(buf[kk, c, i], cen, nodes, s0, c, y, ox, weights[a, k], jlo[a, k], jhi[a, k])
                                kk += 1
                    for kk in range(nk):
                        k = k0 + kk
                        for i in range(nr + 2):
                            g = grey[i]
                            c0, c1, c2 = buf[kk, 0, i], buf[kk, 1, i], buf[kk, 2, i]
                            for x in range(Wr):
                                g[x] = c0[x] + c1[x] + c2[x]
                        for i in range(1, nr + 1):
                            y = r0 + i - 1
                            srow = S[k, y]
                            c0, c1, c2 = buf[kk, 0, i, 1:], buf[kk, 1, i, 1:], buf[kk, 2, i, 1:]
                            gm, g0, gp = grey[i - 1, 1:], grey[i], grey[i + 1, 1:]
                            lo, hi = q_lo[y], q_hi[y]
                            if hi > lo:  # this row holds pixels whose T^2 eq. 4 may read: keep T for them
                                trow = trows[b]
                                for x in range(W):
                                    t = _ray_t(c0, c1, c2, gm, g0, gp, x, w_col, w_grad)
                                    srow[x] += t
                                    trow[x] = t
                                qrow = Q[k, y]
                                for x in range(lo, hi):
                                    qrow[x] += trow[x] * trow[x]
                            else:
                                for x in range(W):
                                    srow[x] += _ray_t(c0, c1, c2, gm, g0, gp, x, w_col, w_grad)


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
    rows_per_block: int = 16,
    depths_per_block: int = 16,
    origin: tuple[int, int] = (0, 0),
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    squares_columns: tuple[np.ndarray, np.ndarray] | None = None,
    depth_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Add ``sum_a T_a`` to ``S`` and ``sum_a T_a^2`` to ``Q`` (in place) for views given by node images.

    The shifted ring image of view a at depth k is ``sum_j weights[a, k, j] nodes[start[a] + j]`` (Chebyshev
    interpolation, or exact shifts with one-hot weights); T is eq. 2's ray difference (``cost`` module doc).

    Parameters
    ----------
    nodes : (M, 3, Hn, Wn) float32, C-contiguous
        Node images of all views; the 1 px ring around the centre image is rows ``origin[0] .. origin[0] + H + 1``
        and columns ``origin[1] .. origin[1] + W + 1`` (so padded images need no crop copy).
    start, count : (A,) int64
        First node and number of nodes of each view.
    weights : (A, K, max count) float32
        Interpolation weights per view and depth (zeros are skipped).
    centre_ring : (3, H + 2, W + 2) float32
        Centre view with the same ring.
    gradient_weight : float
        w of eq. 2 (colour weight 1 - w).
    S, Q : (K, H, W) float32, C-contiguous
        Accumulators (Q may be None: no squares).
    rows_per_block, depths_per_block : int
        Output rows per parallel work item and depths per inner block (sized so the buffers stay in cache).
    origin : (row, column)
        Where the ring starts in the node images.
    scratch : tuple of arrays, optional
        :func:`ray_difference_scratch` of the same sizes, for callers that call repeatedly (one view group at a
        time); allocated here when None.
    squares_columns : (lo, hi), optional
        (H,) int arrays: Q is accumulated only at columns ``lo[y] <= x < hi[y]`` of row y (none where lo >= hi),
        the pixels whose squares reflection suppression can read (:func:`..suppression.squares_masks`); None:
        every pixel. T^2 is the costly half of the accumulator traffic, and most pixels never need it.
    depth_rows : (lo, hi), optional
        (H,) int arrays: row y needs only the depths ``lo[y] <= k < hi[y]`` (indices into S's first axis;
        :func:`..ray_range.row_ranges`). Each block of ``rows_per_block`` rows computes the union of its rows'
        ranges and leaves S and Q untouched at the other depths; None: every depth.
    """
    if numba is None:
        raise RuntimeError("numba is not installed: use the torch path (kernel='torch')")
    for name, arr in (("nodes", nodes), ("weights", weights), ("centre_ring", centre_ring), ("S", S)):
        if arr.dtype != np.float32 or not arr.flags.c_contiguous:
            raise TypeError(f"{name} must be C-contiguous float32, got {arr.dtype}")
    if Q is not None and (Q.dtype != np.float32 or not Q.flags.c_contiguous or Q.shape != S.shape):
        raise TypeError("Q must be C-contiguous float32 with the shape of S")
    K, H, W = S.shape
    oy, ox = int(origin[0]), int(origin[1])
    if (
        nodes.ndim != 4
        or nodes.shape[1] != 3
        or min(oy, ox) < 0
        or nodes.shape[2] < oy + H + 2
        or nodes.shape[3] < ox + W + 2
        or centre_ring.shape != (3, H + 2, W + 2)
    ):
        raise ValueError(
            f"node images {nodes.shape[1:]} must hold a (3, {H + 2}, {W + 2}) ring at {origin}, centre "
            f"{centre_ring.shape}"
        )
    if weights.shape[:2] != (start.size, K) or count.size != start.size:
        raise ValueError(f"weights must be (A, {K}, n) with A = {start.size}, got {weights.shape}")
    if int((start + count).max(initial=0)) > nodes.shape[0] or int(count.max(initial=0)) > weights.shape[2]:
        raise ValueError("start/count point outside the node images or weights")
    w_col = np.float32((1.0 - gradient_weight) / 3.0)
    w_grad = np.float32(gradient_weight / 4.0 / 3.0)  # central differences /2, (|dx| + |dy|) / 2, grey = sum / 3
    nz = weights != 0
    nz &= np.arange(weights.shape[2])[None, None, :] < count[:, None, None]
    any_nz = nz.any(axis=2)
    jlo = np.where(any_nz, nz.argmax(axis=2), 0).astype(np.int64)
    jhi = np.where(any_nz, weights.shape[2] - nz[:, :, ::-1].argmax(axis=2), 0).astype(np.int64)
    if scratch is None:
        scratch = ray_difference_scratch(H, W, rows_per_block, depths_per_block)
    bufs, greys, trows = scratch
    rows = bufs.shape[3] - 2
    if (
        bufs.shape != (-(-H // rows), bufs.shape[1], 3, rows + 2, W + 2)
        or greys.shape != (bufs.shape[0], rows + 2, W + 2)
        or trows.shape != (bufs.shape[0], W)
    ):
        raise ValueError(f"scratch {bufs.shape}, {greys.shape}, {trows.shape} does not fit {H}x{W} images")
    if Q is None:
        q_lo = q_hi = np.zeros(H, dtype=np.int64)
    elif squares_columns is None:
        q_lo, q_hi = np.zeros(H, dtype=np.int64), np.full(H, W, dtype=np.int64)
    else:
        q_lo, q_hi = _per_row_intervals(squares_columns, H, W, "squares_columns")
    nblocks = bufs.shape[0]
    if depth_rows is None:
        k_lo, k_hi = np.zeros(nblocks, dtype=np.int64), np.full(nblocks, K, dtype=np.int64)
    else:
        r_lo, r_hi = _per_row_intervals(depth_rows, H, K, "depth_rows")
        r_lo = np.where(r_hi > r_lo, r_lo, K)  # empty rows take no part in their block's union
        pad = nblocks * rows - H
        k_lo = np.pad(r_lo, (0, pad), constant_values=K).reshape(nblocks, rows).min(axis=1)
        k_hi = np.pad(r_hi, (0, pad)).reshape(nblocks, rows).max(axis=1)
        k_lo = np.minimum(k_lo, k_hi)
    order = balanced_order(k_hi - k_lo, numba.get_num_threads())
    _accumulate(
        nodes,
        oy,
        ox,
        start.astype(np.int64),
        jlo,
        jhi,
        weights,
        centre_ring,
        w_col,
        w_grad,
        S,
        Q if Q is not None else S,  # not written: every row's column interval is empty
        q_lo,
        q_hi,
        k_lo.astype(np.int64),
        k_hi.astype(np.int64),
        order,
        bufs,
        greys,
        trows,
    )


def _per_row_intervals(pair, H: int, upper: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two (H,) int64 arrays ``[lo, hi)`` clipped to [0, upper]; ValueError naming ``name`` on other shapes."""
    lo, hi = (np.clip(np.asarray(x, dtype=np.int64), 0, upper) for x in pair)
    if lo.shape != (H,) or hi.shape != (H,):
        raise ValueError(f"{name} must be two ({H},) arrays, got {lo.shape}, {hi.shape}")
    return lo, hi


def balanced_order(work: np.ndarray, threads: int) -> np.ndarray:
    """An order of work items whose consecutive chunks (one per thread, as a static parallel loop splits them)
    hold about equal work: the items, largest first, each to the least-loaded chunk that has room.

    Workspace ray ranges make the cost kernel's row blocks unequal (the image's top rows see more of the box
    than its bottom rows); split in index order, one thread got 16 % of the depths fewer than the other.
    """
    n = work.size
    threads = max(1, min(int(threads), n))
    sizes = [n // threads + (1 if t < n % threads else 0) for t in range(threads)]
    piles: list[list[int]] = [[] for _ in range(threads)]
    load = np.zeros(threads)
    for item in np.argsort(-np.asarray(work), kind="stable"):
        open_piles = [t for t in range(threads) if len(piles[t]) < sizes[t]]
        t = min(open_piles, key=lambda p: load[p])
        piles[t].append(int(item))
        load[t] += work[item]
    return np.array([i for pile in piles for i in pile], dtype=np.int64)


def ray_difference_scratch(H: int, W: int, rows_per_block: int = 16, depths_per_block: int = 16):
    """Per-block scratch buffers of :func:`accumulate_ray_differences` for (H, W) centre images."""
    nblocks = -(-H // rows_per_block)
    return (
        np.empty((nblocks, depths_per_block, 3, rows_per_block + 2, W + 2), dtype=np.float32),
        np.empty((nblocks, rows_per_block + 2, W + 2), dtype=np.float32),
        np.empty((nblocks, W), dtype=np.float32),
    )


if numba is not None:

    @njit(parallel=True, fastmath=False, cache=True, boundscheck=False)
    def _normalise(S, per_ray, out):  # pragma: no cover
        K, H, W = S.shape
        for y in prange(H):
            top = S[0, y].copy()
            tot = np.zeros(W, dtype=np.float64)
            for k in range(K):
                row = S[k, y]
                for x in range(W):
                    v = row[x]
                    if v > top[x]:
                        top[x] = v
                    tot[x] += v
            for x in range(W):
                tot[x] = K * np.float64(top[x]) - tot[x] if per_ray else tot[x]
            for k in range(K):
                row = S[k, y]
                orow = out[k, y]
                for x in range(W):
                    t = tot[x]
                    orow[x] = np.float32((top[x] - row[x]) / t) if t > 0 else np.float32(0.0)

    @njit(parallel=True, fastmath=False, cache=True, boundscheck=False)
    def _normalise_ranged(S, per_ray, lo, hi, out):  # pragma: no cover
        K, H, W = S.shape
        for y in prange(H):
            top = np.full(W, -np.inf, dtype=np.float32)
            tot = np.zeros(W, dtype=np.float64)
            r_lo, r_hi = K, 0
            for x in range(W):
                if hi[y, x] > lo[y, x]:
                    r_lo = min(r_lo, lo[y, x])
                    r_hi = max(r_hi, hi[y, x])
            for k in range(r_lo, r_hi):
                row = S[k, y]
                for x in range(W):
                    if lo[y, x] <= k < hi[y, x]:
                        v = row[x]
                        if v > top[x]:
                            top[x] = v
                        tot[x] += v
            for x in range(W):  # the ray's sum over all K hypotheses estimated from its n in range: x K / n
                n = hi[y, x] - lo[y, x]
                if n <= 0:
                    tot[x] = 0.0
                elif per_ray:
                    tot[x] = (n * np.float64(top[x]) - tot[x]) * K / n
                else:
                    tot[x] = tot[x] * K / n
            for k in range(K):
                row = S[k, y]
                orow = out[k, y]
                for x in range(W):
                    t = tot[x]
                    inside = lo[y, x] <= k < hi[y, x]
                    orow[x] = np.float32((top[x] - row[x]) / t) if inside and t > 0 else np.float32(0.0)


def normalise_rays(S: np.ndarray, per_ray: bool, ray_range: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Eq. 3 (or the per-ray distribution) of a (K, H, W) float32 cost along axis 0, in one parallel pass.

    The same values as :func:`glassloc_ros.dlv.cost.normalise` (sums in float64 here), without its five torch
    passes and temporaries over the volume. ``ray_range`` (two (H, W) int arrays, ``[lo, hi)`` per pixel):
    each ray over its own hypotheses only, 0 elsewhere (``cost.normalise``).
    """
    if numba is None:
        raise RuntimeError("numba is not installed")
    if S.dtype != np.float32 or S.ndim != 3 or not S.flags.c_contiguous:
        raise TypeError(f"S must be a C-contiguous (K, H, W) float32 array, got {S.dtype} {S.shape}")
    out = np.empty_like(S)
    if ray_range is None:
        _normalise(S, bool(per_ray), out)
        return out
    lo, hi = (np.ascontiguousarray(r, dtype=np.int64) for r in ray_range)
    if lo.shape != S.shape[1:] or hi.shape != S.shape[1:]:
        raise ValueError(f"ray_range must be two {S.shape[1:]} arrays, got {lo.shape}, {hi.shape}")
    _normalise_ranged(S, bool(per_ray), lo, hi, out)
    return out


# The fusion and shift stages' kernels live in their own modules; their public names stay importable from here.
from glassloc_ros.dlv.fusion_kernels import fuse_view as fuse_view  # noqa: E402
from glassloc_ros.dlv.fusion_kernels import index_to_camera as index_to_camera  # noqa: E402
from glassloc_ros.dlv.fusion_kernels import near_mask as near_mask  # noqa: E402
from glassloc_ros.dlv.shift_kernels import omega_histograms as omega_histograms  # noqa: E402
from glassloc_ros.dlv.shift_kernels import phase_products as phase_products  # noqa: E402
