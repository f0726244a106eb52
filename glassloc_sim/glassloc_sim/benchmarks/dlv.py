"""Benchmark ``glassloc-bench dlv``: speed, memory and accuracy of the Depth Likelihood Volume (GlassLoc eqs. 1-6).

Speed: 7x7 views of 320^2, 100 depth hypotheses, a 0.6 x 0.6 x 0.3 m workspace at 2 mm (and 1 mm, chunked, in the
full run), one and two viewpoints; the fast path against the per-point reference on one small grid.
Accuracy on Lambertian content: the DLV maximum along each centre ray within the light-field depth resolution, on
the simulator's Mitsuba renders of scene_a without its glass (textured table and tray box; the headline keys) and
on exact synthetic light fields of a textured plane (params). Accuracy on glass (the simulator's Mitsuba renders with
ray-cast ground truth): transparent-surface depth on the glass mask (RMSE, MAE, delta_1.05), voxel ROC AUC for
"within 1 cm of glass" against "free space >= 2 cm from any surface", and false high-likelihood voxels at
specular highlights before and after reflection suppression. Pictures go to ``out_dir``.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv, fuse_cost_volumes
from glassloc_ros.dlv import evaluation as ev
from glassloc_ros.dlv.evaluation import ArgmaxLanding, depth_errors, ray_argmax_depth, roc_auc, voxel_labels
from glassloc_ros.dlv.fusion import ViewProjection, project_points
from glassloc_ros.dlv.pictures import height_slices, to_u8, vertical_slice
from glassloc_ros.dlv.reference import reference_dlv
from glassloc_ros.dlv.suppression import high_likelihood_threshold, saturated_voxel_mask
from glassloc_ros.dlv.synthetic import Box, LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.grasp_data.viewpoints import RING, THREE, WIDE
from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world as viewpoint_poses_world

WORKSPACE = ([-0.3, -0.3, -0.02], [0.3, 0.3, 0.28])
EYES = ([-0.15, 0.08, 0.46], [-0.15, -0.08, 0.46])
TARGET = [0.0, 0.0, 0.03]
# The headline numbers use the per-ray distribution (measured better on glass and when fusing, docs/dlv.md);
# eq. 3 as printed (the core's default) is re-fused from the same ray differences and reported in params.
NORMALISATION, ALT_NORM = "ray_distribution", "eq3"
# Cost aggregation of the headline (an option, docs/dlv.md): each depth slice of the cost averaged over 3 x 3 px.
# Eq. 3 "as printed" and the crude sweep stay without it; the no-window headline is in params.
COST_WINDOW = 3
# Each ray normalised over its hypotheses inside the workspace, which the cost kernel then alone computes (an
# option, docs/dlv.md). The viewpoint's whole range (the core's default) is timed and scored
# beside it in params (``*_ray_range_viewpoint``); eq. 3 "as printed" and the crude sweep use that whole range.
RAY_RANGE = "workspace"
# "High likelihood" (suppression's candidates and the highlight keys): half the 99.99th percentile of the seen
# voxels instead of half the max, which is one voxel, an artifact at the workspace's top face (docs/dlv.md).
# Both references are reported in params (``highlights``).
HIGH_LIKELIHOOD_QUANTILE = 0.9999
WARM_RUNS = 5  # timed builds after the first (median reported)
# The default shift tolerance (1e-3) against tighter ones: speed and, on glass, accuracy.
TOLERANCE_SWEEP = (1e-6, 1e-4)
# A second viewpoint about 39 deg from the first instead of 20 deg (docs/dlv.md: a wider spread helps on glass).
WIDE_EYE = [-0.15, -0.24, 0.46]
GLASS_DEPTH_RANGE = (0.25, 0.75)  # metres along the centre axis searched for the argmax on glass rays


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _u8(a: np.ndarray, peak: float | None = None) -> np.ndarray:
    return to_u8(a, peak)


def _timed(fn):
    """(result, wall seconds, process CPU seconds) of ``fn()``: CPU time shows contention on a shared machine."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _warm(fn):
    """(last result, median wall, its CPU, all walls in run order) of ``WARM_RUNS`` timed calls of ``fn``; only one
    result is held at a time (peak RSS)."""
    out, runs = None, []
    for _ in range(WARM_RUNS):
        out = None
        out, wall, cpu = _timed(fn)
        runs.append((wall, cpu))
    wall, cpu = sorted(runs)[WARM_RUNS // 2]
    return out, wall, cpu, [round(w, 3) for w, _ in runs]


def _saturated_pixels(lfs, cfg) -> list[int]:
    """Saturated centre-view pixels per light field (the highlights reflection suppression looks at)."""
    return [int((lf.centre_view.max(-1) >= cfg.saturation_level).sum()) for lf in lfs]


def _squares_fraction(costs) -> list[float]:
    """Per cost volume, the fraction of pixels whose sums of T^2 were kept for eq. 4 (``CostVolume.Q_region``)."""
    return [1.0 if cv.Q_region is None else round(float(cv.Q_region.mean()), 4) for cv in costs]


def _highlights(res, neg, at_hl, cfg, grid) -> dict:
    """False high-likelihood voxels at highlights before / after suppression at the "high likelihood" threshold
    of ``cfg`` (the one its suppression's candidates use), and where the volume's max lies."""
    before = res.volume_before_suppression
    q = cfg.high_likelihood_quantile
    high = high_likelihood_threshold(before, res.seen, cfg.high_likelihood_fraction, q)
    peak = np.unravel_index(int(before.argmax()), before.shape)
    return {
        "reference": "max" if q >= 1 else f"quantile {q:g} of the seen voxels",
        "threshold": round(high, 5),
        "max": round(float(before.max()), 5),
        "max_at_world_m": [round(float(x), 3) for x in grid.index_to_world(np.array(peak, dtype=np.float64))],
        "candidates": res.suppression.candidates if res.suppression else 0,
        "excluded_rays": res.suppression.excluded_rays if res.suppression else 0,
        "false_voxels_before": int(np.sum((before >= high) & neg & at_hl)),
        "false_voxels_after": int(np.sum((res.volume >= high) & neg & at_hl)),
    }


def _hypotheses_used(costs) -> list[float]:
    """Per cost volume, the mean share of its hypotheses inside each pixel's ray range (1: the whole range)."""
    return [round(cv.hypotheses_used, 4) for cv in costs]


def textured_pixels(grey: np.ndarray, noise: float) -> np.ndarray:
    """(H, W) bool: the 5 x 5 standard deviation of a grey image is at least sqrt(2) x the render ``noise``, i.e.
    the texture's own contrast is at least the noise (sd^2 = texture^2 + noise^2)."""
    grey = grey.astype(np.float32)
    mean = cv2.blur(grey, (5, 5))
    return np.sqrt(np.maximum(cv2.blur(grey * grey, (5, 5)) - mean * mean, 0.0)) >= np.sqrt(2.0) * noise


def _seen_by(lf, points_world: np.ndarray) -> np.ndarray:
    """(P,) bool: world points that project inside ``lf``'s centre image and lie in front of it."""
    T_cw = np.linalg.inv(lf.T_world_cam)
    pc = points_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = np.where(pc[:, 2] > 1e-6, pc[:, 2], np.nan)
    u = lf.camera.fx * pc[:, 0] / z + lf.camera.cx
    v = lf.camera.fy * pc[:, 1] / z + lf.camera.cy
    return (u >= 0) & (u <= lf.camera.width - 1) & (v >= 0) & (v <= lf.camera.height - 1)


def _seen_by_both(lfs, depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of ``lfs[0]`` with a finite true ``depth`` whose surface point ``lfs[1]`` also sees."""
    _, dirs = lfs[0].camera.pixel_rays()
    p_world = (dirs.reshape(-1, 3) * depth.reshape(-1, 1)) @ lfs[0].T_world_cam[:3, :3].T + lfs[0].T_world_cam[:3, 3]
    return (_seen_by(lfs[1], p_world) & np.isfinite(depth.reshape(-1))).reshape(depth.shape)


def _within_resolution(volume, grid, lf, depth: np.ndarray, region: np.ndarray, res_m: float) -> float:
    """Fraction of ``region`` (finite true depth and estimate) whose DLV argmax along ``lf``'s centre ray lies
    within ``res_m`` of ``depth`` (the Lambertian criterion)."""
    est = ray_argmax_depth(volume, grid, lf.camera, lf.T_world_cam, 0.3, 0.7)
    ok = region & np.isfinite(depth) & np.isfinite(est)
    return float(np.mean(np.abs(est - depth)[ok] < res_m))


def _timing(cam, cfg, progress, quick) -> tuple[dict, dict, list]:
    """Seconds per viewpoint / two viewpoints at 2 mm (and 1 mm), peak RSS, on a textured-plane light field.

    The Lambertian accuracy uses the same builds: the DLV maximum along each centre ray of viewpoint 0 within the
    depth resolution. The fused fraction is taken on the pixels whose surface point viewpoint 1 also sees (the
    region where fusing two viewpoints is claimed to help); the all-pixel numbers and the "mean" fusion option
    go to params.
    """
    rng = np.random.default_rng(1234)
    sc = LambertianScene(SolidTexture.random(rng), planes=[Plane((0, 0, 0), (0, 0, 1))])
    out = [render_lambertian(sc, cam, look_at(e, TARGET), capture_id=f"plane{i}") for i, e in enumerate(EYES)]
    lfs, gts = [lf for lf, _ in out], [d for _, d in out]
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    metrics, params = {}, {}
    # The first build of a process also loads the compiled kernels and touches fresh memory; a running dlv_builder
    # pays that once. The headline is the median of WARM_RUNS builds after it (this VM's timings vary by +-15 %).
    _, first_wall, first_cpu = _timed(lambda: build_dlv(lfs[:1], grid, cfg, progress=progress))
    params["first_build_seconds_per_viewpoint"] = round(first_wall, 3)
    params["first_build_cpu_seconds_per_viewpoint"] = round(first_cpu, 2)

    one, metrics["seconds_per_viewpoint"], cpu1, walls1 = _warm(lambda: build_dlv(lfs[:1], grid, cfg))
    two, metrics["seconds_two_viewpoints"], cpu2, walls2 = _warm(
        lambda: build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    )
    params["warm_runs"] = WARM_RUNS
    # The timed plane has no saturated pixel, so eq. 4 reads no T^2 and the cost stage keeps none (the glass
    # scene's highlights do need some: its params give that fraction and the build's seconds).
    params["timing_saturated_centre_pixels"] = _saturated_pixels(lfs, cfg)
    params["timing_squares_pixel_fraction"] = _squares_fraction(two.cost_volumes)
    params["timing_shift_nodes_per_viewpoint"] = [int(cv.shift_nodes.sum()) for cv in two.cost_volumes]
    vcfg = dataclasses.replace(cfg, ray_range="viewpoint")
    _, wall_v, cpu_v, walls_v = _warm(lambda: build_dlv(lfs[:1], grid, vcfg))
    params["seconds_per_viewpoint_ray_range_viewpoint"] = round(wall_v, 3)
    params["seconds_per_viewpoint_ray_range_viewpoint_runs"] = walls_v
    params["cpu_seconds_per_viewpoint_ray_range_viewpoint"] = round(cpu_v, 2)
    params["timing_hypotheses_used"] = _hypotheses_used(two.cost_volumes)
    params["seconds_per_viewpoint_runs"] = walls1
    params["seconds_two_viewpoints_runs"] = walls2
    params["cpu_seconds_per_viewpoint"] = round(cpu1, 2)
    params["cpu_seconds_two_viewpoints"] = round(cpu2, 2)
    by_tol = {}
    for tol in TOLERANCE_SWEEP:
        tcfg = dataclasses.replace(cfg, shift_tolerance=tol)
        by_tol[f"{tol:g}"] = round(_warm(lambda c=tcfg: build_dlv(lfs[:1], grid, c))[1], 3)
    params["seconds_per_viewpoint_by_shift_tolerance"] = {
        f"{cfg.shift_tolerance:g}": round(metrics["seconds_per_viewpoint"], 3),
        **by_tol,
    }
    params["timings_one_viewpoint_2mm"] = {k: round(v, 3) for k, v in one.timings_s.items()}
    params["timings_two_viewpoints_2mm"] = {k: round(v, 3) for k, v in two.timings_s.items()}
    params["load_average_1min"] = os.getloadavg()[0]
    if not quick:
        grid1 = WorkspaceGrid.from_box(*WORKSPACE, 0.001)
        fine, wall, cpu = _timed(lambda: build_dlv(lfs, grid1, cfg, progress=progress))
        params["seconds_two_viewpoints_1mm"] = round(wall, 3)
        params["cpu_seconds_two_viewpoints_1mm"] = round(cpu, 2)
        params["grid_shape_1mm"] = list(grid1.shape)
        params["timings_two_viewpoints_1mm"] = {k: round(v, 3) for k, v in fine.timings_s.items()}
        del fine
    # The options re-fuse the same ray differences.
    mean = fuse_cost_volumes(two.cost_volumes, lfs, grid, dataclasses.replace(cfg, fusion="mean"))
    alt = fuse_cost_volumes(two.cost_volumes, lfs, grid, dataclasses.replace(cfg, normalisation=ALT_NORM))
    two.cost_volumes = []
    metrics["peak_rss_mb"] = _rss_mb()
    res_m = cam.depth_resolution(0.5)
    metrics["plane_depth_resolution_m"] = res_m
    both = _seen_by_both(lfs, gts[0])  # pixels of viewpoint 0 whose true surface point viewpoint 1 also sees

    def fraction(volume, region):
        return _within_resolution(volume, grid, lfs[0], gts[0], region, res_m)

    everywhere = np.ones_like(both)
    # The exact synthetic plane (band-limited texture, no noise); the headline keys come from the simulator's
    # renders (_plane_simulator).
    params["plane_exact_renderer_within_resolution_fraction"] = fraction(one.volume, everywhere)
    params["plane_exact_renderer_within_resolution_fraction_fused"] = fraction(two.volume, both)
    params["plane_fused_region_pixels"] = int(both.sum())
    params["plane_single_fraction_on_fused_region"] = fraction(one.volume, both)
    params["plane_fused_fraction_all_pixels"] = fraction(two.volume, everywhere)
    params["plane_fused_mean_fraction_on_fused_region"] = fraction(mean.volume, both)
    params["plane_fused_mean_fraction_all_pixels"] = fraction(mean.volume, everywhere)
    params[f"plane_fused_{ALT_NORM}_fraction_on_fused_region"] = fraction(alt.volume, both)
    return metrics, params, [lfs, two]


def _plane_simulator(cam, cfg, quick, out_dir, progress) -> tuple[dict, dict]:
    """The Lambertian accuracy on the simulator's Mitsuba light fields: scene_a without its glass (the textured wood
    table, a plane, and the tray, a box, both of known pose), from the benchmark's two viewpoints.

    "Textured pixels": the 5 x 5 standard deviation of viewpoint 0's grey centre view is at least sqrt(2) times the
    render noise, i.e. the texture's own contrast is at least the noise (sd^2 = texture^2 + noise^2). The noise is
    measured: the same viewpoint rendered with another seed, std of the difference / sqrt(2).
    """
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    spec = load_scene(_scene_a_path())
    spp = 8 if quick else 16
    lfs, gts = [], []
    for i, e in enumerate(EYES):
        progress(f"rendering the glass-free scene from viewpoint {i + 1}/2 ({cam.width}x{cam.height}, spp {spp})")
        lf, gt = render_lightfield(spec, cam, look_at(e, TARGET), spp=spp, seed=i, capture_id=f"table{i}",
                                   include_glass=False)  # fmt: skip
        lfs.append(lf)
        gts.append(gt)
    again, _ = render_lightfield(spec, cam, look_at(EYES[0], TARGET), spp=spp, seed=100, include_glass=False,
                                 ground_truth=False)  # fmt: skip
    grey = lfs[0].centre_view.mean(axis=-1).astype(np.float32)
    noise = float(np.std(grey - again.centre_view.mean(axis=-1)) / np.sqrt(2.0))
    textured = textured_pixels(grey, noise)
    c = cam.centre
    depth = gts[0].depth[c, c].astype(np.float64)
    both = _seen_by_both(lfs, depth)
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    res_m = cam.depth_resolution(0.5)

    def fraction(volume, region):
        return round(_within_resolution(volume, grid, lfs[0], depth, region, res_m), 4)

    out = {"spp": spp, "render_noise": round(noise, 4), "textured_pixel_fraction": round(float(textured.mean()), 4)}
    metrics = {}
    # One set of ray differences per ray range, re-fused under the variants; eq. 3 (ALT_NORM) over the whole range.
    costs = {r: build_dlv(lfs, grid, dataclasses.replace(cfg, ray_range=r), keep_cost_volumes=True).cost_volumes
             for r in dict.fromkeys((cfg.ray_range, "viewpoint"))}  # fmt: skip
    variants = [(cfg.normalisation, cfg.cost_window_px, cfg.ray_range), (cfg.normalisation, 1, cfg.ray_range),
                (cfg.normalisation, cfg.cost_window_px, "viewpoint"), (cfg.normalisation, 1, "viewpoint"),
                (ALT_NORM, 1, "viewpoint"), (ALT_NORM, cfg.cost_window_px, "viewpoint")]  # fmt: skip
    for norm, window, ray_range in dict.fromkeys(variants):
        ncfg = dataclasses.replace(cfg, normalisation=norm, cost_window_px=window)
        two = fuse_cost_volumes(costs[ray_range], lfs, grid, ncfg)
        one = fuse_cost_volumes(costs[ray_range][:1], lfs[:1], grid, ncfg)
        row = {
            "single_textured": fraction(one.volume, textured),
            "fused_textured": fraction(two.volume, textured & both),
            "single_all_pixels": fraction(one.volume, np.ones_like(both)),
            "fused_all_pixels": fraction(two.volume, both),
        }
        key = f"{norm}_window_{window}" + ("" if ray_range == cfg.ray_range else f"_ray_range_{ray_range}")
        out[key] = row
        progress(f"plane and box on the simulator's renders, {norm}, cost window {window}, {ray_range}: {row}")
        if (norm, window, ray_range) == variants[0]:
            metrics["plane_within_resolution_fraction"] = row["single_textured"]
            metrics["plane_within_resolution_fraction_fused"] = row["fused_textured"]
        del two, one
    del costs
    cv2.imwrite(str(out_dir / "dlv_plane_simulator_textured.png"),
                np.concatenate([_u8(grey, 1.0), (textured * 255).astype(np.uint8)], axis=1))  # fmt: skip
    return metrics, {"plane_simulator": out}


def _scene_a_path() -> Path:
    roots = [Path(os.environ.get("GLASSLOC_ROOT", ".")), Path.cwd(), Path(__file__).resolve().parents[3]]
    found = [r / "config/scenes/scene_a.yaml" for r in roots if (r / "config/scenes/scene_a.yaml").is_file()]
    if not found:
        raise FileNotFoundError("config/scenes/scene_a.yaml not found (set GLASSLOC_ROOT or run from the repo root)")
    return found[0]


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
    # The default shift tolerance interpolates; with a float-level one the fast path equals the reference.
    tight = build_dlv(lfs, grid, dataclasses.replace(cfg, shift_tolerance=1e-7))
    err_tight = float(np.abs(ref - tight.volume.reshape(-1)).max())
    progress(
        f"reference {t_ref:.2f} s vs fast {t_fast:.4f} s on {grid.shape}, max |diff| {err:.2e} "
        f"(shift tolerance 1e-7: {err_tight:.2e}; values up to {float(np.abs(ref).max()):.3g})"
    )
    return t_ref / t_fast, {
        "reference_grid": list(grid.shape),
        "reference_max_abs_diff": err,
        "reference_max_abs_diff_shift_tolerance_1e-7": err_tight,
        "reference_max_value": float(np.abs(ref).max()),
    }


def opaque_boxes(spec) -> list:
    """The scene's opaque solids other than the table, as world axis-aligned boxes (the tray)."""
    tray = spec.tray
    boxes = []
    if tray.enabled:
        c = np.asarray(tray.pose.position, dtype=np.float64)
        half = 0.5 * np.asarray(tray.size[:2], dtype=np.float64)
        boxes.append(((c[0] - half[0], c[1] - half[1], c[2]), (c[0] + half[0], c[1] + half[1], c[2] + tray.size[2])))
    return boxes


def scene_voxel_labels(grid, gts, spec):
    """The benchmark's voxel classes for a rendered scene spec: its glass meshes, the table, the tray as a box."""
    return voxel_labels(grid, np.ones(grid.shape, np.uint8), gts[0].world_meshes(), opaque_boxes=opaque_boxes(spec))


# BGR colours of the argmax landing picture: near glass, near glass and opaque, near opaque, in free space.
LANDING_COLOURS = {ev.LANDING_GLASS: (60, 200, 60), ev.LANDING_BOTH: (200, 200, 0), ev.LANDING_OPAQUE: (230, 90, 30),
                   ev.LANDING_ELSEWHERE: (40, 40, 230)}  # fmt: skip
LANDING_NAMES = {ev.LANDING_GLASS: "near glass", ev.LANDING_BOTH: "near glass and table/tray",
                 ev.LANDING_OPAQUE: "near table/tray only", ev.LANDING_ELSEWHERE: "free space (>1 cm)"}  # fmt: skip


def landing_picture(centre_view: np.ndarray, panels: dict[str, np.ndarray]) -> np.ndarray:
    """BGR image: per panel (title -> (H, W) ``LANDING_*`` classes) the glass rays coloured by where their argmax
    lies, over the dimmed grey centre view, with a legend row."""
    grey = (0.35 * _u8(centre_view.mean(axis=-1), 1.0)).astype(np.uint8)
    tiles = []
    for title, classes in panels.items():
        img = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
        for cls, colour in LANDING_COLOURS.items():
            img[classes == cls] = colour
        head = np.zeros((22, img.shape[1], 3), np.uint8)
        cv2.putText(head, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(np.pad(np.concatenate([head, img]), ((0, 0), (2, 2), (0, 0))))
    row = np.concatenate(tiles, axis=1)
    lines, x = [np.zeros((20, row.shape[1], 3), np.uint8)], 4
    for cls, name in LANDING_NAMES.items():  # legend entries, wrapped onto new rows when the picture is narrow
        step = 24 + 7 * len(name)
        if x > 4 and x + step > row.shape[1]:
            lines.append(np.zeros_like(lines[0]))
            x = 4
        cv2.rectangle(lines[-1], (x, 5), (x + 12, 17), LANDING_COLOURS[cls], -1)
        cv2.putText(lines[-1], name, (x + 16, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        x += step
    return np.concatenate([row, *lines])


def _landing_table(estimates: dict, lf0, gt0, spec, seed: int = 0, picture: Path | None = None) -> dict:
    """Where the argmax of each glass ray lies in 3D, for each estimate, beside three reference readouts.

    References: the ground-truth first surface (a perfect transparent-surface depth), the ground-truth first opaque
    surface (a perfect depth of what the pixel shows through the glass) and a uniformly random depth in the search
    range (chance). "The maximum on the background behind the glass" is ``argmax_near_opaque`` (within
    1 cm of the table or tray, not of glass) and, looser, ``argmax_nearer_opaque_than_glass``.
    """
    c = lf0.camera.centre
    mask = gt0.glass_mask[c, c]
    rng = np.random.default_rng(seed)
    refs = {
        "ground_truth_first_surface": gt0.depth[c, c].astype(np.float64),
        "ground_truth_background": gt0.depth_opaque[c, c].astype(np.float64),
        "random_depth": rng.uniform(GLASS_DEPTH_RANGE[0], GLASS_DEPTH_RANGE[1], mask.shape),
    }
    meshes, boxes = gt0.world_meshes(), opaque_boxes(spec)

    def landing(est: np.ndarray, on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ev.landing_classes(est, lf0.camera, lf0.T_world_cam, on, meshes, opaque_boxes=boxes)

    def fractions(classes_nearer: tuple[np.ndarray, np.ndarray]) -> dict:
        r = ArgmaxLanding.from_classes(*classes_nearer).as_dict()
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}

    out, maps = {}, {}
    for name, est in {**estimates, **refs}.items():
        maps[name] = landing(est, mask)
        out[name] = fractions(maps[name])
    if picture is not None:
        titles = {"dlv_two_viewpoints": "DLV 2 views", "dlv_two_viewpoints_wide_spread": "DLV wide spread",
                  "crude_plane_sweep_one_viewpoint": "crude sweep"}  # fmt: skip
        panels = {title: maps[k][0] for k, title in titles.items() if k in maps}
        cv2.imwrite(str(picture), landing_picture(lf0.centre_view, panels))
    if "dlv_two_viewpoints" in estimates:  # the same readout on the opaque pixels: what 1 cm means at this resolution
        opaque_px = ~mask & np.isfinite(gt0.depth[c, c])
        out["dlv_two_viewpoints_on_opaque_pixels"] = fractions(landing(estimates["dlv_two_viewpoints"], opaque_px))
        est = estimates["dlv_two_viewpoints"]

        def quartiles(x: np.ndarray) -> list[float]:
            x = x[np.isfinite(x)]
            return [round(float(v), 4) for v in np.quantile(x, [0.25, 0.5, 0.75])] if len(x) else []

        out["dlv_two_viewpoints_depth_error_m_quantiles_25_50_75"] = {
            "glass_rays_minus_first_surface": quartiles((est - gt0.depth[c, c])[mask]),
            "glass_rays_minus_background": quartiles((est - gt0.depth_opaque[c, c])[mask]),
            "opaque_pixels": quartiles((est - gt0.depth[c, c])[opaque_px]),
        }
    sep = (gt0.depth_opaque[c, c] - gt0.depth[c, c]).astype(np.float64)[mask]
    sep = sep[np.isfinite(sep)]
    out["first_surface_to_background_m_quantiles_10_50_90"] = (
        [round(float(q), 4) for q in np.quantile(sep, [0.1, 0.5, 0.9])] if len(sep) else []
    )
    return out


def _glass_ray_voxels(grid, lf, gt, hyp) -> np.ndarray:
    """Voxels whose nearest centre pixel of ``lf`` is on its glass mask (the crude baseline's "glass pixels")."""
    c = lf.camera.centre
    pts = torch.as_tensor(grid.voxel_centres().reshape(-1, 3), dtype=torch.float32)
    u, v, _, valid = project_points(ViewProjection(lf.camera, lf.T_world_cam, hyp), pts)
    ui = u.round().long().clamp(0, lf.camera.width - 1)
    vi = v.round().long().clamp(0, lf.camera.height - 1)
    return (valid & torch.as_tensor(gt.glass_mask[c, c])[vi, ui]).numpy().reshape(grid.shape)


def _glass_scores(res, labels, lf0, gt0, glass_rays) -> dict:
    """AUCs (all voxels; voxels on glass rays of viewpoint 0) and glass-mask depth errors of one build."""
    c = lf0.camera.centre
    seen = res.seen > 0
    pos, neg = labels.positive & seen, labels.negative & seen
    est = ray_argmax_depth(res.volume, res.grid, lf0.camera, lf0.T_world_cam, *GLASS_DEPTH_RANGE)
    gt_depth = gt0.depth[c, c].astype(np.float64)
    err = depth_errors(est, gt_depth, gt0.glass_mask[c, c])
    opaque = gt0.depth_opaque[c, c].astype(np.float64)
    ok = gt0.glass_mask[c, c] & np.isfinite(est) & np.isfinite(opaque)
    return {
        "voxel_auc": roc_auc(res.volume[pos], res.volume[neg]),
        "voxel_auc_glass_rays": roc_auc(res.volume[pos & glass_rays], res.volume[neg & glass_rays]),
        **err,
        "argmax_nearer_background": float(np.mean(np.abs(est - opaque)[ok] < np.abs(est - gt_depth)[ok])),
        "est": est,
    }


def _glass(cam, cfg, quick, out_dir, progress) -> tuple[dict, dict]:
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    spec = load_scene(_scene_a_path())
    spp = 8 if quick else 16
    lfs, gts = [], []
    for i, e in enumerate(EYES):
        progress(f"rendering glass viewpoint {i + 1}/2 ({cam.width}x{cam.height}, spp {spp})")
        lf, gt = render_lightfield(spec, cam, look_at(e, TARGET), spp=spp, seed=i, capture_id=f"glass{i}")
        lfs.append(lf)
        gts.append(gt)
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    progress("labelling voxels (within 1 cm of glass / free space >= 2 cm from every surface)")
    labels = scene_voxel_labels(grid, gts, spec)
    res = build_dlv(lfs, grid, cfg, keep_cost_volumes=True, progress=progress)
    cvs = res.cost_volumes
    squares_fraction = _squares_fraction(cvs)  # the pixels whose sums of T^2 the build kept for eq. 4
    glass_timings = {k: round(v, 3) for k, v in res.timings_s.items()}
    # One glass viewpoint, timed like the plane's (median of warm builds): render noise makes these light fields
    # need more Chebyshev nodes than the synthetic plane, so this is the realistic per-viewpoint cost.
    _, glass_wall, _, glass_walls = _warm(lambda: build_dlv(lfs[:1], grid, cfg))
    glass_nodes = [int(cv.shift_nodes.sum()) for cv in cvs]
    glass_rays = _glass_ray_voxels(grid, lfs[0], gts[0], res.hypotheses[0])
    ours = _glass_scores(res, labels, lfs[0], gts[0], glass_rays)
    single = _glass_scores(fuse_cost_volumes(cvs[:1], lfs[:1], grid, cfg), labels, lfs[0], gts[0], glass_rays)
    # The viewpoint's whole ray range (the core's default): the headline's options on it, and eq. 3 as printed.
    vcfg = dataclasses.replace(cfg, ray_range="viewpoint")
    seen = res.seen > 0
    pos, neg = labels.positive & seen, labels.negative & seen
    views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(lfs, res.hypotheses, strict=True)]
    at_hl = saturated_voxel_mask(grid, views, [lf.centre_view for lf in lfs], saturation_level=cfg.saturation_level)
    res_v = build_dlv(lfs, grid, vcfg, keep_cost_volumes=True) if cfg.ray_range != "viewpoint" else res
    whole_range = _glass_scores(res_v, labels, lfs[0], gts[0], glass_rays)
    # Highlights under both ray ranges and both "high likelihood" references (the same ray differences re-fused).
    highlights = {}
    for ray_range, built, costs in ((cfg.ray_range, res, cvs), ("viewpoint", res_v, res_v.cost_volumes)):
        for q in dict.fromkeys((cfg.high_likelihood_quantile, 1.0)):
            qcfg = dataclasses.replace(cfg, ray_range=ray_range, high_likelihood_quantile=q)
            r = built if q == cfg.high_likelihood_quantile else fuse_cost_volumes(costs, lfs, grid, qcfg)
            highlights[f"{ray_range}_{'max' if q >= 1 else 'quantile'}"] = _highlights(r, neg, at_hl, qcfg, grid)
            del r
    cvs_v = res_v.cost_volumes
    res_v.cost_volumes = []
    del res_v
    alt_cfg = dataclasses.replace(vcfg, normalisation=ALT_NORM, cost_window_px=1)  # eq. 3 as printed
    alt_res = fuse_cost_volumes(cvs_v, lfs, grid, alt_cfg)
    alt = _glass_scores(alt_res, labels, lfs[0], gts[0], glass_rays)
    alt1 = _glass_scores(fuse_cost_volumes(cvs_v[:1], lfs[:1], grid, alt_cfg), labels, lfs[0], gts[0], glass_rays)
    del cvs_v
    no_window_cfg = dataclasses.replace(cfg, cost_window_px=1)
    no_window = _glass_scores(fuse_cost_volumes(cvs, lfs, grid, no_window_cfg), labels, lfs[0], gts[0], glass_rays)
    crude_cfg = dataclasses.replace(vcfg, integer_shifts=True, suppress_reflections=False, cost_window_px=1)
    crude = _glass_scores(build_dlv(lfs[:1], grid, crude_cfg, progress=progress), labels, lfs[0], gts[0], glass_rays)
    m = {
        "glass_rmse_m": ours["rmse_m"],
        "glass_mae_m": ours["mae_m"],
        "glass_delta_1_05": ours["delta_1_05"],
        "voxel_auc": ours["voxel_auc"],
    }
    before = res.volume_before_suppression
    high = high_likelihood_threshold(before, res.seen, cfg.high_likelihood_fraction, cfg.high_likelihood_quantile)
    m["highlight_false_voxels_before"] = int(np.sum((before >= high) & neg & at_hl))
    m["highlight_false_voxels_after"] = int(np.sum((res.volume >= high) & neg & at_hl))
    high_alt = high_likelihood_threshold(
        alt_res.volume_before_suppression, alt_res.seen, cfg.high_likelihood_fraction, cfg.high_likelihood_quantile
    )
    alt_seen = alt_res.seen > 0
    alt["highlight_false_voxels_before"] = int(np.sum((alt_res.volume_before_suppression >= high_alt) & neg & at_hl))
    alt["highlight_false_voxels_after"] = int(np.sum((alt_res.volume >= high_alt) & neg & at_hl))
    alt["voxel_auc_before_suppression"] = roc_auc(
        alt_res.volume_before_suppression[labels.positive & alt_seen],
        alt_res.volume_before_suppression[labels.negative & alt_seen],
    )
    del alt_res
    # tau of eq. 4: re-fuse the same ray differences under thresholds spanning the candidates' variances.
    tau_sweep = []
    cand_var = res.suppression.variance if res.suppression is not None else np.zeros(0)
    taus = [cfg.tau] + ([float(q) for q in np.quantile(cand_var, [0.25, 0.5, 0.75, 0.95])] if len(cand_var) else [])
    for tau in taus:  # the configured tau is the headline build itself
        r = res if tau == cfg.tau else fuse_cost_volumes(cvs, lfs, grid, dataclasses.replace(cfg, tau=tau))
        r_seen = r.seen > 0
        tau_sweep.append({
            "tau": round(tau, 6), "excluded_rays": r.suppression.excluded_rays,
            "highlight_false_voxels_after": int(np.sum((r.volume >= high) & neg & at_hl)),
            "voxel_auc": round(roc_auc(r.volume[labels.positive & r_seen], r.volume[labels.negative & r_seen]), 4),
        })  # fmt: skip
        progress(f"tau {tau:.4g}: {tau_sweep[-1]}")
    res.cost_volumes = []
    del cvs

    def brief(d):
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in d.items() if k != "est"}

    # The same renders under tighter shift tolerances: how much the default's interpolation moves things.
    by_tol = {}
    for tol in TOLERANCE_SWEEP:
        r = build_dlv(lfs, grid, dataclasses.replace(cfg, shift_tolerance=tol))
        change = float(np.abs(r.volume - res.volume).max() / max(float(res.volume.max()), 1e-30))
        by_tol[f"{tol:g}"] = {
            **brief(_glass_scores(r, labels, lfs[0], gts[0], glass_rays)),
            "max_volume_change": change,
        }
        progress(f"shift tolerance {tol:g}: {by_tol[f'{tol:g}']}")
        del r
    # A wider viewpoint spread: viewpoint 1 replaced by one about 39 deg from viewpoint 0 (20 deg in the headline).
    progress(f"rendering the wide-spread glass viewpoint {WIDE_EYE} ({cam.width}x{cam.height}, spp {spp})")
    lf_wide, _ = render_lightfield(spec, cam, look_at(WIDE_EYE, TARGET), spp=spp, seed=2, capture_id="glass_wide")
    wide = _glass_scores(build_dlv([lfs[0], lf_wide], grid, cfg), labels, lfs[0], gts[0], glass_rays)
    progress(f"wide spread: {brief(wide)}")
    landing = _landing_table(
        {"dlv_two_viewpoints": ours["est"], "dlv_one_viewpoint": single["est"],
         "dlv_two_viewpoints_cost_window_1": no_window["est"],
         "dlv_two_viewpoints_ray_range_viewpoint": whole_range["est"],
         "dlv_two_viewpoints_wide_spread": wide["est"], "crude_plane_sweep_one_viewpoint": crude["est"]},
        lfs[0], gts[0], spec, picture=out_dir / "dlv_glass_argmax_landing.png",
    )  # fmt: skip
    progress(f"argmax landing: {landing}")

    c = cam.centre
    params = {
        "glass_scene": spec.name,
        "glass_spp": spp,
        "glass_integrator": lfs[0].extra.get("integrator", "?"),
        "glass_pixels": int(gts[0].glass_mask[c, c].sum()),
        "saturated_centre_pixels": _saturated_pixels(lfs, cfg),
        "squares_pixel_fraction": squares_fraction,
        "glass_two_viewpoints_build_seconds": glass_timings,
        "glass_seconds_per_viewpoint": round(glass_wall, 3),
        "glass_seconds_per_viewpoint_runs": glass_walls,
        "glass_shift_nodes_per_viewpoint": glass_nodes,
        "voxel_auc_before_suppression": roc_auc(before[pos], before[neg]),
        "positive_voxels": int(pos.sum()),
        "negative_voxels": int(neg.sum()),
        "saturated_voxels": int(at_hl.sum()),
        "highlight_candidates": res.suppression.candidates if res.suppression else 0,
        "excluded_rays": res.suppression.excluded_rays if res.suppression else 0,
        "candidate_variance_quantiles_5_50_95": [round(float(q), 4) for q in np.quantile(cand_var, [0.05, 0.5, 0.95])]
        if len(cand_var)
        else [],
        "tau_sweep": tau_sweep,
        "glass_two_viewpoints": brief(ours),
        "glass_two_viewpoints_ray_range_viewpoint": brief(whole_range),
        "highlights": highlights,
        "glass_one_viewpoint": brief(single),
        "glass_crude_plane_sweep_one_viewpoint": brief(crude),
        f"glass_{ALT_NORM}_two_viewpoints": brief(alt),
        f"glass_{ALT_NORM}_one_viewpoint": brief(alt1),
        "glass_two_viewpoints_cost_window_1": brief(no_window),
        "glass_two_viewpoints_by_shift_tolerance": by_tol,
        "glass_two_viewpoints_wide_spread": {"second_eye": WIDE_EYE, **brief(wide)},
        "glass_argmax_landing": landing,
    }
    # Pictures: centre view, depth, and DLV slices before/after suppression (as the paper's figure 5).
    cv2.imwrite(
        str(out_dir / "dlv_glass_centre_view.png"), cv2.cvtColor(_u8(lfs[0].centre_view, 1.0), cv2.COLOR_RGB2BGR)
    )
    peak = float(before.max())
    iy = int(np.clip(round(grid.world_to_index(spec.objects[0].pose.matrix()[:3, 3])[1]), 0, grid.shape[1] - 1))
    heights = (0.03, 0.08, 0.14)
    for name, vol in (("before", before), ("after", res.volume)):
        cv2.imwrite(str(out_dir / f"dlv_glass_slice_xz_{name}.png"), vertical_slice(vol, iy, peak))
        row = np.concatenate(
            [np.pad(img, 2, constant_values=255) for img in height_slices(vol, grid, heights, peak)], 1
        )
        cv2.imwrite(str(out_dir / f"dlv_glass_slices_xy_{name}.png"), row)
    truth = (labels.positive[:, iy, :].T[::-1] * 255).astype(np.uint8)
    cv2.imwrite(str(out_dir / "dlv_glass_slice_xz_truth.png"), truth)
    gt_depth = gts[0].depth[c, c].astype(np.float64)
    lo, hi = np.nanpercentile(gt_depth[np.isfinite(gt_depth)], [1, 99])
    panels = [gt_depth, ours["est"], crude["est"]]
    depth_row = np.concatenate([np.clip((p - lo) / (hi - lo), 0, 1) for p in panels], 1)
    cv2.imwrite(str(out_dir / "dlv_glass_depth_gt_dlv_crude.png"), _u8(depth_row, 1.0))
    params["pictures_slice_heights_m"] = list(heights)
    return m, params


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = LightFieldCamera() if not quick else LightFieldCamera(width=128, height=128, cx=63.5, cy=63.5)
    cfg = DLVConfig(normalisation=NORMALISATION, cost_window_px=COST_WINDOW, ray_range=RAY_RANGE,
                    high_likelihood_quantile=HIGH_LIKELIHOOD_QUANTILE)  # fmt: skip
    metrics, params, (_plane_lfs, plane_two) = _timing(cam, cfg, progress, quick)
    grid = plane_two.grid
    cv2.imwrite(str(out_dir / "dlv_plane_mip_xz.png"), _u8(plane_two.volume.max(axis=1).T[::-1]))
    del plane_two
    metrics["speedup_vs_reference"], p = _speedup(progress)
    params.update(p)
    plane_m, plane_p = _plane_simulator(cam, cfg, quick, out_dir, progress)
    metrics.update(plane_m)
    params.update(plane_p)
    glass_m, glass_p = _glass(cam, cfg, quick, out_dir, progress)
    metrics.update(glass_m)
    params.update(glass_p)
    deployed_m, deployed_p = _deployed(quick, out_dir, progress)
    metrics.update(deployed_m)
    params.update(deployed_p)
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
            "shift_method": cfg.shift_method,
            "shift_tolerance": cfg.shift_tolerance,
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
            "normalisation": cfg.normalisation,
            "cost_window_px": cfg.cost_window_px,
            "ray_range": cfg.ray_range,
            "fusion": cfg.fusion,
            "high_likelihood_fraction": cfg.high_likelihood_fraction,
            "high_likelihood_quantile": cfg.high_likelihood_quantile,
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
        *DEPLOYED_ORDER,
    ]
    order += [k for k in metrics if k.startswith("deployed_") and k not in order]
    return {"params": params, "metrics": {k: metrics[k] for k in order}}


# ---- The volume the detector receives: the protocol's box, the demo's renders, named capture viewpoints ----------
# The fixed table-top box of config/world.yaml (world = table frame, table top z = 0; the protocol's), 2 mm voxels,
# and the demo's DLV depth hypotheses (64, as the shipped grasp model's training volumes).
DEPLOYED_VOXEL_M = 0.002
# Viewpoint sets (names in config/viewpoints.yaml): left + right (0.16 m apart, arm_executor's default pair), the
# ring's two ends (120 deg apart), three and four of the ring (its ends and the views nearest its middle, or its
# ends and the next ones in), the six-view ring.
DEPLOYED_SETS = {
    "two_current": ("left", "right"),
    "two_wide": WIDE,
    "three_ring": THREE,
    "four_ring": ("ring_m60", "ring_m12", "ring_p12", "ring_p60"),
    "four_ends": ("ring_m60", "ring_m36", "ring_p36", "ring_p60"),
    "six_ring": RING,
}
# The chosen build and viewpoint set are the simulated graph's (config/launch/sim_graph.yaml, read by
# :func:`deployed_settings`): the "no depth fits" cue (DLVConfig.fusion "nofit") of the cost aggregated over
# 3 x 3 px from the ring's ends and ring_m12 (docs/studies/dlv_cue.md).
# Scenes: two of the eight and one the project has never seen (the generator's seed; training uses seeds 0-15).
DEPLOYED_SCENES = ("scene_a", "scene_h", "clutter_1001")
# The demo's emulated camera (7 x 7 views, spp 4; lytro_emulator's field of view) at 96 px, and at 160 px.
DEPLOYED_WIDTHS, DEPLOYED_SPP, DEPLOYED_GRID = (96, 160), 4, 7


def deployed_settings() -> tuple[str, dict[str, tuple[str, ...]], DLVConfig, int]:
    """(the graph's viewpoint set name, the sets measured, its DLVConfig, its camera width) from
    config/launch/sim_graph.yaml: the volume the detector receives in the protocol's ``dlv`` mode."""
    from glassloc_sim.protocol.graph import deployed_perception, dlv_config

    d = deployed_perception()
    members = tuple(d["viewpoints"])
    sets = dict(DEPLOYED_SETS)
    name = next((k for k, v in sets.items() if v == members), "sim_graph")
    sets.setdefault(name, members)
    return name, sets, dlv_config(d["dlv"]), int(d["camera"]["width"])


def deployed_camera(width: int) -> LightFieldCamera:
    """The lytro_emulator's kept camera at ``width`` px (``--width``, ``--grid 7``): the default field of view."""
    return LightFieldCamera.scaled(width, DEPLOYED_GRID)


def deployed_scene(name: str):
    """A scene spec: ``scene_<x>`` from config/scenes, ``clutter_<seed>`` from the generator."""
    from glassloc_sim.scenes import random_clutter
    from glassloc_sim.scenes.spec import load_scene

    if name.startswith("clutter_"):
        return random_clutter(int(name.split("_", 1)[1]))
    return load_scene(_scene_a_path().with_name(f"{name}.yaml"))


def glass_auc_labels(grid: WorkspaceGrid, spec) -> tuple[np.ndarray, np.ndarray]:
    """The deployed AUC's classes (:func:`glassloc_ros.dlv.evaluation.glass_auc_classes`) for scene ``spec``."""
    from glassloc_ros.dlv.evaluation import glass_auc_classes
    from glassloc_sim.render.ground_truth import scene_glass_meshes

    return glass_auc_classes(grid, scene_glass_meshes(spec))


def viewpoint_moves(sets: dict[str, tuple[str, ...]]) -> dict:
    """Collision-free moves of the wrist camera through each viewpoint set, planned as arm_executor's
    move_to_viewpoint plans them (GraspPlanner.move_to of lf_camera_optical, the table and tray of
    config/world.yaml unless config/arm_executor.yaml sets them), from the bridge's initial arm state: per
    viewpoint the trajectory seconds or why not, and each set's total."""
    import yaml

    from glassloc_ros.arm.description import config_dir
    from glassloc_ros.arm.grasp_plan import GraspPlanner
    from glassloc_ros.arm.kinematics import FetchKinematics
    from glassloc_ros.arm.pick_place import fixed_scene
    from glassloc_ros.arm.trajectory import TrajectoryLimits
    from glassloc_ros.arm.viewpoints import load_viewpoints
    from glassloc_ros.world import load_world

    cfg_dir = config_dir()
    p = yaml.safe_load((cfg_dir / "arm_executor.yaml").read_text())["arm_executor"]["ros__parameters"]
    q0 = yaml.safe_load((cfg_dir / "fetch_bridge.yaml").read_text())["fetch_bridge"]["ros__parameters"]
    q0 = np.asarray(q0["initial_positions"], dtype=np.float64)
    kin = FetchKinematics()
    table, tray, _ = fixed_scene({**load_world().executor_scene(), **p})
    kin.set_obstacles([table, *tray.boxes()])
    limits = TrajectoryLimits.fetch(velocity_scale=float(p["velocity_scale"]), acceleration=p["acceleration_limits"],
                                    jerk=p["jerk_limits"])  # fmt: skip
    planner = GraspPlanner(kin, limits)
    vps = load_viewpoints()
    out = {}
    for set_name, names in sets.items():
        q, moves, total = q0, {}, 0.0
        for n in names:
            stage, q_end, fail = planner.move_to("viewpoint", q, vps[n], frame="lf_camera_optical", finger=0.05)
            if fail is not None:
                moves[n] = f"not reached: {fail.reason}"
                continue
            moves[n] = round(stage.trajectory.duration, 2)
            total += stage.trajectory.duration
            q = q_end
        out[set_name] = {"move_seconds": moves, "total_move_seconds": round(total, 2),
                         "all_reached": all(isinstance(v, float) for v in moves.values())}  # fmt: skip
    return out


def _deployed(quick: bool, out_dir: Path, progress) -> tuple[dict, dict]:
    """Voxel AUC of the volume the grasp detector receives, per scene, camera width, viewpoint set and build.

    Renders each scene from every named viewpoint of :data:`DEPLOYED_SETS` as the lytro_emulator renders a capture
    (kept 7 x 7 views, spp 4; the arm reaches the named pose), computes the ray differences once per viewpoint
    and fuses each set under the node's default build (eq. 3, eq. 1 sum, suppression) and under the cue
    (``fusion: nofit``); AUC over every box voxel above the table (unseen voxels hold 0, as in the volume the
    detector gets) and over the voxels some viewpoint of the set sees.
    """
    from glassloc_sim.render import render_lightfield

    deployed_set, sets, chosen, width0 = deployed_settings()
    scenes = DEPLOYED_SCENES[:1] if quick else DEPLOYED_SCENES
    widths = (width0, *(w for w in DEPLOYED_WIDTHS if w != width0))
    widths = widths[:1] if quick else widths
    names = list(dict.fromkeys(n for s in sets.values() for n in s))
    from glassloc_ros.world import load_world

    poses = viewpoint_poses_world(names)
    world = load_world()
    box = (list(world.workspace_min), list(world.workspace_max))
    grid = WorkspaceGrid.from_box(*box, DEPLOYED_VOXEL_M, frame_id=world.frame_id)
    node = DLVConfig(num_depths=chosen.num_depths)  # the node's defaults at the graph's depth count
    cue = dataclasses.replace(node, fusion="nofit")
    builds = {"node_default": node, "nofit": cue, "chosen": chosen}
    rows, seconds = {}, {}
    for width in widths:
        cam = deployed_camera(width)
        for scene in scenes:
            spec = deployed_scene(scene)
            pos, neg = glass_auc_labels(grid, spec)
            t = time.perf_counter()
            lfs = {}
            for i, n in enumerate(names):
                progress(f"deployed: rendering {scene} from {n} ({width} px, spp {DEPLOYED_SPP})")
                lfs[n] = render_lightfield(spec, cam, poses[n], spp=DEPLOYED_SPP, seed=i, ground_truth=False,
                                           capture_id=n)[0]  # fmt: skip
            t_render = time.perf_counter() - t
            t = time.perf_counter()
            costs = dict(zip(names, build_dlv(list(lfs.values()), grid, node, keep_cost_volumes=True).cost_volumes,
                             strict=True))  # fmt: skip
            t_cost = time.perf_counter() - t
            seconds[f"{scene}_{width}"] = {"render": round(t_render, 1), "ray_differences": round(t_cost, 1)}
            for set_name, members in sets.items():
                cvs, views = [costs[n] for n in members], [lfs[n] for n in members]
                for build, cfg in builds.items():
                    t = time.perf_counter()
                    res = fuse_cost_volumes(cvs, views, grid, cfg, static_boxes=world.static_boxes())
                    seen = res.seen > 0
                    row = {
                        "voxel_auc": round(roc_auc(res.volume[pos], res.volume[neg]), 4),
                        "voxel_auc_seen": round(roc_auc(res.volume[pos & seen], res.volume[neg & seen]), 4),
                        "seen_fraction": round(float(seen.mean()), 4),
                        "fuse_seconds": round(time.perf_counter() - t, 2),
                    }
                    rows[f"{scene}_{width}_{set_name}_{build}"] = row
                    progress(f"deployed: {scene} {width} px {set_name} {build}: {row}")
                    if (scene, width, set_name) == (scenes[0], widths[0], deployed_set):
                        slices = height_slices(res.volume, grid, (0.02, 0.06, 0.10))
                        tiles = [np.pad(img, 2, constant_values=255) for img in slices]
                        cv2.imwrite(str(out_dir / f"dlv_deployed_{scene}_{set_name}_{build}_slices_xy.png"),
                                    np.concatenate(tiles, 1))  # fmt: skip
                    del res
            del costs, lfs
    truth_scene = deployed_scene(scenes[0])
    pos, _ = glass_auc_labels(grid, truth_scene)
    cv2.imwrite(str(out_dir / f"dlv_deployed_{scenes[0]}_truth_slices_xy.png"),
                np.concatenate([np.pad(img, 2, constant_values=255) for img in
                                height_slices(pos.astype(np.float32), grid, (0.02, 0.06, 0.10), 1.0)], 1))  # fmt: skip

    def mean_auc(width, set_name, build):
        return round(float(np.mean([rows[f"{s}_{width}_{set_name}_{build}"]["voxel_auc"] for s in scenes])), 4)

    w0 = widths[0]
    metrics = {
        "deployed_voxel_auc": mean_auc(w0, deployed_set, "chosen"),
        "deployed_voxel_auc_min_scene": min(rows[f"{s}_{w0}_{deployed_set}_chosen"]["voxel_auc"] for s in scenes),
        "deployed_voxel_auc_node_default": mean_auc(w0, "two_current", "node_default"),
    }
    for set_name in sets:
        for width in widths:
            for build in builds:
                metrics[f"deployed_voxel_auc_{build}_{set_name}_{width}px"] = mean_auc(width, set_name, build)
    params = {
        "deployed": {
            "box_m": box,
            "voxel_size_m": DEPLOYED_VOXEL_M,
            "num_depths": chosen.num_depths,
            "spp": DEPLOYED_SPP,
            "grid": DEPLOYED_GRID,
            "widths_px": list(widths),
            "scenes": list(scenes),
            "viewpoint_sets": {k: list(v) for k, v in sets.items()},
            "builds": {name: {k: getattr(cfg, k) for k in BUILD_KEYS} for name, cfg in builds.items()},
            "chosen": {
                "build": "chosen",
                "viewpoints": deployed_set,
                "width_px": w0,
                "source": "config/launch/sim_graph.yaml",
            },
            "labels": "positive: <= 1 cm from glass; negative: >= 2 cm from glass; both z > 0 (table top)",
            "headline": "mean over the scenes of the AUC over every box voxel above the table (unseen voxels hold 0)",
            "rows": rows,
            "seconds": seconds,
            "viewpoint_moves": viewpoint_moves(sets),
        }
    }
    return metrics, params


#: The DLVConfig fields a deployed build is told apart by (recorded in the JSON).
BUILD_KEYS = ("normalisation", "fusion", "cost_window_px", "ray_range", "cue_min_views", "cue_static_edge_px")
DEPLOYED_ORDER = ("deployed_voxel_auc", "deployed_voxel_auc_min_scene", "deployed_voxel_auc_node_default")


def run_deployed(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    """Only the deployed-volume part of the benchmark (``python -m glassloc_sim.benchmarks.dlv --deployed``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics, params = _deployed(quick, out_dir, progress)
    return {"params": params, "metrics": metrics}


def main(argv: list[str] | None = None) -> int:
    """``python -m glassloc_sim.benchmarks.dlv --deployed [--quick] --out FILE.json``: the deployed-volume keys
    alone, in glassloc-bench form (JSON, markdown table, pictures in ``FILE_files/``)."""
    import argparse
    import json
    import sys

    from glassloc_sim.bench import machine_info, markdown_table

    ap = argparse.ArgumentParser(prog="python -m glassloc_sim.benchmarks.dlv", description=main.__doc__.split(":")[0])
    ap.add_argument("--deployed", action="store_true", required=True, help="run the deployed-volume part only")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", required=True, type=Path)
    a = ap.parse_args(argv)
    start = time.monotonic()

    def progress(message: str) -> None:
        print(f"[{time.monotonic() - start:7.1f} s] dlv deployed: {message}", file=sys.stderr, flush=True)

    result = run_deployed(quick=a.quick, out_dir=a.out.with_name(a.out.stem + "_files"), progress=progress)
    record = {"benchmark": "dlv_deployed", "machine": machine_info(), "params": {"quick": a.quick, **result["params"]},
              "metrics": result["metrics"]}  # fmt: skip
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(record, indent=2) + "\n")
    a.out.with_suffix(".md").write_text(markdown_table(record) + "\n")
    print(markdown_table(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
