"""Exactly known Lambertian light fields for testing the DLV (a simplified, named model, not a renderer).

Every sub-aperture pixel ray (``LightFieldCamera.pixel_rays``) is intersected analytically with planes and
axis-aligned boxes; the colour at the hit is a *solid texture*: a sum of a few 3-D sinusoids of the world point,
so it depends on the surface point only (Lambertian) and, for wavelengths of several pixels, is band-limited in
the image, which makes the frequency-domain sub-pixel shift exact up to perspective warp. Ground truth is the
centre-view depth (along the optical axis) of the first hit.

An optional *highlight* models a specular reflection as a saturated Gaussian spot at the projection of a virtual
point (the mirror image of a light, which lies behind the reflecting surface); it is added on top of the texture
and clipped at 1, so it is saturated and consistent across sub-apertures at the virtual depth, not the surface's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightField, LightFieldCamera


@dataclass(frozen=True)
class Plane:
    """Infinite plane through ``point`` with normal ``normal`` (world frame, metres)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [lo, hi] in the world frame (metres)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class SolidTexture:
    """RGB solid texture ``0.5 + sum_i a_i sin(2 pi k_i . p + phi_i)`` per channel (k in cycles per metre)."""

    wavevectors: np.ndarray  # (C, n, 3)
    phases: np.ndarray  # (C, n)
    amplitudes: np.ndarray  # (C, n)

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        *,
        n: int = 6,
        wavelength_m: tuple[float, float] = (0.006, 0.02),
        amplitude: float = 0.4,
    ) -> SolidTexture:
        """Random directions and wavelengths in ``wavelength_m``; total amplitude per channel ``amplitude``."""
        dirs = rng.normal(size=(3, n, 3))
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        lam = rng.uniform(*wavelength_m, size=(3, n, 1))
        amp = rng.uniform(0.5, 1.0, size=(3, n))
        amp *= amplitude / amp.sum(axis=1, keepdims=True)
        return cls(dirs / lam, rng.uniform(0, 2 * np.pi, size=(3, n)), amp)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) RGB in [0.5 - amplitude, 0.5 + amplitude]."""
        arg = 2 * np.pi * np.einsum("...j,cnj->...cn", p, self.wavevectors) + self.phases
        return 0.5 + np.einsum("...cn,cn->...c", np.sin(arg), self.amplitudes)


@dataclass(frozen=True)
class Highlight:
    """A saturated specular spot: Gaussian of ``sigma_px`` and peak ``amplitude`` at a virtual world point."""

    point_world: tuple[float, float, float]
    sigma_px: float = 3.0
    amplitude: float = 1.5


@dataclass
class LambertianScene:
    """Planes and boxes sharing one solid texture; ``background`` colour where a ray hits nothing."""

    texture: SolidTexture
    planes: list[Plane] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    background: float = 0.0

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit (inf where none) for origins (3,) and directions (..., 3)."""
        t_best = np.full(d.shape[:-1], np.inf)
        for pl in self.planes:
            n = np.asarray(pl.normal, dtype=np.float64)
            den = d @ n
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (np.asarray(pl.point) - o) @ n / den
            t = np.where((t > 1e-9) & np.isfinite(t), t, np.inf)
            t_best = np.minimum(t_best, t)
        for bx in self.boxes:
            lo, hi = np.asarray(bx.lo), np.asarray(bx.hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / d
                t1, t2 = (lo - o) * inv, (hi - o) * inv
            tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
            hit = (tmax >= tmin) & (tmax > 1e-9)
            t = np.where(hit, np.where(tmin > 1e-9, tmin, tmax), np.inf)
            t_best = np.minimum(t_best, t)
        return t_best


def render_lambertian(
    scene: LambertianScene,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    *,
    highlights: tuple[Highlight, ...] = (),
    capture_id: str = "synthetic",
) -> tuple[LightField, np.ndarray]:
    """Ray-cast every sub-aperture view of ``scene``.

    Returns
    -------
    lf : LightField
        Views (g, g, H, W, 3) float32 in [0, 1].
    depth : (H, W) float64
        Centre-view depth of the first hit (metres, optical axis); inf where the ray hits nothing.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    g = camera.grid
    views = np.empty((g, g, camera.height, camera.width, 3), dtype=np.float32)
    depth = None
    for s in range(g):
        for tt in range(g):
            o_cam, d_cam = camera.pixel_rays(s, tt)
            o_w, d_w = R @ o_cam + t, d_cam @ R.T
            lam = scene.intersect(o_w, d_w)
            hit = np.isfinite(lam)
            p = o_w + np.where(hit, lam, 0.0)[..., None] * d_w
            img = np.where(hit[..., None], scene.texture(p), scene.background)
            for h in highlights:
                pc = (np.asarray(h.point_world) - t) @ R  # in the centre optical frame
                uv = camera.project(pc, s, tt)
                u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
                r2 = (u - uv[0]) ** 2 + (v - uv[1]) ** 2
                img = img + h.amplitude * np.exp(-0.5 * r2 / h.sigma_px**2)[..., None]
            views[s, tt] = np.clip(img, 0.0, 1.0)
            if s == camera.centre and tt == camera.centre:
                depth = np.where(hit, lam, np.inf)  # d has unit z in the camera frame: lam is the depth
    lf = LightField(views=views, camera=camera, T_world_cam=T, capture_id=capture_id)
    return lf, depth


def plane_and_box_views(
    camera: LightFieldCamera, eyes: Sequence[Sequence[float]], *, seed: int = 1234
) -> list[LightField]:
    """Light fields of a textured plane z = 0 with a 4 x 4 x 4 cm textured box on it at the origin, seen from
    ``eyes`` (looking at the origin; capture ids ``v0``, ``v1``, ...). The shared scene of the fast-path tests."""
    scene = LambertianScene(
        SolidTexture.random(np.random.default_rng(seed)),
        planes=[Plane((0, 0, 0), (0, 0, 1))],
        boxes=[Box((-0.02, -0.02, 0.0), (0.02, 0.02, 0.04))],
    )
    return [render_lambertian(scene, camera, look_at(e, [0, 0, 0]), capture_id=f"v{i}")[0] for i, e in enumerate(eyes)]


def mirrored_light_views(
    camera: LightFieldCamera, eyes: Sequence[Sequence[float]], *, seed: int = 1234
) -> list[LightField]:
    """Light fields of a textured plane z = 0, seen from ``eyes`` (looking at the origin), with the mirror image
    of a light 4 cm behind the plane: a saturated spot that moves with the viewpoint (1.2 cm per further eye), as
    a specular highlight does. The scene of the reflection-suppression tests (eqs. 4-6)."""
    scene = LambertianScene(SolidTexture.random(np.random.default_rng(seed)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    return [
        render_lambertian(
            scene, camera, look_at(eye, [0, 0, 0]), highlights=(Highlight((0.012 * i, 0.0, -0.04), sigma_px=2.5),)
        )[0]
        for i, eye in enumerate(eyes)
    ]
