"""Render a LightFieldCamera at a pose with Mitsuba 3, and exact per-view ground truth by ray casting.

Each sub-aperture view is a separate pinhole render: origin at the view centre, the centre view's orientation,
and the principal point shifted as in :class:`LightFieldCamera` (zero disparity at the focal plane). Each view
gets its own seed derived from (seed, s, t), so sensor noise is independent between views and the whole light
field is reproducible bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from glassloc_ros.geometry import check_transform
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_sim.render.ground_truth import GroundTruth, cast_ground_truth
from glassloc_sim.render.mitsuba_scene import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    effective_integrator,
    load_scene_mitsuba,
    select_variant,
)
from glassloc_sim.scenes.spec import SceneSpec

# Optical frame (x right, y down, z forward) -> Mitsuba camera frame (x left, y up, z forward).
_FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])


class RenderError(ValueError):
    """Render arguments are invalid (camera, pose, spp)."""


def view_seed(seed: int, s: int, t: int) -> int:
    """Independent, reproducible per-view seed (32-bit)."""
    return int(np.random.SeedSequence([int(seed), int(s), int(t)]).generate_state(1)[0])


def view_sensor_dict(camera: LightFieldCamera, T_world_cam: np.ndarray, s: int, t: int, *, spp: int) -> dict:
    """Mitsuba ``perspective`` sensor dict of sub-aperture view (s, t) (box pixel filter: pixel-area average)."""
    import mitsuba as mi

    W, H = camera.width, camera.height
    T_cam_view = np.eye(4)
    T_cam_view[:3, 3] = camera.view_centres()[s, t]
    pp = camera.view_principal_points()[s, t]
    M = np.asarray(T_world_cam, dtype=np.float64) @ T_cam_view @ _FLIP
    return {
        "type": "perspective",
        "fov": float(np.degrees(2.0 * np.arctan(W / (2.0 * camera.fx)))),
        "fov_axis": "x",
        "principal_point_offset_x": float(-(pp[0] + 0.5 - W / 2.0) / W),
        "principal_point_offset_y": float(-(pp[1] + 0.5 - H / 2.0) / H),
        "near_clip": 0.01,
        "far_clip": 100.0,
        "to_world": mi.ScalarTransform4f(M.tolist()),
        "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }


def _check(camera: LightFieldCamera, T_world_cam: np.ndarray, spp: int) -> np.ndarray:
    if not isinstance(camera, LightFieldCamera):
        raise RenderError(f"camera must be a LightFieldCamera, got {type(camera).__name__}")
    if abs(camera.fx - camera.fy) > 1e-9 * camera.fx:
        raise RenderError(f"the renderer needs square pixels (fx == fy), got fx={camera.fx}, fy={camera.fy}")
    T = check_transform(T_world_cam, "T_world_cam", error=RenderError)
    if int(spp) < 1:
        raise RenderError(f"spp must be >= 1, got {spp}")
    return T


def render_views(
    spec: SceneSpec,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    *,
    spp: int = 8,
    seed: int = 0,
    include_glass: bool = True,
    exposure: float = 1.0,
    max_depth: int = 16,
    max_samples_per_pass: int = 1 << 22,
    progress: Callable[[str], None] | None = None,
    scene=None,
    integrator: str = DEFAULT_INTEGRATOR,
    batch: bool = True,
) -> np.ndarray:
    """Render all sub-aperture views: (grid, grid, H, W, 3) float32 linear RGB, exposure-scaled, clipped to [0, 1].

    ``batch=True`` (default): as many views as fit in ``max_samples_per_pass`` pixels are rendered by one
    Mitsuba ``batch`` sensor (one film, the views side by side, each sub-sensor with its own exact pose and
    principal point), in passes of 1 or 2^k >= 4 samples per pixel (see :func:`_pass_sizes`: bit-reproducible
    film sums), summed in float64; seeds per (view chunk, pass) come from ``seed``. This saves most of the
    per-render cost of tracing the integrator (large for the Python ``glass`` integrator).
    ``batch=False``: one render per view with ``view_seed(seed, s, t)`` (the renderer's original behaviour,
    bit-identical to light fields made before batching). Either way noise is independent between
    views and pixels, and the same arguments give identical arrays.

    ``integrator`` ("glass" or "path", see :data:`INTEGRATORS`) is used when the scene is built here; a passed
    ``scene`` keeps its own.
    """
    import mitsuba as mi

    T = _check(camera, T_world_cam, spp)
    select_variant()
    if scene is None:
        scene, _ = load_scene_mitsuba(spec, include_glass=include_glass, max_depth=max_depth, integrator=integrator)
    g, H, W = camera.grid, camera.height, camera.width
    if batch:
        return _render_batched(scene, camera, T, spp, seed, exposure, max_samples_per_pass, progress)
    passes = max(1, int(np.ceil(H * W * spp / max_samples_per_pass)))
    spp_pass = int(np.ceil(spp / passes))
    passes = int(np.ceil(spp / spp_pass))
    out = np.zeros((g, g, H, W, 3), dtype=np.float32)
    t0 = time.monotonic()
    for s in range(g):
        for t in range(g):
            sensor = mi.load_dict(view_sensor_dict(camera, T, s, t, spp=spp_pass))
            acc = np.zeros((H, W, 3), dtype=np.float64)
            base = view_seed(seed, s, t)
            for k in range(passes):
                img = mi.render(scene, sensor=sensor, seed=(base + 7919 * k) & 0xFFFFFFFF, spp=spp_pass)
                acc += np.asarray(img, dtype=np.float64)[..., :3]
            out[s, t] = np.clip(acc / passes * exposure, 0.0, 1.0)
            if progress is not None:
                n = s * g + t + 1
                progress(f"view {n}/{g * g} ({time.monotonic() - t0:.1f} s)")
    return out


def _batch_seed(seed: int, chunk: int, k: int) -> int:
    """Seed of pass ``k`` of view chunk ``chunk`` (a SeedSequence key disjoint from :func:`view_seed`'s)."""
    return int(np.random.SeedSequence([int(seed), 0xBA7C, int(chunk), int(k)]).generate_state(1)[0])


def _pass_sizes(spp: int, cap: int) -> list[int]:
    """Split ``spp`` into passes of 1 or of a power of two >= 4 samples, each <= ``cap`` (largest first).

    Why: Mitsuba's JIT film sums the samples of one pixel deterministically only when it coalesces them
    (spp per pass a power of two >= 4, as far as measured here) or when there is one sample per pixel; 2 or 7
    samples per pass went through atomic float adds whose order varies between runs (1-ulp differences).
    """
    sizes, left = [], int(spp)
    while left > 0:
        k = 1 << int(np.log2(max(1, min(left, cap))))
        k = 1 if k == 2 else k
        sizes.append(k)
        left -= k
    return sizes


def _render_batched(scene, camera, T, spp, seed, exposure, max_samples_per_pass, progress) -> np.ndarray:
    """All views through ``batch`` sensors: view chunks x sample passes, bounded by ``max_samples_per_pass``."""
    import mitsuba as mi

    g, H, W = camera.grid, camera.height, camera.width
    n = g * g
    per_chunk = int(np.clip(max_samples_per_pass // (H * W), 1, n))
    passes = _pass_sizes(int(spp), max(1, max_samples_per_pass // (per_chunk * H * W)))
    out = np.zeros((g, g, H, W, 3), dtype=np.float32)
    t0 = time.monotonic()
    for c, first in enumerate(range(0, n, per_chunk)):
        idx = list(range(first, min(first + per_chunk, n)))
        d = {
            "type": "batch",
            "film": {"type": "hdrfilm", "width": W * len(idx), "height": H, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": passes[0]},
        }
        for k, i in enumerate(idx):
            sub = view_sensor_dict(camera, T, i // g, i % g, spp=1)
            del sub["sampler"]
            d[f"view_{k:03d}"] = sub
        sensor = mi.load_dict(d)
        acc = np.zeros((H, W * len(idx), 3), dtype=np.float64)
        for p, k_spp in enumerate(passes):
            img = mi.render(scene, sensor=sensor, seed=_batch_seed(seed, c, p), spp=k_spp)
            acc += np.asarray(img, dtype=np.float64)[..., :3] * k_spp
            if progress is not None and len(passes) > 1:
                progress(
                    f"views {idx[0] + 1}-{idx[-1] + 1}/{n}: pass {p + 1}/{len(passes)} ({time.monotonic() - t0:.1f} s)"
                )
        views = (acc / int(spp)).reshape(H, len(idx), W, 3).transpose(1, 0, 2, 3)
        for k, i in enumerate(idx):
            out[i // g, i % g] = np.clip(views[k] * exposure, 0.0, 1.0)
        if progress is not None:
            progress(f"view {idx[-1] + 1}/{n} ({time.monotonic() - t0:.1f} s)")
    return out


def render_lightfield(
    spec: SceneSpec,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    *,
    spp: int = 8,
    seed: int = 0,
    include_glass: bool = True,
    exposure: float = 1.0,
    max_depth: int = 16,
    ground_truth: bool = True,
    stamp_ns: int = 0,
    capture_id: str = "",
    progress: Callable[[str], None] | None = None,
    integrator: str = DEFAULT_INTEGRATOR,
    batch: bool = True,
) -> tuple[LightField, GroundTruth | None]:
    """Render a light field of ``spec`` seen by ``camera`` at ``T_world_cam`` (centre optical frame in the world).

    Returns the :class:`LightField` (views in [0, 1]) and, when ``ground_truth``, the exact per-view
    :class:`GroundTruth` from ray casting pixel centres. Same arguments give identical arrays.
    ``integrator``: "glass" (default: shadow rays pass through glass with Fresnel loss, caustics dropped; see
    ``render/integrator.py``) or "path" (Mitsuba's stock path tracer, caustics included but speckled).
    ``batch``: render views together through Mitsuba ``batch`` sensors (default) or one by one; see
    :func:`render_views`.
    """
    T = _check(camera, T_world_cam, spp)
    if integrator not in INTEGRATORS:
        raise RenderError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    integrator = effective_integrator(integrator)
    variant = select_variant()
    scene, shapes = load_scene_mitsuba(spec, include_glass=include_glass, max_depth=max_depth, integrator=integrator)
    t0 = time.monotonic()
    views = render_views(
        spec, camera, T, spp=spp, seed=seed, exposure=exposure, max_depth=max_depth, progress=progress, scene=scene,
        batch=batch,
    )  # fmt: skip
    seconds = time.monotonic() - t0
    extra = {
        "renderer": "mitsuba",
        "mitsuba_variant": variant,
        "integrator": integrator,
        "max_depth": max_depth,
        "batched_views": bool(batch),
        "spp": int(spp),
        "seed": int(seed),
        "exposure": float(exposure),
        "include_glass": bool(include_glass),
        "scene": spec.name,
        "render_seconds": round(seconds, 3),
    }
    lf = LightField(
        views=views,
        camera=camera,
        T_world_cam=T,
        stamp_ns=int(stamp_ns),
        capture_id=capture_id or f"{spec.name}_seed{seed}",
        extra=extra,
    )
    gt = cast_ground_truth(scene, shapes, spec, camera, T) if ground_truth else None
    return lf, gt
