"""Lens-aware demosaicing of a devignetted Bayer raw (steps 2 and 3 of :mod:`glassloc_ros.lytro.decoder`): a
bilinear normalised convolution that only uses pixels of the same lens and skips the dark gaps between lenses;
and the small thread-pool helpers the decoder's passes share.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from glassloc_ros.lytro.lenslet import BAYER_PATTERN

_K_RB = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float32) / 4
_K_G = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], np.float32) / 4


class ReferenceDemosaic:
    """Lens-aware bilinear demosaicing of a devignetted Bayer raw: the straightforward (slow) formulation.

    Devignetting before demosaicing keeps the interpolation weights of neighbouring pixels (which are
    neighbouring sub-apertures) symmetric; dividing afterwards would bias every view toward the brighter lens
    centre, i.e. shift it by a fraction of its disparity. The bilinear kernel is applied as a normalised
    convolution that only takes pixels under the same lens whose white response is above ``floor`` of the
    maximum: a neighbouring lens's pixel sees another scene point (crosstalk), the gaps hold no signal.
    :class:`FastDemosaic` computes the same values from precomputed per-pixel weights; this one is kept as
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


class FastDemosaic:
    """The same lens-aware demosaicing as :class:`ReferenceDemosaic`, planned for speed (profiled).

    The raw is split once into its four Bayer parity planes (contiguous, zero-padded by one pixel). Each
    output parity plane and channel is a sum of at most four shifted planes times a precomputed per-pixel
    weight ``kernel weight x same-lens-and-valid x 1 / normaliser``, so a capture costs about 30 multiply-adds
    over quarter-size planes and no full-size masks or temporaries. The result is stored parity-major,
    ``(4, H/2, W/2, 3)`` (plane ``2 py + px`` holds pixels ``[py::2, px::2]``), which the slicing plan indexes
    directly; a sensor of odd size is padded with an invalid row/column.
    """

    def __init__(self, ref: ReferenceDemosaic) -> None:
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
        run_tasks(pool, [lambda q=q: self._fill_plane(raw, q) for q in range(4)])
        run_tasks(pool, [lambda q=q: self._demosaic_plane(out, q) for q in range(4)])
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


def run_tasks(pool: ThreadPoolExecutor | None, tasks: list[Callable[[], None]]) -> None:
    """Run ``tasks`` on ``pool`` (or here, in order) and re-raise the first error."""
    if pool is None:
        for task in tasks:
            task()
        return
    for fut in [pool.submit(task) for task in tasks]:
        fut.result()


def split_ranges(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous (start, stop) ranges covering range(n)."""
    edges = np.linspace(0, n, max(1, min(parts, n)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]
