"""Measurements on rendered views: global sub-pixel shift (Lucas-Kanade) used to check disparities."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def estimate_shift(ref: np.ndarray, img: np.ndarray, *, border: int = 10, sigma: float = 1.0) -> np.ndarray:
    """Global sub-pixel shift d = (dx, dy) pixels with ``img(x + d) ~ ref(x)``, by Gauss-Newton on (H, W) images.

    Both images are smoothed by the same Gaussian (which does not bias a pure shift) to suppress render noise.
    """
    if ref.shape != img.shape or ref.ndim != 2 or min(ref.shape) <= 2 * border + 4:
        raise ValueError(f"need two equal (H, W) images larger than the border, got {ref.shape} {img.shape}")
    ref = ndimage.gaussian_filter(np.asarray(ref, np.float64), sigma)
    img = ndimage.gaussian_filter(np.asarray(img, np.float64), sigma)
    d = np.zeros(2)
    sl = (slice(border, -border), slice(border, -border))
    for _ in range(30):
        warped = ndimage.shift(img, (-d[1], -d[0]), order=3, mode="nearest")
        gy, gx = np.gradient(warped)
        J = np.stack([gx[sl].ravel(), gy[sl].ravel()], 1)
        step = np.linalg.lstsq(J, (ref - warped)[sl].ravel(), rcond=None)[0]
        d += step
        if np.abs(step).max() < 1e-6:
            break
    return d
