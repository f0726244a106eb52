"""Benchmark ``glassloc-bench dlv``: speed, memory and accuracy of the Depth Likelihood Volume (GlassLoc eqs. 1-6).

Speed: 7x7 views of 320^2, 100 depth hypotheses, a 0.6 x 0.6 x 0.3 m workspace at 2 mm (and 1 mm, chunked, in the
full run), one and two viewpoints; the fast path against the per-point reference on one small grid.
Accuracy on Lambertian content (exact synthetic light fields of a textured plane): the DLV maximum along each
centre ray within the light-field depth resolution. Accuracy on glass (the simulator's Mitsuba renders with
ray-cast ground truth): transparent-surface depth on the glass mask (RMSE, MAE, delta_1.05), voxel ROC AUC for
"within 1 cm of glass" against "free space >= 2 cm from any surface", and false high-likelihood voxels at
specular highlights before and after reflection suppression. Pictures go to ``out_dir``.
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import rankdata

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
from glassloc_ros.dlv.fusion import ViewProjection, sample_along_rays
from glassloc_ros.dlv.reference import reference_dlv
from glassloc_ros.dlv.suppression import saturated_voxel_mask
from glassloc_ros.dlv.synthetic import Box, LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.lightfield import LightFieldCamera

WORKSPACE = ([-0.3, -0.3, -0.02], [0.3, 0.3, 0.28])
EYES = ([-0.15, 0.08, 0.46], [-0.15, -0.08, 0.46])
TARGET = [0.0, 0.0, 0.03]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def roc_auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """Mann-Whitney ROC AUC (ties count half)."""
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    r = rankdata(np.concatenate([pos, neg]))
    return float((r[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def ray_argmax_depth(volume, grid, lf, z_lo, z_hi, step=0.001) -> np.ndarray:
    """(H, W) depth of the DLV maximum along each centre ray of ``lf`` (NaN where the ray misses the grid)."""
    depths = np.arange(z_lo, z_hi, step)
    s = sample_along_rays(volume, grid, lf.camera, lf.T_world_cam, depths)
    miss = np.all(np.isnan(s), axis=0)
    est = depths[np.nanargmax(np.where(np.isnan(s), -1.0, s), axis=0)]
    est[miss] = np.nan
    return est.reshape(lf.camera.height, lf.camera.width)


def _u8(a: np.ndarray, peak: float | None = None) -> np.ndarray:
    peak = float(np.nanmax(a)) if peak is None else peak
    return np.clip(np.nan_to_num(a) / max(peak, 1e-12) * 255, 0, 255).astype(np.uint8)


def _timing(cam, cfg, progress, quick) -> tuple[dict, dict, list]:
    """Seconds per viewpoint / two viewpoints at 2 mm (and 1 mm), peak RSS, on a textured-plane light field."""
    rng = np.random.default_rng(1234)
    sc = LambertianScene(SolidTexture.random(rng), planes=[Plane((0, 0, 0), (0, 0, 1))])
    out = [render_lambertian(sc, cam, look_at(e, TARGET), capture_id=f"plane{i}") for i, e in enumerate(EYES)]
    lfs, gts = [lf for lf, _ in out], [d for _, d in out]
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    metrics, params = {}, {}
    t = time.perf_counter()
    one = build_dlv(lfs[:1], grid, cfg, progress=progress)
    metrics["seconds_per_viewpoint"] = time.perf_counter() - t
    t = time.perf_counter()
    two = build_dlv(lfs, grid, cfg, progress=progress)
    metrics["seconds_two_viewpoints"] = time.perf_counter() - t
    params["timings_two_viewpoints_2mm"] = {k: round(v, 3) for k, v in two.timings_s.items()}
    if not quick:
        grid1 = WorkspaceGrid.from_box(*WORKSPACE, 0.001)
        t = time.perf_counter()
        fine = build_dlv(lfs, grid1, cfg, progress=progress)
        params["seconds_two_viewpoints_1mm"] = round(time.perf_counter() - t, 3)
        params["timings_two_viewpoints_1mm"] = {k: round(v, 3) for k, v in fine.timings_s.items()}
        del fine
    metrics["peak_rss_mb"] = _rss_mb()
    # Lambertian accuracy: DLV maximum along each centre ray of viewpoint 0 within the depth resolution.
    res_m = cam.depth_resolution(0.5)
    metrics["plane_depth_resolution_m"] = res_m
    for key, result in (("plane_within_resolution_fraction", one), ("plane_within_resolution_fraction_fused", two)):
        est = ray_argmax_depth(result.volume, grid, lfs[0], 0.3, 0.7)
        ok = np.isfinite(gts[0]) & np.isfinite(est)
        metrics[key] = float(np.mean(np.abs(est - gts[0])[ok] < res_m))
    return metrics, params, [lfs, two]


def _speedup(progress) -> tuple[float, dict]:
    cam = LightFieldCamera(width=16, height=16, cx=7.5, cy=7.5, fx=50.0, fy=50.0, grid=3, baseline_m=2e-3)
    sc = LambertianScene(
        SolidTexture.random(np.random.default_rng(1234), wavelength_m=(0.03, 0.08)),
        planes=[Plane((0, 0, 0), (0, 0, 1))],
        boxes=[Box((-0.03, -0.03, 0.0), (0.03, 0.03, 0.04))],
    )
    lfs = [render_lambertian(sc, cam, look_at(e, [0, 0, 0.02]))[0] for e in ([0.02, 0.01, 0.5], [0.2, 0.0, 0.45])]
    grid = WorkspaceGrid.from_box([-0.05, -0.05, -0.01], [0.05, 0.05, 0.06], 0.02)
    cfg = DLVConfig(num_depths=8, suppress_reflections=False, pad_px=3)
    t = time.perf_counter()
    for _ in range(5):
        fast = build_dlv(lfs, grid, cfg)
    t_fast = (time.perf_counter() - t) / 5
    t = time.perf_counter()
    ref = reference_dlv(lfs, fast.hypotheses, grid.voxel_centres().reshape(-1, 3), pad=3)
    t_ref = time.perf_counter() - t
    err = float(np.abs(ref - fast.volume.reshape(-1)).max())
    progress(f"reference {t_ref:.2f} s vs fast {t_fast:.4f} s on {grid.shape}, max |diff| {err:.2e}")
    return t_ref / t_fast, {"reference_grid": list(grid.shape), "reference_max_abs_diff": err}


def _surface_points(meshes, spacing=0.001) -> np.ndarray:
    """Points sampled on the glass meshes' triangles, about ``spacing`` apart."""
    rng = np.random.default_rng(1234)
    pts = []
    for _, _, v, f in meshes:
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        n = np.maximum(1, np.ceil(area / spacing**2 * 2).astype(int))
        idx = np.repeat(np.arange(len(f)), n)
        a, b = rng.random((2, len(idx)))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = tri[idx]
        pts.append(t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0]))
    return np.concatenate(pts)


