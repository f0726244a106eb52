"""Simulator benchmark: disparity accuracy, seconds and memory per light field, render noise on glass vs other.

- disparity_error_px: max |measured - model| shift over views of a rendered Lambertian plane at three depths.
- seconds_per_lightfield_ci: 7x7 views of 128^2, spp 8, scene_a (plus GT ray casting), default integrator.
- seconds_per_lightfield_full: 7x7 views of 320^2, spp 32, all 49 views rendered and timed (``--quick``: the
  centre view timed and scaled by 49).
- peak_rss_mb: peak resident memory of this process.
- noise_glass / noise_other: RMSE of a CI-size centre view (spp 8) against a high-spp reference of the same
  scene rendered by the same integrator, on glass-mask pixels and on the rest (default integrator).
- cpu_seconds_*: process CPU time (all threads) of the same renders: less sensitive than wall time to other jobs
  on a shared machine (both integrators are timed in the same run, so compare them there).
- *_path: the same for Mitsuba's stock ``path`` integrator; bias_*_vs_path: mean |glass - path| of the two
  converged references (what the simplified transport of ``glass`` changes: caustics, light reflected by glass).
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.render import render_lightfield
from glassloc_sim.render.cli import SIZES, default_viewpoints
from glassloc_sim.render.measure import estimate_shift
from glassloc_sim.render.mitsuba_scene import DEFAULT_INTEGRATOR, INTEGRATORS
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
    cam_ci, spp_ci = SIZES["ci"]
    cam_full, spp_full = SIZES["full"]
    one_ci = LightFieldCamera(**{**cam_ci.to_dict(), "grid": 1})
    sec_ci, sec_full, cpu_ci, cpu_full, noise, refs, tests = {}, {}, {}, {}, {}, {}, {}
    ref_spp = 256 if quick else 1024
    for integ in INTEGRATORS:
        # Warm-up: compile this integrator's kernels for this scene so that timings compare steady states.
        render_lightfield(spec, one_ci, T, spp=1, seed=0, ground_truth=False, integrator=integ)
        # 2. CI-size light field (49 views + GT).
        t0, c0 = time.monotonic(), time.process_time()
        lf, gt = render_lightfield(spec, cam_ci, T, spp=spp_ci, seed=0, progress=progress, integrator=integ)
        sec_ci[integ], cpu_ci[integ] = time.monotonic() - t0, time.process_time() - c0
        write_pictures(lf, gt, out_dir, f"ci_{integ}")
        progress(f"[{integ}] CI light field: {sec_ci[integ]:.1f} s")
        # 3. Full-size light field: all 49 views measured (``--quick``: the centre view timed and scaled by 49).
        if quick:
            one = LightFieldCamera(**{**cam_full.to_dict(), "grid": 1})
            t0, c0 = time.monotonic(), time.process_time()
            render_lightfield(spec, one, T, spp=spp_full, seed=0, integrator=integ)
            sec_full[integ] = (time.monotonic() - t0) * cam_full.num_views
            cpu_full[integ] = (time.process_time() - c0) * cam_full.num_views
        else:
            t0, c0 = time.monotonic(), time.process_time()
            lf_full, gt_full = render_lightfield(
                spec, cam_full, T, spp=spp_full, seed=0, progress=progress, integrator=integ
            )
            sec_full[integ], cpu_full[integ] = time.monotonic() - t0, time.process_time() - c0
            write_pictures(lf_full, gt_full, out_dir, f"full_{integ}")
            del lf_full, gt_full
        progress(f"[{integ}] full light field: {sec_full[integ]:.1f} s")
        # 4. Noise: a CI-size centre view at spp 8 vs this integrator's own high-spp reference.
        ref, gt1 = render_lightfield(spec, one_ci, T, spp=ref_spp, seed=123, integrator=integ)
        test, _ = render_lightfield(spec, one_ci, T, spp=spp_ci, seed=7, ground_truth=False, integrator=integ)
        refs[integ], tests[integ] = ref.views[0, 0], test.views[0, 0]
        err = tests[integ] - refs[integ]
        m = gt1.glass_mask[0, 0]
        noise[integ] = (
            float(np.sqrt((err[m] ** 2).mean())) if m.any() else float("nan"),
            float(np.sqrt((err[~m] ** 2).mean())),
        )
        progress(f"[{integ}] noise glass {noise[integ][0]:.4f}, other {noise[integ][1]:.4f}")
    # Bias of the simplified transport: converged glass vs converged path (caustics, glass reflections dropped).
    diff = np.abs(refs["glass"] - refs["path"]).mean(-1)
    bias = (float(diff[m].mean()) if m.any() else float("nan"), float(diff[~m].mean()))
    _comparison_png(out_dir / "integrators.png", refs, tests, diff)
    cv2.imwrite(str(out_dir / "noise_reference.png"), to_srgb8(refs[DEFAULT_INTEGRATOR]))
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
            "integrator": DEFAULT_INTEGRATOR,
            "integrators_compared": list(INTEGRATORS),
        },
        "metrics": {
            "disparity_error_px": worst,
            "seconds_per_lightfield_ci": sec_ci[DEFAULT_INTEGRATOR],
            "seconds_per_lightfield_full": sec_full[DEFAULT_INTEGRATOR],
            "peak_rss_mb": peak,
            "noise_glass": noise[DEFAULT_INTEGRATOR][0],
            "noise_other": noise[DEFAULT_INTEGRATOR][1],
            "seconds_per_lightfield_ci_path": sec_ci["path"],
            "seconds_per_lightfield_full_path": sec_full["path"],
            "noise_glass_path": noise["path"][0],
            "noise_other_path": noise["path"][1],
            "cpu_seconds_per_lightfield_ci": cpu_ci[DEFAULT_INTEGRATOR],
            "cpu_seconds_per_lightfield_ci_path": cpu_ci["path"],
            "cpu_seconds_per_lightfield_full": cpu_full[DEFAULT_INTEGRATOR],
            "cpu_seconds_per_lightfield_full_path": cpu_full["path"],
            "bias_glass_vs_path": bias[0],
            "bias_other_vs_path": bias[1],
        },
    }


def _comparison_png(path: Path, refs: dict, tests: dict, diff: np.ndarray) -> None:
    """Rows = integrators: reference | spp-8 view | |error| (x5); last row: |glass - path| of the references."""

    def label(img: np.ndarray, text: str) -> np.ndarray:
        img = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
        cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        return img

    def heat(x: np.ndarray, full: float) -> np.ndarray:
        return cv2.applyColorMap((np.clip(x / full, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)

    rows = []
    for integ in INTEGRATORS:
        err = np.abs(tests[integ] - refs[integ]).mean(-1)
        rows.append(
            np.concatenate(
                [
                    label(to_srgb8(refs[integ]), f"{integ}: reference"),
                    label(to_srgb8(tests[integ]), f"{integ}: spp 8"),
                    label(heat(err, 0.2), "|error|, white = 0.2"),
                ],
                1,
            )
        )
    blank = np.zeros_like(rows[0][:, : rows[0].shape[1] // 3])
    rows.append(np.concatenate([label(heat(diff, 0.2), "|glass - path| refs"), blank, blank], 1))
    if not cv2.imwrite(str(path), np.concatenate(rows, 0)):
        raise OSError(f"could not write {path}")
