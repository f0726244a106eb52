"""Image-quality measures for the decoder: PSNR and sub-pixel translation between two views."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def psnr_db(a: np.ndarray, b: np.ndarray, *, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio (dB) of ``a`` against reference ``b`` (same shape)."""
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(peak**2 / mse)


def estimate_shift(moving: np.ndarray, reference: np.ndarray, *, border: int = 6, iterations: int = 10) -> np.ndarray:
    """Sub-pixel translation (dx, dy) with ``moving(x) ~= reference(x - d)`` (global Lucas-Kanade).

    Parameters
    ----------
    moving, reference : (H, W) or (H, W, 3)
        Images of the same scene; colour channels are averaged.
    border : int
        Pixels ignored at every edge (interpolation borders).

    Returns
    -------
    (2,) float64
        (dx, dy) in pixels: positive dx means the content moved right.
    """
    m = np.asarray(moving, np.float64)
    r = np.asarray(reference, np.float64)
    if m.ndim == 3:
        m, r = m.mean(axis=2), r.mean(axis=2)
    if m.shape != r.shape or min(m.shape) <= 2 * border + 4:
        raise ValueError(f"images must have the same shape larger than the border, got {m.shape}, {r.shape}")
    sl = (slice(border, -border), slice(border, -border))
    d = np.zeros(2)
    for _ in range(iterations):
        # Warp the moving image back by d and linearise around it.
        w = ndimage.shift(m, (-d[1], -d[0]), order=3, mode="nearest")
        gy, gx = np.gradient(w)
        e = (w - r)[sl]
        gx, gy = gx[sl], gy[sl]
        A = np.array([[np.sum(gx * gx), np.sum(gx * gy)], [np.sum(gx * gy), np.sum(gy * gy)]])
        step = np.linalg.solve(A, -np.array([np.sum(gx * e), np.sum(gy * e)]))
        d += step
        if np.max(np.abs(step)) < 1e-5:
            break
    return d
