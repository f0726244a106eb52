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

import itertools
import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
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


class _ReferenceDemosaic:
    """Lens-aware bilinear demosaicing of a devignetted Bayer raw: the straightforward (slow) formulation.

    Devignetting before demosaicing keeps the interpolation weights of neighbouring pixels (which are
    neighbouring sub-apertures) symmetric; dividing afterwards would bias every view toward the brighter lens
    centre, i.e. shift it by a fraction of its disparity. The bilinear kernel is applied as a normalised
    convolution that only takes pixels under the same lens whose white response is above ``floor`` of the
    maximum: a neighbouring lens's pixel sees another scene point (crosstalk), the gaps hold no signal.
    :class:`_FastDemosaic` computes the same values from precomputed per-pixel weights; this one is kept as
    the readable definition it is tested against.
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


class _FastDemosaic:
    """The same lens-aware demosaicing as :class:`_ReferenceDemosaic`, planned for speed (profiled).

    The raw is split once into its four Bayer parity planes (contiguous, zero-padded by one pixel). Each
    output parity plane and channel is a sum of at most four shifted planes times a precomputed per-pixel
    weight ``kernel weight x same-lens-and-valid x 1 / normaliser``, so a capture costs about 30 multiply-adds
    over quarter-size planes and no full-size masks or temporaries. The result is stored parity-major,
    ``(4, H/2, W/2, 3)`` (plane ``2 py + px`` holds pixels ``[py::2, px::2]``), which the slicing plan indexes
    directly; a sensor of odd size is padded with an invalid row/column.
    """

    def __init__(self, ref: _ReferenceDemosaic) -> None:
        H, W = ref.shape
        self.shape = (H, W)
        self.black_level = ref.black_level
        He, We = H + H % 2, W + W % 2
        self.Hq, self.Wq = Hq, Wq = He // 2, We // 2
        inv_white = np.zeros((He, We), np.float32)
        inv_white[:H, :W] = ref.inv_white
        self.inv_white = [np.ascontiguousarray(inv_white[py::2, px::2]) for py in (0, 1) for px in (0, 1)]

        def plane(a: np.ndarray, py: int, px: int) -> np.ndarray:
            full = np.zeros((He, We), np.float32)
            full[:H, :W] = a
            return np.ascontiguousarray(full[py::2, px::2])

        # taps[q][c]: list of (source plane, row start, col start, weight plane or None for a plain copy).
        self.taps: list[list[list[tuple[int, int, int, np.ndarray | None]]]] = []
        for py in (0, 1):
            for px in (0, 1):
                per_c = []
                for c in range(3):
                    inv_den = plane(ref.inv_den[:, :, c], py, px)
                    taps = []
                    for o, wk in ref.taps[(py, px, c)]:
                        dy, dx = ref._OFFSETS[o]
                        src = ((py + dy) % 2) * 2 + (px + dx) % 2
                        wgt = wk * plane(ref.usable[o].astype(np.float32), py, px) * inv_den
                        # The own-colour centre tap is 1 at valid pixels and 0 elsewhere, where the ratio is
                        # 0 anyway: a copy.
                        centre = (dy, dx) == (0, 0) and np.array_equal(wgt, (self.inv_white[src] > 0).astype(wgt.dtype))
                        taps.append((src, 1 + (py + dy) // 2, 1 + (px + dx) // 2, None if centre else wgt))
                    per_c.append(taps)
                self.taps.append(per_c)
        self._planes = np.zeros((4, Hq + 2, Wq + 2), np.float32)
        self._scratch = [(np.empty((Hq, Wq), np.float32), np.empty((Hq, Wq), np.float32)) for _ in range(4)]

    def __call__(self, raw: np.ndarray, *, pool: ThreadPoolExecutor | None = None) -> np.ndarray:
        """(H, W) uint16 raw -> (4, H/2, W/2, 3) float32 devignetted RGB, parity-major.

        ``pool``: threads to run the four parity planes on (numpy releases the GIL in these loops).
        """
        out = np.empty((4, self.Hq, self.Wq, 3), np.float32)
        _run(pool, [lambda q=q: self._fill_plane(raw, q) for q in range(4)])
        _run(pool, [lambda q=q: self._demosaic_plane(out, q) for q in range(4)])
        return out

    def _fill_plane(self, raw: np.ndarray, q: int) -> None:
        py, px = divmod(q, 2)
        sub = raw[py::2, px::2]
        dst = self._planes[q, 1 : 1 + sub.shape[0], 1 : 1 + sub.shape[1]]
        np.subtract(sub, np.float32(self.black_level), out=dst, dtype=np.float32)
        np.multiply(dst, self.inv_white[q][: sub.shape[0], : sub.shape[1]], out=dst)

    def _demosaic_plane(self, out: np.ndarray, q: int) -> None:
        Hq, Wq = self.Hq, self.Wq
        planes = self._planes
        tmp, acc = self._scratch[q]
        for c in range(3):
            first = True
            for src, r0, c0, wgt in self.taps[q][c]:
                view = planes[src, r0 : r0 + Hq, c0 : c0 + Wq]
                if wgt is None:
                    if first:
                        acc[...] = view
                    else:
                        np.add(acc, view, out=acc)
                elif first:
                    np.multiply(view, wgt, out=acc)
                else:
                    np.multiply(view, wgt, out=tmp)
                    np.add(acc, tmp, out=acc)
                first = False
            out[q, :, :, c] = acc


def _run(pool: ThreadPoolExecutor | None, tasks: list[Callable[[], None]]) -> None:
    """Run ``tasks`` on ``pool`` (or here, in order) and re-raise the first error."""
    if pool is None:
        for task in tasks:
            task()
        return
    for fut in [pool.submit(task) for task in tasks]:
        fut.result()


def _split(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous (start, stop) ranges covering range(n)."""
    edges = np.linspace(0, n, max(1, min(parts, n)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]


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


_BLOCK = 8  # hexagonal rows per gather block (even: row parity = parity within the block)


def _cubic_weights(frac: np.ndarray) -> np.ndarray:
    """(N,) fractions -> (N, 4) OpenCV bicubic weights (A = -0.75) of taps floor - 1 .. floor + 2.

    The fraction is first rounded to 1/32 px as ``cv2.remap`` does (INTER_TAB_SIZE), so the separable 4-tap
    passes reproduce the 2-D remap of the reference path (which spends 16 taps on a 1-D interpolation).
    """
    x = np.rint(np.asarray(frac, np.float64) * 32) / 32
    A = -0.75
    c0 = ((A * (x + 1) - 5 * A) * (x + 1) + 8 * A) * (x + 1) - 4 * A
    c1 = ((A + 2) * x - (A + 3)) * x * x + 1
    c2 = ((A + 2) * (1 - x) - (A + 3)) * (1 - x) * (1 - x) + 1
    return np.stack([c0, c1, c2, 1 - c0 - c1 - c2], axis=-1)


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
    workers : int, optional
        Threads for the array passes (numpy releases the GIL in them); default: the CPU count, at most 4.

    Notes
    -----
    :meth:`decode` runs the planned fast path (parity-plane demosaicing, one blocked row gather per bilinear
    tap, separable 4-tap bicubic passes); :meth:`decode_reference` runs the straightforward formulation of the
    same steps (full-size masks, 2-D ``cv2.remap``), against which the fast path is tested (equal to float
    rounding).
    """

    def __init__(
        self,
        white: np.ndarray,
        geom: LensletGeometry,
        grid: LensGrid,
        *,
        views: str = "kept",
        keep: int = 7,
        workers: int | None = None,
    ) -> None:
        white = np.asarray(white)
        self.workers = max(1, int(workers if workers is not None else min(4, os.cpu_count() or 1)))
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self._g: np.ndarray | None = None
        self._gtmp: np.ndarray | None = None
        self._h: np.ndarray | None = None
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
        # The reference plan's full-size masks (about 0.25 GB at full size) are only kept by decode_reference.
        self._demosaic = _FastDemosaic(_ReferenceDemosaic(white, self.labels, black_level=geom.black_level))
        self._reference: _ReferenceDemosaic | None = None
        # Slice plan: sub-aperture (s, t) of lens (i, j) lies at centre - R(th) ((t - a), (s - a)) * step.
        # Hexagonal rows are processed in blocks of _BLOCK rows: the samples are gathered block by block
        # (B, s, t, rows, C), so each pass over the 49 views reads only a few MB of the demosaiced image
        # (an (s, t)-major order re-reads the whole image per view and was 4x slower, measured); the
        # horizontal pass writes them out view-major.
        R = geom.lens_rows
        Rp = -(-R // _BLOCK) * _BLOCK
        rows = np.arange(Rp)  # rows beyond R: padding, never read by the vertical pass
        cols = np.arange(-1, geom.decoded_width + 1)  # odd rows need the lens left of u = 0
        ii, jj = np.meshgrid(rows, cols, indexing="ij")
        cx, cy = grid.centres(ii, jj)
        k = (self.view_index - (n - 1) / 2) * geom.angular_step_px
        th = grid.rotation_rad
        cr, sr = math.cos(th), math.sin(th)
        ks, kt = k[:, None, None, None], k[None, :, None, None]
        v = len(self.view_index)

        def block_order(a: np.ndarray) -> np.ndarray:  # (s, t, Rp, C) -> flat (B, s, t, _BLOCK, C)
            return a.reshape(v, v, Rp // _BLOCK, _BLOCK, len(cols)).transpose(2, 0, 1, 3, 4).reshape(-1)

        mx = block_order(np.broadcast_to(cx[None, None] - (cr * kt - sr * ks), (v, v, Rp, len(cols))))
        my = block_order(np.broadcast_to(cy[None, None] - (sr * kt + cr * ks), (v, v, Rp, len(cols))))
        lens_label = block_order(np.broadcast_to((ii + 8) * 65536 + (jj + 8), (v, v, Rp, len(cols))))
        self.hex_shape = (v, v, R, len(cols))
        self.hex_rows_padded = Rp
        H, W = shape
        x0 = np.floor(mx).astype(np.int64)
        y0 = np.floor(my).astype(np.int64)
        fx = (mx - x0).astype(np.float32)
        fy = (my - y0).astype(np.float32)
        flab = self.labels.reshape(-1)
        Hq, Wq = self._demosaic.Hq, self._demosaic.Wq
        idx, wts = [], []
        for ox, oy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            xx, yy = x0 + ox, y0 + oy
            inside = (xx >= 0) & (xx < W) & (yy >= 0) & (yy < H)
            xx, yy = np.where(inside, xx, 0), np.where(inside, yy, 0)
            # Parity-major flat index into the demosaiced (4, Hq, Wq, 3) planes.
            idx.append((((yy % 2) * 2 + xx % 2) * (Hq * Wq) + (yy // 2) * Wq + xx // 2).astype(np.int32))
            wts.append((wgt * (inside & (flab[yy * W + xx] == lens_label))).astype(np.float32))
        wsum = np.sum(wts, axis=0)
        norm = np.divide(1.0, wsum, out=np.zeros_like(wsum), where=wsum > 1e-3)
        self._idx = idx
        self._wts = [w * norm for w in wts]
        # Vertical pass: output row v reads hexagonal row y = v / (sqrt(3) / 2) (4 taps, OpenCV's bicubic).
        H9 = geom.decoded_height
        y = (np.arange(H9) / SQRT3_2).astype(np.float32).astype(np.float64)
        y0v = np.floor(y).astype(np.int64)
        if y0v.max() + 2 > R - 1:
            raise DecodeError("hexagonal rows do not cover the decoded height")  # cannot happen with lens_rows
        wy = _cubic_weights(y - y0v)  # (H9, 4)
        self._vert = [(np.clip(y0v + k - 1, 0, R - 1), wy[:, k].astype(np.float32)) for k in range(4)]
        self._half = _cubic_weights(np.array([0.5]))[0].astype(np.float32)  # odd rows: u + 0.5

    def _pool(self) -> ThreadPoolExecutor | None:
        if self.workers <= 1:
            return None
        if self._executor is None:
            self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="lenslet-decode")
        return self._executor

    def _gather(self, ratio: np.ndarray, pool: ThreadPoolExecutor | None = None) -> np.ndarray:
        """Bilinear same-lens slicing: (M, 3) demosaiced rows -> (samples, 3) in (B, s, t, rows, C) order."""
        n = len(self._idx[0])
        if self._g is None:
            self._g = np.empty((n, 3), np.float32)
            self._gtmp = np.empty((n, 3), np.float32)
        acc, tmp = self._g, self._gtmp

        def part(a: int, b: int) -> None:
            np.take(ratio, self._idx[0][a:b], axis=0, out=acc[a:b])
            acc[a:b] *= self._wts[0][a:b, None]
            for ind, w in zip(self._idx[1:], self._wts[1:], strict=True):
                np.take(ratio, ind[a:b], axis=0, out=tmp[a:b])
                tmp[a:b] *= w[a:b, None]
                acc[a:b] += tmp[a:b]

        _run(pool, [lambda a=a, b=b: part(a, b) for a, b in _split(n, 4 * self.workers)])
        return acc

    def _horizontal(self, g: np.ndarray, pool: ThreadPoolExecutor | None = None) -> np.ndarray:
        """(B, v, v, rows, C, 3) hexagonal samples -> (v, v, Rp, W9, 3): even rows as they are (lens column
        j + 1 sits on u = j), odd rows resampled at u + 0.5 (bicubic, edge replicate), written view-major."""
        v = self.hex_shape[0]
        W9 = self.geom.decoded_width
        B = g.shape[0]
        if self._h is None:
            self._h = np.empty((v, v, B, _BLOCK, W9, 3), np.float32)
        out = self._h
        w = self._half

        def part(b0: int, b1: int) -> None:
            o = out[:, :, b0:b1].transpose(2, 0, 1, 3, 4, 5)
            gb = g[b0:b1]
            o[:, :, :, 0::2] = gb[:, :, :, 0::2, 1 : W9 + 1]
            odd = gb[:, :, :, 1::2]
            dst = o[:, :, :, 1::2]
            # Taps u - 1, u, u + 1, u + 2 of the sample at u + 0.5; u - 1 = -1 replicates column 0.
            np.multiply(odd[..., 0:W9, :], w[1], out=dst)
            dst[..., 1:, :] += w[0] * odd[..., 0 : W9 - 1, :]
            dst[..., 0:1, :] += w[0] * odd[..., 0:1, :]
            dst += w[2] * odd[..., 1 : W9 + 1, :]
            dst += w[3] * odd[..., 2 : W9 + 2, :]

        _run(pool, [lambda a=a, b=b: part(a, b) for a, b in _split(B, 2 * self.workers)])
        return out.reshape(v, v, B * _BLOCK, W9, 3)

    def _vertical(self, horiz: np.ndarray, pool: ThreadPoolExecutor | None = None) -> np.ndarray:
        """(v, v, Rp, W9, 3) -> (v, v, H9, W9, 3): 4-tap bicubic along the rows, per view."""
        v = self.hex_shape[0]
        W9, H9 = self.geom.decoded_width, self.geom.decoded_height
        out = np.empty((v * v, H9, W9, 3), np.float32)
        src = horiz.reshape(v * v, -1, W9, 3)

        def part(a: int, b: int) -> None:
            tmp = np.empty((b - a, H9, W9, 3), np.float32)
            for k, (rows, w) in enumerate(self._vert):
                dst = out[a:b] if k == 0 else tmp
                np.take(src[a:b], rows, axis=1, out=dst)
                dst *= w[:, None, None]
                if k:
                    out[a:b] += tmp

        _run(pool, [lambda a=a, b=b: part(a, b) for a, b in _split(v * v, 2 * self.workers)])
        return out.reshape(v, v, H9, W9, 3)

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
        raw = self._check_raw(raw)
        say = progress or (lambda _msg: None)
        with self._lock:  # the intermediate buffers are reused between captures
            pool = self._pool()
            say("devignetting and demosaicing")
            ratio = self._demosaic(raw, pool=pool).reshape(-1, 3)
            say("slicing sub-apertures")
            v, _, _, C = self.hex_shape
            g = self._gather(ratio, pool).reshape(-1, v, v, _BLOCK, C, 3)
            say("hexagonal to rectangular resampling")
            return self._vertical(self._horizontal(g, pool), pool)

    def _check_raw(self, raw: np.ndarray) -> np.ndarray:
        raw = np.asarray(raw)
        if raw.shape != self.white.shape:
            raise DecodeError(f"raw image {raw.shape} does not match the sensor {self.white.shape}")
        return raw

    def decode_reference(self, raw: np.ndarray) -> np.ndarray:
        """:meth:`decode` in its straightforward, slow formulation (full-size masks, per-column remaps); for tests."""
        raw = self._check_raw(raw)
        if self._reference is None:
            self._reference = _ReferenceDemosaic(self.white, self.labels, black_level=self.geom.black_level)
        W = self.white.shape[1]
        Hq, Wq = self._demosaic.Hq, self._demosaic.Wq
        ratio = self._reference(raw).reshape(-1, 3)
        acc = np.zeros((len(self._idx[0]), 3), np.float32)
        for ind, w in zip(self._idx, self._wts, strict=True):
            q, rem = np.divmod(ind.astype(np.int64), Hq * Wq)
            y, x = 2 * (rem // Wq) + q // 2, 2 * (rem % Wq) + q % 2
            acc += w[:, None] * ratio[y * W + x]
        n, _, R, C = self.hex_shape
        hexs = acc.reshape(-1, n, n, _BLOCK, C, 3).transpose(1, 2, 0, 3, 4, 5).reshape(n, n, -1, C, 3)[:, :, :R]
        W9, H9 = self.geom.decoded_width, self.geom.decoded_height
        u = np.arange(W9, dtype=np.float64)
        horiz = np.empty((n, n, R, W9, 3), np.float32)
        horiz[:, :, 0::2] = hexs[:, :, 0::2, 1 : W9 + 1]
        odd = np.ascontiguousarray(hexs[:, :, 1::2]).reshape(-1, C, 3)
        horiz[:, :, 1::2] = _remap_rows(odd, u + 0.5).reshape(n, n, -1, W9, 3)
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
