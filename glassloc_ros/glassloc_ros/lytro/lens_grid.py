"""Lens-grid calibration from a Lytro white image (step 1 of :mod:`glassloc_ros.lytro.decoder`): lens-centre peaks,
sub-pixel refined, then a global least-squares fit of the hexagonal grid (origin, row and column vectors); and
every sensor pixel's nearest lens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from glassloc_ros.lytro.errors import DecodeError
from glassloc_ros.lytro.lenslet import SQRT3_2


@dataclass(frozen=True)
class LensGrid:
    """Calibrated lens grid: centre(i, j) = origin + (j + 0.5 (i mod 2)) col_vector + i row_vector (pixels)."""

    origin: tuple[float, float]
    col_vector: tuple[float, float]
    row_vector: tuple[float, float]
    lenses_used: int
    rms_residual_px: float

    def centres(self, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = j + 0.5 * (i & 1)
        return (
            self.origin[0] + a * self.col_vector[0] + i * self.row_vector[0],
            self.origin[1] + a * self.col_vector[1] + i * self.row_vector[1],
        )

    @property
    def rotation_rad(self) -> float:
        return math.atan2(self.col_vector[1], self.col_vector[0])

    def to_dict(self) -> dict:
        return {
            "origin": list(self.origin),
            "col_vector": list(self.col_vector),
            "row_vector": list(self.row_vector),
            "lenses_used": self.lenses_used,
            "rms_residual_px": self.rms_residual_px,
        }


def _peaks(white: np.ndarray, pitch: float) -> np.ndarray:
    """(N, 2) sub-pixel (x, y) lens-centre estimates: local maxima of the smoothed white image."""
    sm = ndimage.gaussian_filter(white, sigma=pitch / 5.0)
    size = max(3, int(pitch * 0.6) | 1)
    mx = ndimage.maximum_filter(sm, size=size)
    ys, xs = np.nonzero((sm == mx) & (sm > 0.3 * float(sm.max())))
    ok = (ys > 0) & (xs > 0) & (ys < sm.shape[0] - 1) & (xs < sm.shape[1] - 1)
    ys, xs = ys[ok], xs[ok]
    # Separable parabola through the 3x3 neighbourhood of each peak.
    c = sm[ys, xs]
    lft, r = sm[ys, xs - 1], sm[ys, xs + 1]
    u, d = sm[ys - 1, xs], sm[ys + 1, xs]
    with np.errstate(divide="ignore", invalid="ignore"):
        ox = np.clip(0.5 * (lft - r) / (lft - 2 * c + r), -0.5, 0.5)
        oy = np.clip(0.5 * (u - d) / (u - 2 * c + d), -0.5, 0.5)
    return np.stack([xs + np.nan_to_num(ox), ys + np.nan_to_num(oy)], axis=1)


def _fit(pts: np.ndarray, ij: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i = ij[:, 0].astype(np.float64)
    a = ij[:, 1] + 0.5 * (ij[:, 0] & 1)
    A = np.stack([np.ones_like(i), a, i], axis=1)
    coef, *_ = np.linalg.lstsq(A, pts, rcond=None)  # (3, 2): origin, col, row
    return coef, pts - A @ coef


def _assign(pts: np.ndarray, coef: np.ndarray) -> np.ndarray:
    M = np.stack([coef[1], coef[2]], axis=1)  # columns: col vector, row vector
    ab = np.linalg.solve(M, (pts - coef[0]).T).T
    i = np.rint(ab[:, 1]).astype(np.int64)
    j = np.rint(ab[:, 0] - 0.5 * (i & 1)).astype(np.int64)
    return np.stack([i, j], axis=1)


def calibrate_white(
    white: np.ndarray,
    *,
    pitch_px: float,
    rotation_rad: float = 0.0,
    origin_hint: tuple[float, float] | None = None,
) -> LensGrid:
    """Fit the hexagonal lens grid to a white image.

    Parameters
    ----------
    white : (H, W) array
        White image (any scale), e.g. the raw values of a capture of a uniform white scene.
    pitch_px, rotation_rad : float
        Nominal lens pitch and rotation (camera metadata); refined by the fit.
    origin_hint : (x, y), optional
        Nominal position of lens (0, 0) (camera metadata); the detected lens nearest to it becomes (0, 0).
        Default: the detected lens nearest to (pitch / 2, pitch / 2).

    Raises
    ------
    DecodeError
        Too few lenses found or the grid fit does not explain them.
    """
    white = np.asarray(white, dtype=np.float32)
    if white.ndim != 2 or min(white.shape) < 4 * pitch_px:
        raise DecodeError(f"white image must be 2-D and span several lenses, got shape {white.shape}")
    if not np.isfinite(white).all() or float(white.max()) <= float(white.min()):
        raise DecodeError("white image is constant or not finite")
    pts = _peaks(white, pitch_px)
    if len(pts) < 16:
        raise DecodeError(f"only {len(pts)} lens centres found in the white image")
    hint = np.asarray(origin_hint if origin_hint is not None else (pitch_px / 2, pitch_px / 2), np.float64)
    ref = pts[np.argmin(np.sum((pts - hint) ** 2, axis=1))]
    cr, sr = math.cos(rotation_rad), math.sin(rotation_rad)
    coef = np.array([ref, [pitch_px * cr, pitch_px * sr], [-pitch_px * SQRT3_2 * sr, pitch_px * SQRT3_2 * cr]])
    # Grow the fitted region so that a slightly wrong nominal pitch/rotation cannot mis-index far lenses.
    for radius in (8 * pitch_px, 32 * pitch_px, 128 * pitch_px, np.inf):
        near = np.sum((pts - ref) ** 2, axis=1) <= radius**2
        ij = _assign(pts[near], coef)
        coef, res = _fit(pts[near], ij)
    ij = _assign(pts, coef)
    coef, res = _fit(pts, ij)
    err = np.sqrt(np.sum(res**2, axis=1))
    keep = err < 0.5
    if keep.sum() < 0.9 * len(pts):
        raise DecodeError(f"hexagonal grid fit explains only {keep.sum()}/{len(pts)} lens centres")
    coef, res = _fit(pts[keep], ij[keep])
    rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    return LensGrid(tuple(coef[0]), tuple(coef[1]), tuple(coef[2]), int(keep.sum()), rms)


def lens_labels(grid: LensGrid, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest lens (i, j) of every pixel of an (H, W) sensor, and a combined int64 label."""
    H, W = shape
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    M = np.array([[grid.col_vector[0], grid.row_vector[0]], [grid.col_vector[1], grid.row_vector[1]]])
    Minv = np.linalg.inv(M)
    rx, ry = x - grid.origin[0], y - grid.origin[1]
    a = Minv[0, 0] * rx + Minv[0, 1] * ry
    b = Minv[1, 0] * rx + Minv[1, 1] * ry
    i0 = np.floor(b).astype(np.int64)
    best = None
    for di in (0, 1):
        i = i0 + di
        j = np.rint(a - 0.5 * (i & 1)).astype(np.int64)
        cx, cy = grid.centres(i, j)
        d = (x - cx) ** 2 + (y - cy) ** 2
        if best is None:
            best = [i, j, d]
        else:
            closer = d < best[2]
            best = [np.where(closer, i, best[0]), np.where(closer, j, best[1]), np.where(closer, d, best[2])]
    i, j = best[0], best[1]
    return i, j, (i + 8) * 65536 + (j + 8)
