"""A plain, slow implementation of GlassLoc eqs. 1-3, written for checking the fast path, not for use.

Per point, per viewpoint, per sub-aperture, per depth, with no batching, no FFT and no shared work: the shifted
sub-aperture value at a pixel is the inverse DFT of the phase-shifted spectrum evaluated at that single pixel
(a direct double sum over all frequencies), the ray difference and eq. 3 are computed from those scalars, and the
likelihood at a point is the trilinear blend of eq. 3 at the 8 surrounding (depth, row, column) grid nodes. Its
conventions (reflect padding, zeroed Nyquist, frustum rule, ray difference) are those documented in ``shift``,
``cost`` and ``fusion``; it shares none of their code beyond the camera model and ``DepthHypotheses``.
"""

from __future__ import annotations

import ducc0
import numpy as np

from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.lightfield import LightField


class _View:
    """Spectra of one light field's padded sub-apertures and a cache of eq. 3 columns."""

    def __init__(self, lf: LightField, hyp: DepthHypotheses, gradient_weight: float, pad: int, ranges=None) -> None:
        cam = lf.camera
        self.lf, self.hyp, self.w, self.pad, self.ranges = lf, hyp, gradient_weight, pad, ranges
        H, W = cam.height, cam.width
        # The padded size convention of ``shift.padded_size``: smallest 2-3-5-7-11-smooth length >= n + 2 pad.
        self.Hp = int(ducc0.fft.good_size(H + 2 * pad))
        self.Wp = int(ducc0.fft.good_size(W + 2 * pad))
        pads = ((pad, self.Hp - H - pad), (pad, self.Wp - W - pad))
        self.spec = {}
        self.centre = None
        for s in range(cam.grid):
            for t in range(cam.grid):
                chans = []
                for ch in range(3):
                    img = np.pad(lf.views[s, t, :, :, ch].astype(np.float64), pads, mode="reflect")
                    if s == t == cam.centre:
                        chans.append(img)
                        continue
                    X = np.fft.fft2(img)
                    if self.Hp % 2 == 0:
                        X[self.Hp // 2, :] = 0
                    if self.Wp % 2 == 0:
                        X[:, self.Wp // 2] = 0
                    chans.append(X)
                if s == t == cam.centre:
                    self.centre = np.stack(chans)
                else:
                    self.spec[(s, t)] = chans
        fy = np.fft.fftfreq(self.Hp)
        fx = np.fft.fftfreq(self.Wp)
        self.fy, self.fx = fy[:, None], fx[None, :]
        self.columns: dict[tuple[int, int], np.ndarray] = {}

    def shifted_value(self, s: int, t: int, ch: int, y: float, x: float) -> float:
        """Sub-aperture (s, t) channel ``ch`` at padded coordinates (y, x), by a direct inverse DFT sum."""
        X = self.spec[(s, t)][ch]
        e = np.exp(2j * np.pi * (self.fy * y + self.fx * x))
        return float((X * e).sum().real / (self.Hp * self.Wp))

    def ray_difference(self, v: int, u: int, k: int) -> float:
        """sum over sub-apertures of T_{a,d_k} at centre pixel (v, u)."""
        cam = self.lf.camera
        d = self.hyp.depths[k]
        Dx, Dy = cam.disparity_per_step(d)
        y0, x0 = v + self.pad, u + self.pad
        grey0 = {}
        for dy, dx in ((0, 0), (0, 1), (0, -1), (1, 0), (-1, 0)):
            grey0[(dy, dx)] = self.centre[:, y0 + dy, x0 + dx].mean()
        total = 0.0
        for s in range(cam.grid):
            for t in range(cam.grid):
                if s == t == cam.centre:
                    continue
                sx, sy = (t - cam.centre) * Dx, (s - cam.centre) * Dy
                vals = {}
                for dy, dx in ((0, 0), (0, 1), (0, -1), (1, 0), (-1, 0)):
                    vals[(dy, dx)] = [self.shifted_value(s, t, ch, y0 + dy + sy, x0 + dx + sx) for ch in range(3)]
                colour = sum(abs(self.centre[ch, y0, x0] - vals[(0, 0)][ch]) for ch in range(3)) / 3.0
                g = {key: sum(val) / 3.0 for key, val in vals.items()}
                gx = 0.5 * (g[(0, 1)] - g[(0, -1)])
                gy = 0.5 * (g[(1, 0)] - g[(-1, 0)])
                gx0 = 0.5 * (grey0[(0, 1)] - grey0[(0, -1)])
                gy0 = 0.5 * (grey0[(1, 0)] - grey0[(-1, 0)])
                total += (1 - self.w) * colour + self.w * 0.5 * (abs(gx - gx0) + abs(gy - gy0))
        return total

    def eq3_column(self, v: int, u: int) -> np.ndarray:
        """Eq. 3 likelihoods of pixel (v, u) at every hypothesis (cached); over the pixel's own range only when
        ranges were given (0 outside it)."""
        key = (v, u)
        if key not in self.columns:
            lo, hi = (0, self.hyp.count) if self.ranges is None else (self.ranges[0][v, u], self.ranges[1][v, u])
            col = np.zeros(self.hyp.count)
            if hi > lo:
                s = np.array([self.ray_difference(v, u, k) for k in range(lo, hi)])
                total = s.sum()
                total *= self.hyp.count / (hi - lo)  # the ray's sum over all K, estimated from its n in range
                col[lo:hi] = (s.max() - s) / total if total > 0 else 0.0
            self.columns[key] = col
        return self.columns[key]

    def likelihood(self, p_world: np.ndarray) -> float:
        """f of eq. 3 at world point p, trilinear over (depth, row, column); 0 outside the frustum/range."""
        cam = self.lf.camera
        T_cw = np.linalg.inv(self.lf.T_world_cam)
        pc = T_cw[:3, :3] @ p_world + T_cw[:3, 3]
        if pc[2] <= 1e-6:
            return 0.0
        u = cam.fx * pc[0] / pc[2] + cam.cx
        v = cam.fy * pc[1] / pc[2] + cam.cy
        k = float(self.hyp.index(pc[2]))
        if not (0 <= u <= cam.width - 1 and 0 <= v <= cam.height - 1 and -1e-4 <= k <= self.hyp.count - 1 + 1e-4):
            return 0.0
        k = min(max(k, 0.0), self.hyp.count - 1.0)
        u0, v0, k0 = int(np.floor(u)), int(np.floor(v)), int(np.floor(k))
        total = 0.0
        for dv in (0, 1):
            for du in (0, 1):
                vv, uu = min(v0 + dv, cam.height - 1), min(u0 + du, cam.width - 1)
                wv = (v - v0) if dv else (1 - (v - v0))
                wu = (u - u0) if du else (1 - (u - u0))
                if wv * wu == 0:
                    continue
                col = self.eq3_column(vv, uu)
                for dk in (0, 1):
                    kk = min(k0 + dk, self.hyp.count - 1)
                    wk = (k - k0) if dk else (1 - (k - k0))
                    total += wv * wu * wk * col[kk]
        return total


def reference_dlv(
    light_fields: list[LightField],
    hypotheses: list[DepthHypotheses],
    points_world: np.ndarray,
    *,
    gradient_weight: float = 0.5,
    pad: int = 8,
    ray_ranges: list | None = None,
) -> np.ndarray:
    """Eq. 1 at each of (M, 3) world points: sum over viewpoints of the eq. 3 likelihood. Returns (M,) float64.

    ``ray_ranges``: per viewpoint the (lo, hi) hypothesis range of each pixel (the "workspace" ray range),
    over which eq. 3 then normalises.
    """
    ranges = ray_ranges or [None] * len(light_fields)
    views = [_View(lf, h, gradient_weight, pad, r) for lf, h, r in zip(light_fields, hypotheses, ranges, strict=True)]
    pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    return np.array([sum(view.likelihood(p) for view in views) for p in pts])
