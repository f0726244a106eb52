"""Lenslet decoding, as in the paper's pipeline (LFToolbox-style): raw Bayer + white image -> sub-aperture views.

Steps: (1) lens-grid calibration from the white image: lens-centre peaks, sub-pixel refined, then a global
least-squares fit of the hexagonal grid (origin, row and column vectors); (2) devignetting: the Bayer raw
divided by the white image; (3) bilinear demosaicing as a normalised convolution that only uses pixels of the
same lens (no crosstalk) and skips the dark gaps between lenses; (4) slicing: every sub-aperture (s, t)
sampled under every lens (bilinear, again only from pixels of that lens); (5) hexagonal-to-rectangular
resampling (odd rows shifted half a pixel, rows resampled from 0.866 to 1 pixel spacing; bicubic); (6) keep
the inner views and crop the margins. Everything that depends only on the white image is planned once
(:class:`LensletDecoder`), so a capture costs a few array passes. Step 1 is :mod:`glassloc_ros.lytro.lens_grid`,
steps 2 and 3 :mod:`glassloc_ros.lytro.demosaic`; ``LensGrid``, ``calibrate_white`` and ``lens_labels`` are
importable from here too.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from glassloc_ros.lytro.demosaic import FastDemosaic, ReferenceDemosaic, run_tasks, split_ranges
from glassloc_ros.lytro.errors import DecodeError
from glassloc_ros.lytro.lens_grid import LensGrid as LensGrid
from glassloc_ros.lytro.lens_grid import calibrate_white as calibrate_white
from glassloc_ros.lytro.lens_grid import lens_labels as lens_labels
from glassloc_ros.lytro.lenslet import SQRT3_2, LensletGeometry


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
        self._demosaic = FastDemosaic(ReferenceDemosaic(white, self.labels, black_level=geom.black_level))
        self._reference: ReferenceDemosaic | None = None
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

        run_tasks(pool, [lambda a=a, b=b: part(a, b) for a, b in split_ranges(n, 4 * self.workers)])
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

        run_tasks(pool, [lambda a=a, b=b: part(a, b) for a, b in split_ranges(B, 2 * self.workers)])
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

        run_tasks(pool, [lambda a=a, b=b: part(a, b) for a, b in split_ranges(v * v, 2 * self.workers)])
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
            self._reference = ReferenceDemosaic(self.white, self.labels, black_level=self.geom.black_level)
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
