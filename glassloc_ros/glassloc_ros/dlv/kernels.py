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
    def _accumulate(nodes, start, jlo, jhi, weights, centre, w_col, w_grad, S, Q, keep_q, rows, kb):  # pragma: no cover
        # Loop order: for one (row block, view), the node rows of one (channel, row) stay in L1 while they are
        # combined for a block of kb depths; the depth block's buffers stay in L2 for the T pass.
        A = start.shape[0]
        K, H, W = S.shape
        Wr = W + 2
        nblocks = (H + rows - 1) // rows
        for b in prange(nblocks):
            r0 = b * rows
            nr = min(H, r0 + rows) - r0
            buf = np.empty((kb, 3, rows + 2, Wr), dtype=np.float32)
            grey = np.empty((rows + 2, Wr), dtype=np.float32)
            for a in range(A):
                s0 = start[a]
                for k0 in range(0, K, kb):
                    nk = min(K, k0 + kb) - k0
                    for c in range(3):
                        for i in range(nr + 2):
                            cen = centre[c, r0 + i]
                            for kk in range(nk):
                                k = k0 + kk
                                row = buf[kk, c, i]
                                for x in range(Wr):
                                    row[x] = -cen[x]
                                j = jlo[a, k]
                                hi = jhi[a, k]
                                while j + 3 < hi:  # four nodes per pass: fewer loads/stores of row
                                    w0 = weights[a, k, j]
                                    w1 = weights[a, k, j + 1]
                                    w2 = weights[a, k, j + 2]
                                    w3 = weights[a, k, j + 3]
                                    sa = nodes[s0 + j, c, r0 + i]
                                    sb = nodes[s0 + j + 1, c, r0 + i]
                                    sc = nodes[s0 + j + 2, c, r0 + i]
                                    sd = nodes[s0 + j + 3, c, r0 + i]
                                    for x in range(Wr):
                                        row[x] += (w0 * sa[x] + w1 * sb[x]) + (w2 * sc[x] + w3 * sd[x])
                                    j += 4
                                while j < hi:
                                    w0 = weights[a, k, j]
                                    sa = nodes[s0 + j, c, r0 + i]
                                    for x in range(Wr):
                                        row[x] += w0 * sa[x]
                                    j += 1
                    for kk in range(nk):
                        k = k0 + kk
                        for i in range(nr + 2):
                            for x in range(Wr):
                                grey[i, x] = buf[kk, 0, i, x] + buf[kk, 1, i, x] + buf[kk, 2, i, x]
                        for i in range(1, nr + 1):
                            srow = S[k, r0 + i - 1]
                            qrow = Q[k, r0 + i - 1]
                            for x in range(1, W + 1):
                                t = w_col * (
                                    abs(buf[kk, 0, i, x]) + abs(buf[kk, 1, i, x]) + abs(buf[kk, 2, i, x])
                                ) + w_grad * (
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
    rows_per_block: int = 16,
    depths_per_block: int = 16,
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
    rows_per_block, depths_per_block : int
        Output rows per parallel work item and depths per inner block (sized so the buffers stay in cache).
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
    nz = weights != 0
    nz &= np.arange(weights.shape[2])[None, None, :] < count[:, None, None]
    any_nz = nz.any(axis=2)
    jlo = np.where(any_nz, nz.argmax(axis=2), 0).astype(np.int64)
    jhi = np.where(any_nz, weights.shape[2] - nz[:, :, ::-1].argmax(axis=2), 0).astype(np.int64)
    _accumulate(
        nodes,
        start.astype(np.int64),
        jlo,
        jhi,
        weights,
        centre_ring,
        w_col,
        w_grad,
        S,
        Q if Q is not None else S,  # not written when keep_q is False
        Q is not None,
        int(rows_per_block),
        int(depths_per_block),
    )


if numba is not None:

    @njit(parallel=True, fastmath=False, cache=True)
    def _fuse_view(F, Mx, m0, x0, ny, nz, cam, coef, inverse, acc, cnt):  # pragma: no cover
        K, H, W = F.shape
        fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
        a, b = coef[0], coef[1]
        for ix in prange(acc.shape[0]):
            gx = x0 + ix
            for iy in range(ny):
                bx = m0[0] + Mx[0, 0] * gx + Mx[0, 1] * iy
                by = m0[1] + Mx[1, 0] * gx + Mx[1, 1] * iy
                bz = m0[2] + Mx[2, 0] * gx + Mx[2, 1] * iy
                for iz in range(nz):
                    Z = bz + Mx[2, 2] * iz
                    if not Z > 1e-6:
                        continue
                    u = fx * (bx + Mx[0, 2] * iz) / Z + cx
                    v = fy * (by + Mx[1, 2] * iz) / Z + cy
                    k = a + b * (1.0 / Z if inverse else Z)
                    if u < 0 or u > W - 1 or v < 0 or v > H - 1 or k < -1e-4 or k > K - 1 + 1e-4:
                        continue
                    kq = min(max(k, 0.0), K - 1.0)
                    k0 = min(int(kq), max(K - 2, 0))
                    v0 = min(int(v), max(H - 2, 0))
                    u0 = min(int(u), max(W - 2, 0))
                    k1, v1, u1 = min(k0 + 1, K - 1), min(v0 + 1, H - 1), min(u0 + 1, W - 1)
                    fk, fv, fu = kq - k0, v - v0, u - u0
                    c00 = F[k0, v0, u0] * (1 - fu) + F[k0, v0, u1] * fu
                    c01 = F[k0, v1, u0] * (1 - fu) + F[k0, v1, u1] * fu
                    c10 = F[k1, v0, u0] * (1 - fu) + F[k1, v0, u1] * fu
                    c11 = F[k1, v1, u0] * (1 - fu) + F[k1, v1, u1] * fu
                    c0 = c00 * (1 - fv) + c01 * fv
                    c1 = c10 * (1 - fv) + c11 * fv
                    acc[ix, iy, iz] += c0 * (1 - fk) + c1 * fk
                    cnt[ix, iy, iz] += 1

    @njit(parallel=True, cache=True)
    def _near_mask(idx, Mx, m0, cam, W, H, mask, out):  # pragma: no cover
        fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
        for i in prange(idx.shape[0]):
            p0, p1, p2 = idx[i, 0], idx[i, 1], idx[i, 2]
            Z = m0[2] + Mx[2, 0] * p0 + Mx[2, 1] * p1 + Mx[2, 2] * p2
            if not Z > 1e-6:
                continue
            u = fx * (m0[0] + Mx[0, 0] * p0 + Mx[0, 1] * p1 + Mx[0, 2] * p2) / Z + cx
            v = fy * (m0[1] + Mx[1, 0] * p0 + Mx[1, 1] * p1 + Mx[1, 2] * p2) / Z + cy
            ui = min(max(int(np.floor(u + 0.5)), 0), W - 1)
            vi = min(max(int(np.floor(v + 0.5)), 0), H - 1)
            if mask[vi, ui]:
                out[i] = True


def index_to_camera(T_world_grid: np.ndarray, voxel_size_m: float, T_world_cam: np.ndarray):
    """(3, 3) matrix and (3,) offset taking voxel indices to a camera's optical frame (float64)."""
    T_cw = np.linalg.inv(T_world_cam)
    M = T_cw[:3, :3] @ T_world_grid[:3, :3] * voxel_size_m
    m0 = T_cw[:3, :3] @ T_world_grid[:3, 3] + T_cw[:3, 3]
    return np.ascontiguousarray(M), np.ascontiguousarray(m0)


def fuse_view(
    F: np.ndarray,
    index_to_cam: tuple[np.ndarray, np.ndarray],
    x0: int,
    shape: tuple[int, int, int],
    camera: tuple[float, float, float, float],
    index_coefficients: tuple[float, float, bool],
    acc: np.ndarray,
    cnt: np.ndarray,
) -> None:
    """Add one viewpoint's trilinear samples of ``F`` to ``acc`` and its visibility to ``cnt`` (in place).

    Same rule as :func:`glassloc_ros.dlv.fusion.fuse` (frustum: in front, pixel centres within the image, depth
    index within [-1e-4, K - 1 + 1e-4]; trilinear with the index clamped to the volume), computed per voxel in
    float64 from the index-to-camera affine map instead of float32 world points.

    Parameters
    ----------
    F : (K, H, W) float32
        Along-ray likelihood of the viewpoint.
    index_to_cam : (M (3, 3), m0 (3,))
        :func:`index_to_camera` of the grid and viewpoint.
    x0 : int
        First x index of the slab that ``acc`` covers.
    shape : (nx, ny, nz)
        Grid shape (only ny, nz are used; the slab length is ``acc.shape[0]``).
    camera : (fx, fy, cx, cy)
    index_coefficients : (a, b, inverse)
        ``DepthHypotheses.index_coefficients()``.
    acc : (n, ny, nz) float32, cnt : (n, ny, nz) uint8
    """
    if numba is None:
        raise RuntimeError("numba is not installed")
    M, m0 = index_to_cam
    a, b, inverse = index_coefficients
    _fuse_view(
        np.ascontiguousarray(F, dtype=np.float32),
        M,
        m0,
        int(x0),
        int(shape[1]),
        int(shape[2]),
        np.asarray(camera, dtype=np.float64),
        np.array([a, b], dtype=np.float64),
        bool(inverse),
        acc,
        cnt,
    )


def near_mask(
    idx: np.ndarray, index_to_cam: tuple[np.ndarray, np.ndarray], camera, size: tuple[int, int], mask: np.ndarray
) -> np.ndarray:
    """(M,) bool: voxels ``idx`` (M, 3) whose nearest pixel (rounded projection, clamped) is True in ``mask``.

    Voxels behind the camera are False. Used as a conservative pre-filter with a dilated mask.
    """
    if numba is None:
        raise RuntimeError("numba is not installed")
    M, m0 = index_to_cam
    out = np.zeros(idx.shape[0], dtype=bool)
    W, H = size
    _near_mask(
        np.ascontiguousarray(idx, dtype=np.float64), M, m0, np.asarray(camera, dtype=np.float64), W, H, mask, out
    )
    return out
