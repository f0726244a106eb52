"""Fused CPU kernels (numba) of the shift stage: spectra times phase ramps (:func:`phase_products`) and every
view's Chebyshev node histogram in one pass (:func:`omega_histograms`).

Numba is optional (:func:`glassloc_ros.dlv.kernels.available`); each function raises RuntimeError without it,
and the callers in :mod:`glassloc_ros.dlv.cost_shift` then use numpy.
"""

from __future__ import annotations

import numpy as np

from glassloc_ros.dlv import chebyshev

try:  # numba is a pinned dependency, but the torch paths must keep working without it
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None


if numba is not None:

    @njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
    def _phase_products(X, view, ey, ex, out):  # pragma: no cover
        b = ey.shape[0]
        C, Hp, Wr = X.shape[1], X.shape[2], X.shape[3]
        for q in prange(b * Hp):
            j = q // Hp
            y = q - j * Hp
            e = ey[j, y]
            for c in range(C):
                xr = X[view[j], c, y]
                orow = out[j, c, y]
                for x in range(Wr):
                    orow[x] = xr[x] * (e * ex[j, x])


def phase_products(X: np.ndarray, view: np.ndarray, ey: np.ndarray, ex: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[j] = X[view[j]] * ey[j][:, None] * ex[j][None, :]``: spectra times b separable phase ramps.

    X (A, C, Hp, Wr), ey (b, Hp), ex (b, Wr) complex64, view (b,) int indices into X; out (>= b, C, Hp, Wr)
    complex64 (the first b are written). One parallel pass instead of numpy's outer product and broadcast
    multiply (single-threaded, with a temporary).
    """
    if numba is None:
        raise RuntimeError("numba is not installed")
    b = ey.shape[0]
    if view.shape != (b,) or ex.shape[0] != b or ey.shape[1] != X.shape[2] or ex.shape[1] != X.shape[3]:
        raise ValueError(f"ramps {ey.shape}, {ex.shape}, views {view.shape} do not match spectra {X.shape}")
    if out.shape[0] < b or out.shape[1:] != X.shape[1:] or view.min(initial=0) < 0 or view.max(initial=0) >= len(X):
        raise ValueError(f"out {out.shape} or view indices do not fit spectra {X.shape}")
    _phase_products(
        X, np.ascontiguousarray(view, dtype=np.int64), np.ascontiguousarray(ey), np.ascontiguousarray(ex), out[:b]
    )
    return out[:b]


if numba is not None:

    @njit(parallel=True, cache=True, boundscheck=False)
    def _omega_histograms(X, rx, ry, ky, kx, bins, scale, hist, xmax):  # pragma: no cover
        # Per view: |omega| / 2 of every coefficient, its bin (once for all channels), then |X| * scale per bin.
        A, C, Hp, Wc = X.shape
        for a in prange(A):
            v = np.empty((Hp, Wc))
            m = 0.0
            for i in range(Hp):
                for j in range(Wc):
                    t = abs(np.pi * (kx[j] * rx[a] + ky[i] * ry[a]))
                    v[i, j] = t
                    if t > m:
                        m = t
            xmax[a] = m
            if m == 0.0:
                continue
            which = np.empty((Hp, Wc), dtype=np.int64)
            for i in range(Hp):
                for j in range(Wc):
                    which[i, j] = min(int(v[i, j] / m * bins), bins - 1)
            for c in range(C):
                h = hist[a, c]
                for i in range(Hp):
                    for j in range(Wc):
                        z = X[a, c, i, j]
                        h[which[i, j]] += np.sqrt(np.float64(z.real) ** 2 + np.float64(z.imag) ** 2) * scale[i, j]


def omega_histograms(
    X: np.ndarray, half_ranges: np.ndarray, full_size: tuple[int, int], bins: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every view's :func:`glassloc_ros.dlv.chebyshev.omega_histogram` in one parallel pass over the spectra.

    ``X``: (A, C, Hp, Wp // 2 + 1) complex64 spectra; ``half_ranges``: (A, 2) half-range shifts (pixels); ``bins``
    None = ``chebyshev.HISTOGRAM_BINS``. Returns ``(hist (A, C, bins), xmax (A,))``. The per-view numpy version
    computes |X| and a bincount per view and channel (45 ms for 48 views at 336^2 here).
    """
    bins = chebyshev.HISTOGRAM_BINS if bins is None else int(bins)
    scale = chebyshev.rfft_multiplicity(*full_size)
    Hp, Wp = full_size
    X = np.ascontiguousarray(X)
    hr = np.asarray(half_ranges, dtype=np.float64).reshape(-1, 2)
    if X.ndim != 4 or X.shape[0] != len(hr) or X.shape[2:] != (Hp, Wp // 2 + 1) or X.dtype != np.complex64:
        raise ValueError(f"X must be (A, C, {Hp}, {Wp // 2 + 1}) complex64 for {len(hr)} views, got {X.shape}")
    hist = np.zeros((X.shape[0], X.shape[1], bins))
    xmax = np.zeros(X.shape[0])
    ky = np.fft.fftfreq(Hp)
    kx = np.fft.rfftfreq(Wp)
    _omega_histograms(X, hr[:, 0].copy(), hr[:, 1].copy(), ky, kx, bins, np.ascontiguousarray(scale), hist, xmax)
    return hist, xmax
