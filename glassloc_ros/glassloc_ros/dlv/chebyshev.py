"""Phase-shifted images as smooth functions of the depth parameter: Chebyshev interpolation with an error bound.

Over the depth hypotheses the correspondence shift of one sub-aperture moves along a line segment,
``s(tau) = c + tau r`` for tau in [-1, 1] (pixels; ``r`` is the half-range vector of that view). The shifted image
``I(x + s(tau)) = (1/N) sum_k X(k) exp(2 pi i k.(x + c)) exp(i omega_k tau)`` with ``omega_k = 2 pi k.r`` is, for
every pixel, a band-limited function of tau (|omega_k| <= pi (|r_x| + |r_y|) with the Nyquist row/column zeroed).
Because the light field is narrow-baseline (the outermost view moves by under a pixel over the whole depth range),
a polynomial of low degree in tau reproduces it to float precision: a few exact phase shifts at Chebyshev points
per view, then barycentric Lagrange interpolation to every hypothesis, replace one inverse FFT per depth.

Error bound (explicit, used to choose the number of nodes): ``exp(i omega tau) = J_0(omega) + 2 sum_{m>=1} i^m
J_m(omega) T_m(tau)``, so its Chebyshev coefficients are ``|a_m| = 2 |J_m(omega)| <= 2 (|omega|/2)^m / m!``. The
interpolant in n Chebyshev points of the second kind (degree n - 1) is off by at most ``2 sum_{m>=n} |a_m|``
(Trefethen, *Approximation Theory and Approximation Practice*, Thm 4.2), hence

    E_n(omega) <= 4 (|omega|/2)^n / n! / (1 - |omega| / (2 (n + 1)))      (|omega| < 2 (n + 1)),

and by linearity the shifted image is off, at every pixel, by at most ``(1/N) sum_k |X(k)| E_n(omega_k)``
(full spectrum, :func:`interpolation_error_bound`). The bound ignores cancellation between frequencies, so the
actual error is smaller; it does not include float32 rounding of the node images (about 1e-7 of the image range,
amplified by the Lebesgue constant of Chebyshev points, < 3 for n <= 20).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import gammaln


def lobatto_nodes(n: int) -> np.ndarray:
    """n Chebyshev points of the second kind in [-1, 1], ``cos(pi j / (n - 1))``, (n,) float64 (n = 1: [0])."""
    if n < 1:
        raise ValueError(f"need at least one node, got {n}")
    if n == 1:
        return np.zeros(1)
    return np.cos(np.pi * np.arange(n) / (n - 1))


def lagrange_weights(nodes: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(len(tau), n) Lagrange basis values at ``tau``: ``p(tau) = weights @ f(nodes)``.

    Barycentric formula (weights from the node products: fine for the n <= ~30 used here, float64); a tau that
    coincides with a node gets that node's unit vector, so interpolating at the nodes is exact.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    n = nodes.size
    if n == 1:
        return np.ones((tau.size, 1))
    diff = nodes[None, :] - nodes[:, None]
    np.fill_diagonal(diff, 1.0)
    bw = 1.0 / np.prod(diff, axis=0)  # general barycentric weights (fine for the small n used here)
    bw /= np.abs(bw).max()
    d = tau[:, None] - nodes[None, :]
    hit = np.isclose(d, 0.0, atol=1e-14, rtol=0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = bw[None, :] / d
        out = q / q.sum(axis=1, keepdims=True)
    rows = hit.any(axis=1)
    out[rows] = hit[rows].astype(np.float64)
    return out


def tail_bound(omega: np.ndarray, n: int) -> np.ndarray:
    """Bound ``E_n(omega)`` on |exp(i omega tau) - p(tau)| over [-1, 1] for the n-point interpolant (module doc)."""
    x = np.abs(np.asarray(omega, dtype=np.float64)) / 2.0
    if n < 2:
        return np.where(x > 0, np.inf, 0.0)
    ratio = x / (n + 1)
    with np.errstate(divide="ignore"):
        lead = np.exp(n * np.log(np.where(x > 0, x, 1.0)) - gammaln(n + 1))
    out = 4.0 * lead / np.where(ratio < 1.0, 1.0 - ratio, 1.0)
    out = np.where(x > 0, out, 0.0)
    return np.where(ratio < 1.0, out, np.inf)


def interpolation_error_bound(
    magnitude: np.ndarray, half_range_px: tuple[float, float], n: int, *, full_size: tuple[int, int]
) -> float:
    """Max over pixels of |interpolated - exact shifted image| for n Chebyshev nodes (module docstring).

    Parameters
    ----------
    magnitude : (..., Hp, Wp // 2 + 1) float
        |rfft2| of the padded image(s) (unnormalised, as ``scipy.fft.rfft2``); the bound is the max over the
        leading axes (channels).
    half_range_px : (r_x, r_y)
        Half-range shift vector of the view over the hypotheses (pixels).
    n : int
        Number of Chebyshev nodes.
    full_size : (Hp, Wp)
        Padded image size (for the frequencies and the 1/N of the inverse transform).
    """
    Hp, Wp = full_size
    ky = np.fft.fftfreq(Hp)[:, None]
    kx = np.fft.rfftfreq(Wp)[None, :]
    omega = 2.0 * np.pi * (kx * half_range_px[0] + ky * half_range_px[1])
    e = tail_bound(omega, n) * rfft_multiplicity(Hp, Wp)
    mag = np.asarray(magnitude, dtype=np.float64).reshape(-1, Hp, kx.size)
    with np.errstate(invalid="ignore"):
        per = np.where(mag > 0, mag * e, 0.0).sum(axis=(-2, -1))
    return float(per.max())


HISTOGRAM_BINS = 1024  # bins of |omega| / 2 for the bound (see :func:`omega_histogram`)


def rfft_multiplicity(Hp: int, Wp: int) -> np.ndarray:
    """(Hp, Wp // 2 + 1) count of the frequencies each rfft coefficient stands for, over the 1/N of the inverse."""
    Wc = Wp // 2 + 1
    mult = np.full((1, Wc), 2.0)  # rfft columns 1.. stand for two conjugate frequencies
    mult[0, 0] = 1.0
    if Wp % 2 == 0:
        mult[0, -1] = 1.0
    return np.broadcast_to(mult, (Hp, Wc)) / (Hp * Wp)


def omega_histogram(
    magnitude: np.ndarray, half_range_px: tuple[float, float], *, full_size: tuple[int, int], bins: int = HISTOGRAM_BINS
) -> tuple[np.ndarray, float]:
    """Spectrum magnitude summed into bins of ``|omega| / 2`` (per channel) and the largest ``|omega| / 2``.

    E_n grows with |omega|: summing |X| into bins of |omega| / 2 and taking each bin's upper edge keeps the bound
    an upper bound (about 2 % above the per-frequency sum for n ~ 20) and makes each evaluation cheap. Returns
    ``(hist (channels, bins), xmax)``; ``magnitude`` is (..., Hp, Wp // 2 + 1) as in :func:`nodes_for_tolerance`.
    """
    Hp, Wp = full_size
    ky = np.fft.fftfreq(Hp)[:, None]
    kx = np.fft.rfftfreq(Wp)[None, :]
    x = np.abs(np.pi * (kx * half_range_px[0] + ky * half_range_px[1])).reshape(-1)  # |omega| / 2
    mult = rfft_multiplicity(Hp, Wp).reshape(1, -1)
    mag = np.asarray(magnitude, dtype=np.float64).reshape(-1, Hp * kx.size) * mult
    xmax = float(x.max())
    if xmax == 0.0:
        return np.zeros((mag.shape[0], bins)), 0.0
    which = np.minimum((x / xmax * bins).astype(np.int64), bins - 1)
    return np.stack([np.bincount(which, weights=m, minlength=bins) for m in mag]), xmax


def nodes_from_histogram(hist: np.ndarray, xmax: float, tolerance: float, *, max_nodes: int) -> tuple[int, float]:
    """:func:`nodes_for_tolerance` from a view's :func:`omega_histogram` (``xmax`` 0: a view that does not move)."""
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"shift tolerance must be finite and > 0, got {tolerance}")
    if xmax == 0.0:
        return 1, 0.0
    bins = hist.shape[-1]
    edge = xmax * np.arange(1, bins + 1) / bins
    logx = np.log(edge)

    def bound_at(n: int) -> float:
        if xmax >= n + 1:
            return math.inf
        lead = np.exp(n * logx - gammaln(n + 1))  # (|omega|/2)^n / n! at the bin edges
        return float((hist @ (4.0 * lead / (1.0 - edge / (n + 1)))).max())

    lo = max(2, math.floor(xmax))  # below this the bound is infinite
    if lo > max_nodes or bound_at(max_nodes) > tolerance:
        return max_nodes + 1, bound_at(max_nodes)
    hi = max_nodes  # invariant: bound_at(hi) <= tolerance
    while lo < hi:
        mid = (lo + hi) // 2
        if bound_at(mid) <= tolerance:
            hi = mid
        else:
            lo = mid + 1
    return hi, bound_at(hi)


def nodes_for_tolerance(
    magnitude: np.ndarray,
    half_range_px: tuple[float, float],
    tolerance: float,
    *,
    full_size: tuple[int, int],
    max_nodes: int,
) -> tuple[int, float]:
    """Fewest Chebyshev nodes (>= 2, or 1 for a view that does not move) whose bound is <= ``tolerance``.

    The same bound as :func:`interpolation_error_bound` (max over channels); it decreases with n once
    n + 1 > max |omega| / 2, so the smallest n is found by bisection over [2, max_nodes]. Returns ``(n, bound)``;
    ``n = max_nodes + 1`` (and the bound at ``max_nodes``) when no n <= ``max_nodes`` reaches the tolerance: the
    caller then shifts exactly at every hypothesis.
    """
    hist, xmax = omega_histogram(magnitude, half_range_px, full_size=full_size)  # xmax 0: a view that does not move
    return nodes_from_histogram(hist, xmax, tolerance, max_nodes=max_nodes)
