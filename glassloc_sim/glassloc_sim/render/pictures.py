"""PNG pictures of a rendered light field: centre view, GT depth, glass mask, sub-aperture mosaic, EPI."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from glassloc_ros.lightfield import LightField
from glassloc_sim.render.ground_truth import GroundTruth


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear [0, 1] RGB -> 8-bit sRGB-ish (gamma 2.2), BGR order for OpenCV."""
    return (np.clip(rgb, 0, 1) ** (1 / 2.2) * 255 + 0.5).astype(np.uint8)[..., ::-1]


def depth_picture(depth: np.ndarray) -> np.ndarray:
    """Colour-mapped depth (turbo), black where there is no surface."""
    d = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(d)
    if not ok.any():
        return np.zeros((*d.shape, 3), np.uint8)
    lo, hi = np.percentile(d[ok], [1, 99])
    u8 = (np.clip((d - lo) / max(hi - lo, 1e-9), 0, 1) * 255).astype(np.uint8)
    img = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)
    img[~ok] = 0
    return img


def mosaic(views: np.ndarray, *, max_size: int = 1400) -> np.ndarray:
    """All sub-aperture views tiled in their grid order (1 px gaps), downscaled to fit ``max_size``."""
    g, _, H, W, _ = views.shape
    tile = np.full((g * (H + 1), g * (W + 1), 3), 255, np.uint8)
    for s in range(g):
        for t in range(g):
            tile[s * (H + 1) : s * (H + 1) + H, t * (W + 1) : t * (W + 1) + W] = to_srgb8(views[s, t])
    k = min(1.0, max_size / max(tile.shape[:2]))
    return cv2.resize(tile, None, fx=k, fy=k, interpolation=cv2.INTER_AREA) if k < 1 else tile


def epi(views: np.ndarray, *, row: int | None = None, zoom: int = 4, stretch: int = 12) -> np.ndarray:
    """Horizontal epipolar-plane image of the centre grid row at image row ``row``.

    Rows of the EPI are views t = 0..g-1; each is repeated ``stretch`` times and the image is upsampled ``zoom``
    times (cubic) so that sub-pixel parallax shows as slanted lines.
    """
    g, _, H, _, _ = views.shape
    c = (g - 1) // 2
    row = H // 2 if row is None else row
    strip = views[c, :, row]  # (g, W, 3)
    img = to_srgb8(np.repeat(strip, stretch, axis=0))
    return cv2.resize(img, None, fx=zoom, fy=1, interpolation=cv2.INTER_CUBIC)


def write_pictures(lf: LightField, gt: GroundTruth | None, out_dir: str | Path, stem: str) -> list[Path]:
    """Write ``<stem>_centre.png``, ``_mosaic.png``, ``_epi.png`` (+ ``_depth.png``, ``_glass.png`` with GT)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = lf.camera.centre
    files = {
        f"{stem}_centre.png": to_srgb8(lf.views[c, c]),
        f"{stem}_mosaic.png": mosaic(lf.views),
        f"{stem}_epi.png": epi(lf.views),
    }
    if gt is not None:
        files[f"{stem}_depth.png"] = depth_picture(gt.depth[c, c])
        files[f"{stem}_glass.png"] = (gt.glass_mask[c, c] * 255).astype(np.uint8)
    paths = []
    for name, img in files.items():
        p = out / name
        if not cv2.imwrite(str(p), img):
            raise OSError(f"could not write {p}")
        paths.append(p)
    return paths
