"""Hexagonal microlens geometry and a simplified forward model: 4D light field -> raw Bayer lenslet image.

Geometry (sensor pixels, x right, y down). Lens (i, j) (row i, column j) is centred at

    c(i, j) = origin + (j + h_i) * P + i * Q,   h_i = 0.5 for odd rows, 0 for even rows,
    P = pitch (cos r, sin r),   Q = pitch * sqrt(3) / 2 * (-sin r, cos r)

(``hexUniformRowMajor``: odd rows shifted right by half a pitch; r = MLA rotation). Lens (i, j) samples the
scene at sub-aperture pixel (u, v) = (j + h_i, i * sqrt(3) / 2): sub-aperture pixels are one lens pitch wide, so
hexagonal rows are 0.866 sub-aperture pixels apart and odd rows sit half a pixel to the right. Under each
lens, a pixel at offset d (lens frame) sees sub-aperture (s, t) = (a - d_y / step, a - d_x / step), a =
(views - 1) / 2: the microlens images the main-lens aperture inverted, one view per ``angular_step_px``.

Forward model (simplified, named so in the docs): every sensor pixel belongs to its nearest lens; its value is
the light field at (s, t, v, u) with bilinear interpolation between the four nearest views (linear extrapolation
beyond the outer views, toward the lens edge) and bicubic spatial
interpolation at the lens position, times a white image (per-lens vignetting disc x global falloff), through a
GRBG Bayer filter, plus optional Gaussian noise, quantised to 12 bits above a black level. The rendered views
only cover the kept 7x7 views minus the decoder's margins, so the model extends them first: spatial margins by
edge reflection, the outer ring of views by linear extrapolation in the view index (discarded by the decoder).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro.errors import DecodeError

SQRT3_2 = math.sqrt(3.0) / 2.0
#: Bayer pattern of the simulated sensor: 2x2 tile, row-major (G R / B G). OpenCV calls this "GB".
BAYER_PATTERN = "grbg"
_CHANNEL = {"r": 0, "g": 1, "b": 2}


@dataclass(frozen=True)
class LensletGeometry:
    """Sensor and microlens-array layout.

    Attributes
    ----------
    sensor_width, sensor_height : int
        Raw image size (pixels).
    decoded_width, decoded_height : int
        Size of the decoded (rectangular) sub-aperture images, before the margin crop.
    views : int
        Decoded sub-apertures per axis (9 for the first-generation Lytro).
    pitch_px : float
        Lens spacing along a row (pixels).
    rotation_rad : float
        Rotation of the lens rows against the sensor rows.
    origin_x, origin_y : float
        Sensor position of lens (0, 0), which samples sub-aperture pixel (0, 0).
    angular_step_px : float
        Sensor pixels between adjacent sub-apertures under one lens.
    black_level, white_level : int
        12-bit raw values of black and of saturation.
    """

    sensor_width: int = 3280
    sensor_height: int = 3280
    decoded_width: int = 328
    decoded_height: int = 328
    views: int = 9
    pitch_px: float = 10.0
    rotation_rad: float = 1.0e-3
    origin_x: float = 5.3
    origin_y: float = 5.2
    angular_step_px: float = 1.0
    black_level: int = 168
    white_level: int = 4095

    def __post_init__(self) -> None:
        if self.views < 3 or self.views % 2 == 0:
            raise ValueError(f"views must be odd and >= 3, got {self.views}")
        if not self.pitch_px > 2:
            raise ValueError(f"pitch_px must be > 2, got {self.pitch_px}")
        if not 0 < self.angular_step_px * (self.views - 1) < self.pitch_px * 1.2:
            raise ValueError("the sub-apertures must fit under one lens: (views - 1) * angular_step_px < pitch")
        if not 0 <= self.black_level < self.white_level <= 4095:
            raise ValueError("need 0 <= black_level < white_level <= 4095")
        if min(self.sensor_width, self.sensor_height, self.decoded_width, self.decoded_height) <= 0:
            raise ValueError("sizes must be positive")

    @classmethod
    def for_camera(
        cls, camera: LightFieldCamera, *, margin: int = 4, extra_views: int = 1, pitch_px: float = 10.0, **kw
    ) -> LensletGeometry:
        """The geometry whose decoded views, after dropping ``extra_views`` rings and ``margin`` px, are ``camera``."""
        dw, dh = camera.width + 2 * margin, camera.height + 2 * margin
        defaults = {
            "sensor_width": round(pitch_px * dw),
            "sensor_height": round(pitch_px * dh),
            "angular_step_px": pitch_px / 10.0,
        }
        return cls(
            decoded_width=dw, decoded_height=dh, views=camera.grid + 2 * extra_views, pitch_px=pitch_px,
            **{**defaults, **kw},
        )  # fmt: skip

    @property
    def row_step_px(self) -> float:
        return self.pitch_px * SQRT3_2

    @property
    def col_vector(self) -> np.ndarray:
        return self.pitch_px * np.array([math.cos(self.rotation_rad), math.sin(self.rotation_rad)])

    @property
    def row_vector(self) -> np.ndarray:
        return self.row_step_px * np.array([-math.sin(self.rotation_rad), math.cos(self.rotation_rad)])

    @property
    def lens_rows(self) -> int:
        """Hexagonal rows needed to cover the decoded height plus one for interpolation."""
        return math.ceil((self.decoded_height - 1) / SQRT3_2) + 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LensletGeometry:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def _extend_views(views: np.ndarray, extra: int, margin: int) -> np.ndarray:
    """(g, g, H, W, 3) -> (g + 2e, g + 2e, H + 2m, W + 2m, 3): reflect spatially, extrapolate views linearly."""
    v = np.pad(views, ((0, 0), (0, 0), (margin, margin), (margin, margin), (0, 0)), mode="reflect")
    for _ in range(extra):
        for axis in (0, 1):
            first = 2 * np.take(v, [0], axis) - np.take(v, [1], axis)
            last = 2 * np.take(v, [-1], axis) - np.take(v, [-2], axis)
            v = np.concatenate([first, v, last], axis=axis)
    return np.clip(v, 0.0, 1.0).astype(np.float32)


def _bayer_channel(h: int, w: int) -> np.ndarray:
    tile = np.array([[_CHANNEL[BAYER_PATTERN[0]], _CHANNEL[BAYER_PATTERN[1]]],
                     [_CHANNEL[BAYER_PATTERN[2]], _CHANNEL[BAYER_PATTERN[3]]]])  # fmt: skip
    return np.tile(tile, (h // 2 + 1, w // 2 + 1))[:h, :w]


def nearest_lens(geom: LensletGeometry, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices (i, j) of the lens nearest to each sensor point (x, y) (hexagonal cells)."""
    rx = x - geom.origin_x
    ry = y - geom.origin_y
    cr, sr = math.cos(geom.rotation_rad), math.sin(geom.rotation_rad)
    a = (cr * rx + sr * ry) / geom.pitch_px  # along rows, in pitches
    b = (-sr * rx + cr * ry) / geom.row_step_px  # across rows, in row steps
    i0 = np.floor(b).astype(np.int64)
    best_i = best_j = best_d = None
    for di in (0, 1):
        i = i0 + di
        h = 0.5 * (i & 1)
        j = np.rint(a - h).astype(np.int64)
        d = ((a - h - j) * geom.pitch_px) ** 2 + ((b - i) * geom.row_step_px) ** 2
        if best_d is None:
            best_i, best_j, best_d = i, j, d
        else:
            closer = d < best_d
            best_i = np.where(closer, i, best_i)
            best_j = np.where(closer, j, best_j)
            best_d = np.where(closer, d, best_d)
    return best_i, best_j