def _glass(cam, cfg, quick, out_dir, progress) -> tuple[dict, dict]:
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    roots = [Path(os.environ.get("GLASSLOC_ROOT", ".")), Path.cwd(), Path(__file__).resolve().parents[3]]
    found = [r / "config/scenes/scene_a.yaml" for r in roots if (r / "config/scenes/scene_a.yaml").is_file()]
    if not found:
        raise FileNotFoundError("config/scenes/scene_a.yaml not found (set GLASSLOC_ROOT or run from the repo root)")
    spec = load_scene(found[0])
    spp = 8 if quick else 16
    lfs, gts = [], []
    for i, e in enumerate(EYES):
        progress(f"rendering glass viewpoint {i + 1}/2 ({cam.width}x{cam.height}, spp {spp})")
        lf, gt = render_lightfield(spec, cam, look_at(e, TARGET), spp=spp, seed=i, capture_id=f"glass{i}")
        lfs.append(lf)
        gts.append(gt)
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    res = build_dlv(lfs, grid, cfg, progress=progress)
    c = cam.centre
    # Surface depth on the glass mask of viewpoint 0: argmax along each centre ray against the first surface.
    est = ray_argmax_depth(res.volume, grid, lfs[0], 0.25, 0.75)
    gt_depth = gts[0].depth[c, c].astype(np.float64)
    mask = gts[0].glass_mask[c, c] & np.isfinite(est) & np.isfinite(gt_depth)
    err = est[mask] - gt_depth[mask]
    ratio = np.maximum(est[mask] / gt_depth[mask], gt_depth[mask] / est[mask])
    m = {
        "glass_rmse_m": float(np.sqrt(np.mean(err**2))) if mask.any() else float("nan"),
        "glass_mae_m": float(np.mean(np.abs(err))) if mask.any() else float("nan"),
        "glass_delta_1_05": float(np.mean(ratio < 1.05)) if mask.any() else float("nan"),
    }
    # Voxel labels: within 1 cm of glass vs free space >= 2 cm from glass and from the table top (z = 0).
    centres = grid.voxel_centres().reshape(-1, 3)
    tree = cKDTree(_surface_points(gts[0].world_meshes()))
    d_glass = tree.query(centres, distance_upper_bound=0.05)[0].reshape(grid.shape)
    z = grid.voxel_centres()[..., 2]
    seen = res.seen > 0
    pos = seen & (d_glass <= 0.01)
    neg = seen & (d_glass >= 0.02) & (z >= 0.02)
    auc_before = roc_auc(res.volume_before_suppression[pos], res.volume_before_suppression[neg])
    m["voxel_auc"] = roc_auc(res.volume[pos], res.volume[neg])
    views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(lfs, res.hypotheses, strict=True)]
    at_hl = saturated_voxel_mask(grid, views, [lf.centre_view for lf in lfs], saturation_level=cfg.saturation_level)
    high = cfg.high_likelihood_fraction * float(res.volume_before_suppression.max())
    m["highlight_false_voxels_before"] = int(np.sum((res.volume_before_suppression >= high) & neg & at_hl))
    m["highlight_false_voxels_after"] = int(np.sum((res.volume >= high) & neg & at_hl))
    params = {
        "glass_scene": spec.name,
        "glass_spp": spp,
        "glass_pixels": int(mask.sum()),
        "voxel_auc_before_suppression": auc_before,
        "positive_voxels": int(pos.sum()),
        "negative_voxels": int(neg.sum()),
        "saturated_voxels": int(at_hl.sum()),
        "excluded_rays": res.suppression.excluded_rays if res.suppression else 0,
    }
    # Pictures: centre view, depth, and DLV slices before/after suppression (as the paper's figure 5).
    cv2.imwrite(
        str(out_dir / "dlv_glass_centre_view.png"), cv2.cvtColor(_u8(lfs[0].centre_view, 1.0), cv2.COLOR_RGB2BGR)
    )
    peak = float(res.volume_before_suppression.max())
    iy = int(np.clip(round(grid.world_to_index(spec.objects[0].pose.matrix()[:3, 3])[1]), 0, grid.shape[1] - 1))
    for name, vol in (("before", res.volume_before_suppression), ("after", res.volume)):
        cv2.imwrite(str(out_dir / f"dlv_glass_slice_xz_{name}.png"), _u8(vol[:, iy, :].T[::-1], peak))
        cv2.imwrite(str(out_dir / f"dlv_glass_mip_xy_{name}.png"), _u8(vol.max(axis=2).T, peak))
    lo, hi = np.nanpercentile(gt_depth[np.isfinite(gt_depth)], [1, 99])
    depth_pair = np.concatenate([np.clip((gt_depth - lo) / (hi - lo), 0, 1), np.clip((est - lo) / (hi - lo), 0, 1)], 1)
    cv2.imwrite(str(out_dir / "dlv_glass_depth_gt_vs_dlv.png"), _u8(depth_pair, 1.0))
    return m, params


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = LightFieldCamera() if not quick else LightFieldCamera(width=128, height=128, cx=63.5, cy=63.5)
    cfg = DLVConfig()
    metrics, params, (_plane_lfs, plane_two) = _timing(cam, cfg, progress, quick)
    grid = plane_two.grid
    cv2.imwrite(str(out_dir / "dlv_plane_mip_xz.png"), _u8(plane_two.volume.max(axis=1).T[::-1]))
    metrics["speedup_vs_reference"], p = _speedup(progress)
    params.update(p)
    glass_m, glass_p = _glass(cam, cfg, quick, out_dir, progress)
    metrics.update(glass_m)
    params.update(glass_p)
    params.update(
        {
            "camera": cam.to_dict(),
            "views": f"{cam.grid}x{cam.grid} of {cam.width}x{cam.height}",
            "num_depths": cfg.num_depths,
            "workspace_m": WORKSPACE,
            "voxel_size_m": grid.voxel_size_m,
            "grid_shape": list(grid.shape),
            "device": cfg.device,
            "tau": cfg.tau,
            "quick": quick,
        }
    )
    order = [
        "seconds_per_viewpoint",
        "seconds_two_viewpoints",
        "peak_rss_mb",
        "speedup_vs_reference",
        "plane_depth_resolution_m",
        "plane_within_resolution_fraction",
        "plane_within_resolution_fraction_fused",
        "glass_rmse_m",
        "glass_mae_m",
        "glass_delta_1_05",
        "voxel_auc",
        "highlight_false_voxels_before",
        "highlight_false_voxels_after",
    ]
    return {"params": params, "metrics": {k: metrics[k] for k in order}}
