"""Simulator benchmark: disparity accuracy, seconds and memory per light field, render noise on glass vs other.

- disparity_error_px: max |measured - model| shift over views of a rendered Lambertian plane at three depths.
- seconds_per_lightfield_ci: 7x7 views of 128^2, spp 8, scene_a (plus GT ray casting).
- seconds_per_lightfield_full: 7x7 views of 320^2, spp 32 (``--quick``: the centre view timed and scaled by 49).
- peak_rss_mb: peak resident memory of this process.
- noise_glass / noise_other: RMSE of a CI-size centre view (spp 8) against a high-spp reference of the same
  scene, on glass-mask pixels and on the rest.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.render import render_lightfield
from glassloc_sim.render.cli import SIZES, default_viewpoints, look_at
from glassloc_sim.render.measure import estimate_shift
from glassloc_sim.render.pictures import to_srgb8, write_pictures
from glassloc_sim.scenes import LightingSpec, SceneSpec, TableSpec, TraySpec, load_scene

ROOT = Path(__file__).resolve().parents[3]


def _scene() -> SceneSpec:
    for p in (ROOT / "config/scenes/scene_a.yaml", Path.cwd() / "config/scenes/scene_a.yaml"):
        if p.exists():
            return load_scene(p)
    raise FileNotFoundError("config/scenes/scene_a.yaml not found (run from the repository root)")


def _target(spec: SceneSpec) -> np.ndarray:
    c = np.mean([o.pose.position for o in spec.objects], axis=0)
    return c * [1, 1, 0] + [0, 0, 0.03]


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    # 1. Disparity of a textured Lambertian plane vs the camera model.
    plane = SceneSpec(
        "plane", [], table=TableSpec(size_xy=(1.0, 1.0), texture="noise", texture_resolution=1024),
        tray=TraySpec(enabled=False), lighting=LightingSpec(environment=1.0, area_light_radiance=0.0),
    )  # fmt: skip
    cam_d = LightFieldCamera(width=96, height=96, fx=160.0, fy=160.0, cx=47.5, cy=47.5, grid=3, baseline_m=1e-3)
    worst = 0.0
    for Z in (0.3, 0.45, 0.7):
        lf, _ = render_lightfield(plane, cam_d, look_at([0, 0, Z], [0, 0, 0], up=[0, 1, 0]), spp=32, seed=1)
        gray = lf.views.mean(-1)
        Dx, Dy = cam_d.disparity_per_step(Z - 1e-4)
        for s in range(3):
            for t in range(3):
                d = estimate_shift(gray[1, 1], gray[s, t])
                worst = max(worst, float(np.abs(d - [(t - 1) * Dx, (s - 1) * Dy]).max()))
        progress(f"disparity at Z={Z} m: worst error so far {worst:.4f} px")
    spec = _scene()
    T = default_viewpoints(_target(spec))[0]
    # 2. CI-size light field.
    cam_ci, spp_ci = SIZES["ci"]
    t0 = time.monotonic()
    lf, gt = render_lightfield(spec, cam_ci, T, spp=spp_ci, seed=0, progress=progress)
    sec_ci = time.monotonic() - t0
    write_pictures(lf, gt, out_dir, "ci")
    progress(f"CI light field: {sec_ci:.1f} s")
    # 3. Full-size light field.
    cam_full, spp_full = SIZES["full"]
    if quick:
        one = LightFieldCamera(**{**cam_full.to_dict(), "grid": 1})
        t0 = time.monotonic()
        render_lightfield(spec, one, T, spp=spp_full, seed=0)
        sec_full = (time.monotonic() - t0) * cam_full.num_views
    else:
        t0 = time.monotonic()
        lf_full, gt_full = render_lightfield(spec, cam_full, T, spp=spp_full, seed=0, progress=progress)
        sec_full = time.monotonic() - t0
        write_pictures(lf_full, gt_full, out_dir, "full")
    progress(f"full light field: {sec_full:.1f} s")
    # 4. Noise vs a high-spp reference (centre view at CI resolution).
    one_ci = LightFieldCamera(**{**cam_ci.to_dict(), "grid": 1})
    ref_spp = 256 if quick else 1024
    ref, gt1 = render_lightfield(spec, one_ci, T, spp=ref_spp, seed=123)
    test, _ = render_lightfield(spec, one_ci, T, spp=spp_ci, seed=7, ground_truth=False)
    err = (test.views - ref.views)[0, 0]
    m = gt1.glass_mask[0, 0]
    noise_glass = float(np.sqrt((err[m] ** 2).mean())) if m.any() else float("nan")
    noise_other = float(np.sqrt((err[~m] ** 2).mean()))
    cv2.imwrite(str(out_dir / "noise_reference.png"), to_srgb8(ref.views[0, 0]))
    emap = np.clip(np.abs(err).mean(-1) / 0.2, 0, 1)
    cv2.imwrite(
        str(out_dir / "noise_error.png"), cv2.applyColorMap((emap * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "params": {
            "scene": spec.name,
            "ci": {"grid": cam_ci.grid, "size": cam_ci.width, "spp": spp_ci},
            "full": {
                "grid": cam_full.grid,
                "size": cam_full.width,
                "spp": spp_full,
                "extrapolated_from_one_view": quick,
            },
            "noise_reference_spp": ref_spp,
            "disparity_plane_depths_m": [0.3, 0.45, 0.7],
            "disparity_camera": {"grid": 3, "baseline_m": 1e-3, "fx": 160.0},
            "integrator": "mitsuba path (stock)",
        },
        "metrics": {
            "disparity_error_px": worst,
            "seconds_per_lightfield_ci": sec_ci,
            "seconds_per_lightfield_full": sec_full,
            "peak_rss_mb": peak,
            "noise_glass": noise_glass,
            "noise_other": noise_other,
        },
    }