def lens_centres(geom: LensletGeometry, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sensor positions (x, y) of lenses (i, j)."""
    a = j + 0.5 * (i & 1)
    P, Q = geom.col_vector, geom.row_vector
    return geom.origin_x + a * P[0] + i * Q[0], geom.origin_y + a * P[1] + i * Q[1]


def white_image(geom: LensletGeometry) -> np.ndarray:
    """(H, W) float32 relative white-image response in [0, 1]: a vignetted disc under each lens.

    Per-lens falloff 1 - (r / R)^4 with R = 0.51 pitch (so the corner views of the 9x9 grid are dark, as on
    the real camera), times a global falloff 1 - 0.25 (rho / rho_max)^2 across the sensor.
    """
    y, x = np.mgrid[0 : geom.sensor_height, 0 : geom.sensor_width].astype(np.float64)
    i, j = nearest_lens(geom, x, y)
    cx, cy = lens_centres(geom, i, j)
    r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (0.51 * geom.pitch_px) ** 2
    disc = np.clip(1.0 - r2 * r2, 0.0, 1.0)
    rho2 = ((x - geom.sensor_width / 2) ** 2 + (y - geom.sensor_height / 2) ** 2) / (
        (geom.sensor_width / 2) ** 2 + (geom.sensor_height / 2) ** 2
    )
    return (disc * (1.0 - 0.25 * rho2)).astype(np.float32)


def quantise(relative: np.ndarray, geom: LensletGeometry, *, gain: float = 0.9) -> np.ndarray:
    """Relative response (1 = ``gain`` of full scale) -> (H, W) uint16 12-bit raw with black level."""
    span = geom.white_level - geom.black_level
    return np.clip(np.rint(geom.black_level + gain * span * relative), 0, geom.white_level).astype(np.uint16)


def extended_camera(camera: LightFieldCamera, *, margin: int = 4, extra_views: int = 1) -> LightFieldCamera:
    """The camera of all decoded sub-apertures (before keep/crop): its inner views, cropped, are ``camera``.

    A renderer that can afford it renders this camera, so the forward model needs no extrapolation.
    """
    return LightFieldCamera(**{
        **camera.to_dict(),
        "width": camera.width + 2 * margin, "height": camera.height + 2 * margin,
        "cx": camera.cx + margin, "cy": camera.cy + margin, "grid": camera.grid + 2 * extra_views,
    })  # fmt: skip


def render_raw(
    lf: LightField,
    geom: LensletGeometry,
    *,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
    white: np.ndarray | None = None,
) -> np.ndarray:
    """Forward model: a (kept-size) light field -> (sensor_height, sensor_width) uint16 12-bit Bayer raw.

    Parameters
    ----------
    lf : LightField
        Views (g, g, H, W, 3) linear RGB in [0, 1]: either all decoded sub-apertures (the
        :func:`extended_camera`; used as they are) or the kept ones, with ``g + 2 * extra == geom.views`` and
        ``H + 2 * margin == geom.decoded_height`` (likewise W); the missing ring and margins are then
        extrapolated.
    noise_std : float
        Gaussian read/shot noise, standard deviation relative to full scale (0 = none).
    white : (sensor_height, sensor_width) float32, optional
        A precomputed :func:`white_image` (saves its computation when rendering many captures).
    """
    g, cam = lf.camera.grid, lf.camera
    extra = (geom.views - g) // 2
    if extra < 0 or g + 2 * extra != geom.views:
        raise DecodeError(f"light field grid {g} does not fit {geom.views} sub-apertures")
    margin = (geom.decoded_width - cam.width) // 2
    if (cam.width + 2 * margin, cam.height + 2 * margin) != (geom.decoded_width, geom.decoded_height):
        raise DecodeError(
            f"views of {cam.width}x{cam.height} + 2x{margin} px margin do not match the decoded size "
            f"{geom.decoded_width}x{geom.decoded_height}"
        )
    if margin < 0:
        raise DecodeError("views are larger than the decoded size")
    ext = _extend_views(lf.views, extra, margin) if extra or margin else lf.views  # (n, n, H9, W9, 3)
    n = geom.views
    # Every lens the sensor can see, with one lens of slack on each side.
    rows = np.arange(-1, geom.lens_rows + 2)
    cols = np.arange(-2, geom.decoded_width + 3)
    ii, jj = np.meshgrid(rows, cols, indexing="ij")
    u = (jj + 0.5 * (ii & 1)).astype(np.float32)
    v = (ii * SQRT3_2).astype(np.float32)
    hexs = np.empty((n * n, *u.shape, 3), np.float32)
    for k in range(n * n):
        hexs[k] = cv2.remap(ext[k // n, k % n], u, v, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    np.clip(hexs, 0.0, 1.0, out=hexs)

    H, W = geom.sensor_height, geom.sensor_width
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    i, j = nearest_lens(geom, x, y)
    cx, cy = lens_centres(geom, i, j)
    cr, sr = math.cos(geom.rotation_rad), math.sin(geom.rotation_rad)
    dx, dy = x - cx, y - cy
    a = (n - 1) / 2
    # Continuous view coordinates; beyond the outer views (lens edge) they are extrapolated linearly.
    t = np.clip(a - (cr * dx + sr * dy) / geom.angular_step_px, -2, n + 1)
    s = np.clip(a - (-sr * dx + cr * dy) / geom.angular_step_px, -2, n + 1)
    del x, y, dx, dy, cx, cy
    s0 = np.clip(np.floor(s).astype(np.int64), 0, n - 2)
    t0 = np.clip(np.floor(t).astype(np.int64), 0, n - 2)
    ws = (s - s0).astype(np.float32)
    wt = (t - t0).astype(np.float32)
    li = np.clip(i - rows[0], 0, len(rows) - 1)
    lj = np.clip(j - cols[0], 0, len(cols) - 1)
    ch = _bayer_channel(H, W)
    flat = hexs.reshape(-1)
    base = (li * len(cols) + lj) * 3 + ch  # offset within one view
    stride = u.size * 3

    def at(sv: np.ndarray, tv: np.ndarray) -> np.ndarray:
        return flat[(sv * n + tv) * stride + base]

    value = (1 - ws) * ((1 - wt) * at(s0, t0) + wt * at(s0, t0 + 1)) + ws * (
        (1 - wt) * at(s0 + 1, t0) + wt * at(s0 + 1, t0 + 1)
    )
    np.clip(value, 0.0, 1.0, out=value)
    w = white_image(geom) if white is None else white
    value = value * w
    if noise_std > 0:
        rng = rng or np.random.default_rng(1234)
        value = value + rng.normal(0.0, noise_std, value.shape).astype(np.float32)
    return quantise(value, geom)
