"""Lenslet decoding, as in the paper's pipeline (LFToolbox-style): raw Bayer + white image -> sub-aperture views.

Steps: (1) lens-grid calibration from the white image: lens-centre peaks, sub-pixel refined, then a global
least-squares fit of the hexagonal grid (origin, row and column vectors); (2) devignetting: the Bayer raw
divided by the white image; (3) bilinear demosaicing as a normalised convolution that only uses pixels of the
same lens (no crosstalk) and skips the dark gaps between lenses; (4) slicing: every sub-aperture (s, t)
sampled under every lens (bilinear, again only from pixels of that lens); (5) hexagonal-to-rectangular
resampling (odd rows shifted half a pixel, rows resampled from 0.866 to 1 pixel spacing; bicubic); (6) keep
the inner views and crop the margins. Everything that depends only on the white image is planned once
(:class:`LensletDecoder`), so a capture costs a few array passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from glassloc_ros.lytro.errors import DecodeError
from glassloc_ros.lytro.lenslet import BAYER_PATTERN, SQRT3_2, LensletGeometry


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


_K_RB = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float32) / 4
_K_G = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], np.float32) / 4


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


class _DemosaicPlan:
    """Precomputed lens-aware bilinear demosaicing of a devignetted Bayer raw.

    Devignetting before demosaicing keeps the interpolation weights of neighbouring pixels (which are
    neighbouring sub-apertures) symmetric; dividing afterwards would bias every view toward the brighter lens
    centre, i.e. shift it by a fraction of its disparity. The bilinear kernel is applied as a normalised
    convolution that only takes pixels under the same lens whose white response is above ``floor`` of the
    maximum: a neighbouring lens's pixel sees another scene point (crosstalk), the gaps hold no signal.
    Everything but the raw values is fixed by the white image and lens grid, so it is computed once.
    """

    _OFFSETS = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))

    def __init__(self, white: np.ndarray, labels: np.ndarray, *, black_level: int, floor: float = 0.02) -> None:
        w = white.astype(np.float32) - black_level
        valid = w > floor * float(w.max())
        self.black_level = black_level
        self.inv_white = np.divide(1.0, w, out=np.zeros_like(w), where=valid)
        H, W = w.shape
        self.shape = (H, W)
        lab = np.pad(labels, 1, mode="edge")
        vpad = np.pad(valid, 1)
        # usable[o]: the neighbour at offset o is a valid pixel of the same lens.
        self.usable = []
        for dy, dx in self._OFFSETS:
            sl = (slice(1 + dy, H + 1 + dy), slice(1 + dx, W + 1 + dx))
            self.usable.append(vpad[sl] & (lab[sl] == labels))
        # Taps per output parity class (py, px) and channel: (offset index, kernel weight).
        tile = [[BAYER_PATTERN[0], BAYER_PATTERN[1]], [BAYER_PATTERN[2], BAYER_PATTERN[3]]]
        self.taps: dict[tuple[int, int, int], list[tuple[int, float]]] = {}
        self.inv_den = np.zeros((H, W, 3), np.float32)
        for py in (0, 1):
            for px in (0, 1):
                for c, name in enumerate("rgb"):
                    k = _K_G if name == "g" else _K_RB
                    taps = [
                        (o, float(k[dy + 1, dx + 1]))
                        for o, (dy, dx) in enumerate(self._OFFSETS)
                        if k[dy + 1, dx + 1] and tile[(py + dy) % 2][(px + dx) % 2] == name
                    ]
                    self.taps[(py, px, c)] = taps
                    den = sum(wk * self.usable[o][py::2, px::2] for o, wk in taps)
                    den = np.asarray(den, np.float32)
                    self.inv_den[py::2, px::2, c] = np.divide(1.0, den, out=np.zeros_like(den), where=den > 1e-3)

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        """(H, W) uint16 raw -> (H, W, 3) float32 devignetted RGB (0 where no valid pixel is near)."""
        H, W = self.shape
        ratio = (raw.astype(np.float32) - self.black_level) * self.inv_white
        rpad = np.pad(ratio, 1)
        terms = [
            rpad[1 + dy : H + 1 + dy, 1 + dx : W + 1 + dx] * self.usable[o] for o, (dy, dx) in enumerate(self._OFFSETS)
        ]
        out = np.empty((H, W, 3), np.float32)
        for (py, px, c), taps in self.taps.items():
            acc = np.zeros(((H - py + 1) // 2, (W - px + 1) // 2), np.float32)
            for o, wk in taps:
                acc += wk * terms[o][py::2, px::2]
            out[py::2, px::2, c] = acc
        out *= self.inv_den
        return out


def _remap_rows(img: np.ndarray, xpos: np.ndarray) -> np.ndarray:
    """Resample every row of (N, W, 3) at columns ``xpos`` (bicubic, edge replicate), in chunks OpenCV accepts."""
    out = np.empty((img.shape[0], len(xpos), img.shape[2]), np.float32)
    step = 30000
    for k in range(0, img.shape[0], step):
        part = np.ascontiguousarray(img[k : k + step])
        mx = np.broadcast_to(xpos.astype(np.float32), (part.shape[0], len(xpos))).copy()
        my = np.broadcast_to(np.arange(part.shape[0], dtype=np.float32)[:, None], mx.shape).copy()
        out[k : k + step] = cv2.remap(part, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    return out


class LensletDecoder:
    """Decoder for one calibrated camera: everything that depends only on the lens grid is computed once.

    Parameters
    ----------
    white : (sensor_height, sensor_width) uint16
        12-bit white image (black level included).
    geom : LensletGeometry
        Sensor layout and decoded sizes (the lens positions come from ``grid``).
    grid : LensGrid
        From :func:`calibrate_white`.
    views : "kept" or "all"
        Decode only the inner ``keep`` x ``keep`` sub-apertures (the outer ring is discarded anyway) or all.
    keep : int
        Views kept per axis.
    """

    def __init__(
        self, white: np.ndarray, geom: LensletGeometry, grid: LensGrid, *, views: str = "kept", keep: int = 7
    ) -> None:
        white = np.asarray(white)
        shape = (geom.sensor_height, geom.sensor_width)
        if white.shape != shape:
            raise DecodeError(f"white image {white.shape} does not match the sensor {shape}")
        if views not in ("kept", "all"):
            raise ValueError(f"views must be 'kept' or 'all', got {views!r}")
        if keep > geom.views or (geom.views - keep) % 2:
            raise DecodeError(f"cannot keep {keep} of {geom.views} views")
        self.geom, self.grid, self.white = geom, grid, white
        n = geom.views
        e = (n - keep) // 2 if views == "kept" else 0
        self.view_index = np.arange(e, n - e)  # decoded view indices along each axis
        self.extra = e
        _, _, self.labels = lens_labels(grid, shape)
        self._demosaic = _DemosaicPlan(white, self.labels, black_level=geom.black_level)
        # Slice plan: sub-aperture (s, t) of lens (i, j) lies at centre - R(th) ((t - a), (s - a)) * step.
        rows = np.arange(geom.lens_rows)
        cols = np.arange(-1, geom.decoded_width + 1)  # odd rows need the lens left of u = 0
        ii, jj = np.meshgrid(rows, cols, indexing="ij")
        cx, cy = grid.centres(ii, jj)
        k = (self.view_index - (n - 1) / 2) * geom.angular_step_px
        th = grid.rotation_rad
        cr, sr = math.cos(th), math.sin(th)
        kt, ks = k[None, None, None, :], k[None, :, None, None]
        mx = cx[:, None, :, None] - (cr * kt - sr * ks)  # (R, s, C, t)
        my = cy[:, None, :, None] - (sr * kt + cr * ks)
        self.hex_shape = (len(rows), len(self.view_index), len(cols), len(self.view_index))
        lens_label = ((ii + 8) * 65536 + (jj + 8))[:, None, :, None]
        H, W = shape
        x0 = np.floor(mx).astype(np.int64)
        y0 = np.floor(my).astype(np.int64)
        fx = (mx - x0).astype(np.float32)
        fy = (my - y0).astype(np.float32)
        flab = self.labels.reshape(-1)
        idx, wts = [], []
        for ox, oy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            xx, yy = x0 + ox, y0 + oy
            inside = (xx >= 0) & (xx < W) & (yy >= 0) & (yy < H)
            ind = np.where(inside, yy * W + xx, 0)
            idx.append(ind.astype(np.int32).reshape(-1))
            wts.append((wgt * (inside & (flab[ind] == lens_label))).reshape(-1).astype(np.float32))
        wsum = np.sum(wts, axis=0)
        norm = np.divide(1.0, wsum, out=np.zeros_like(wsum), where=wsum > 1e-3)
        self._idx = idx
        self._wts = [w * norm for w in wts]

    def decode(self, raw: np.ndarray, *, progress=None) -> np.ndarray:
        """Decode a raw capture.

        Parameters
        ----------
        raw : (sensor_height, sensor_width) uint16
            12-bit Bayer raw (black level included).
        progress : callable(str), optional
            Called with the name of each stage.

        Returns
        -------
        (v, v, decoded_height, decoded_width, 3) float32
            Devignetted linear RGB (1 = white-image level) of the decoded views (v = keep or all), before the
            margin crop.
        """
        geom = self.geom
        raw = np.asarray(raw)
        if raw.shape != self.white.shape:
            raise DecodeError(f"raw image {raw.shape} does not match the sensor {self.white.shape}")
        say = progress or (lambda _msg: None)
        say("devignetting and demosaicing")
        ratio = self._demosaic(raw).reshape(-1, 3)
        say("slicing sub-apertures")
        acc = self._wts[0][:, None] * ratio[self._idx[0]]
        for ind, w in zip(self._idx[1:], self._wts[1:], strict=True):
            acc += w[:, None] * ratio[ind]
        R, n, C, _ = self.hex_shape
        hexs = acc.reshape(R, n, C, n, 3).transpose(1, 3, 0, 2, 4)  # (s, t, i, j, 3)
        say("hexagonal to rectangular resampling")
        # Horizontal: even rows sit on integer u (column j + 1 of the lens columns), odd rows at u + 0.5.
        W9, H9 = geom.decoded_width, geom.decoded_height
        u = np.arange(W9, dtype=np.float64)
        horiz = np.empty((n, n, R, W9, 3), np.float32)
        horiz[:, :, 0::2] = hexs[:, :, 0::2, 1 : W9 + 1]
        odd = np.ascontiguousarray(hexs[:, :, 1::2]).reshape(-1, C, 3)
        horiz[:, :, 1::2] = _remap_rows(odd, u + 0.5).reshape(n, n, -1, W9, 3)
        # Vertical: output row v reads hexagonal row v / (sqrt(3) / 2).
        vt = np.ascontiguousarray(horiz.transpose(0, 1, 3, 2, 4)).reshape(-1, R, 3)
        vert = _remap_rows(vt, np.arange(H9) / SQRT3_2).reshape(n, n, W9, H9, 3)
        return np.ascontiguousarray(vert.transpose(0, 1, 3, 2, 4))


def keep_and_crop(views: np.ndarray, *, keep: int, margin: int) -> np.ndarray:
    """Keep the centre ``keep`` x ``keep`` views and crop ``margin`` px on every side."""
    n = views.shape[0]
    e = (n - keep) // 2
    if keep > n or (n - keep) % 2 or 2 * margin >= min(views.shape[2:4]):
        raise DecodeError(f"cannot keep {keep} of {n} views with a {margin} px margin")
    m = margin
    return views[e : e + keep, e : e + keep, m : views.shape[2] - m, m : views.shape[3] - m]
