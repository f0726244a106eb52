"""An analytic light field: a fronto-parallel textured plane at a known depth (exact sub-pixel disparities).

Used by the tests, the camera emulator's default source and the benchmark. Every view is computed from
:meth:`LightFieldCamera.pixel_rays`, so the disparity per view step is exactly
``camera.disparity_per_step(depth_m)``. The texture is a sum of random sinusoids with a bounded spatial
frequency, so it is smooth enough for sub-pixel interpolation and has detail in every direction.
"""

from __future__ import annotations

import numpy as np

from glassloc_ros.lightfield import LightField, LightFieldCamera


def plane_texture(x_m: np.ndarray, y_m: np.ndarray, *, seed: int = 1234, max_cycles_per_m: float = 40.0) -> np.ndarray:
    """(..., 3) float32 RGB in [0.1, 0.9] of the plane at plane coordinates (x, y) (metres)."""
    rng = np.random.default_rng(seed)
    out = np.zeros((*np.shape(x_m), 3), np.float64)
    for c in range(3):
        for _ in range(8):
            f = rng.uniform(0.2, 1.0) * max_cycles_per_m
            ang = rng.uniform(0, np.pi)
            ph = rng.uniform(0, 2 * np.pi)
            out[..., c] += np.cos(2 * np.pi * f * (np.cos(ang) * x_m + np.sin(ang) * y_m) + ph)
    return (0.5 + 0.4 * np.tanh(out / 4.0)).astype(np.float32)


def plane_lightfield(
    camera: LightFieldCamera,
    *,
    depth_m: float,
    T_world_cam: np.ndarray | None = None,
    seed: int = 1234,
    max_cycles_per_px: float = 0.15,
    stamp_ns: int = 0,
) -> LightField:
    """Render the textured plane z = ``depth_m`` (centre optical frame) into every view of ``camera``.

    ``max_cycles_per_px`` bounds the texture's frequency as seen in the centre view (cycles per pixel).
    """
    if not depth_m > 0:
        raise ValueError(f"depth_m must be positive, got {depth_m}")
    f_m = max_cycles_per_px * camera.fx / depth_m  # cycles per metre on the plane
    views = np.empty((camera.grid, camera.grid, camera.height, camera.width, 3), np.float32)
    for s in range(camera.grid):
        for t in range(camera.grid):
            origin, d = camera.pixel_rays(s, t)
            p = origin + depth_m * d
            views[s, t] = plane_texture(p[..., 0], p[..., 1], seed=seed, max_cycles_per_m=f_m)
    return LightField(
        views=views,
        camera=camera,
        T_world_cam=np.eye(4) if T_world_cam is None else T_world_cam,
        stamp_ns=stamp_ns,
        extra={"synthetic": {"kind": "plane", "depth_m": depth_m, "seed": seed}},
    )
