"""Fused CPU kernels (numba) of the fusion stage: back-projection of one viewpoint's along-ray likelihood into
the workspace grid (:func:`fuse_view`) and the voxel pre-filter against a pixel mask (:func:`near_mask`).

Numba is optional (:func:`glassloc_ros.dlv.kernels.available`); each function raises RuntimeError without it,
and :mod:`glassloc_ros.dlv.fusion` then uses its torch path.
"""

from __future__ import annotations

import numpy as np

try:  # numba is a pinned dependency, but the torch paths must keep working without it
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None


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
