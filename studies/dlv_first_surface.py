#!/usr/bin/env python3
"""Study: does a first-surface readout of the DLV along each centre ray recover glass depth better than the argmax?

A centre ray through glass meets the glass (weak evidence: rims, reflections, refraction edges) and then the
textured background, whose strong match wins the argmax (``ray_argmax_depth``; 60 % of scene_a's glass pixels
lie nearer the background). The readouts studied here walk each ray from the camera and take the FIRST sample
that satisfies a rule (``RULES``): the plain ``peak_of_max`` (the first local maximum with value >= r x the
ray's maximum; r = 1 is the argmax), and two variants tried after looking at tuning-set profiles (5 mm smoothing
along the ray, level relative to the ray's range; first local maximum / first crossing).

Protocol (fixed before looking at any check pixel):
* scenes are rendered once with the benchmark's viewpoints (``EYES``/``TARGET``/``WORKSPACE`` of
  ``glassloc_sim.benchmarks.dlv``), the ``glass`` integrator, spp 16, seeds as the benchmark, and cached under
  ``--cache`` (LightField / GroundTruth ``.npz``); the DLV is the benchmark's headline build (two viewpoints,
  ``normalisation: ray_distribution``, 2 mm voxels, suppression on) and, alongside, each viewpoint alone; rays are
  sampled at 1 mm from 0.25 to 0.75 m, as the benchmark's glass depth;
* r is chosen on the TUNING set only, the centre rays of viewpoint 1 of the tuning scene (scene_a): "guarded" =
  the smallest glass MAE among the r whose non-glass MAE is at most 1.1x the argmax's (a first-surface rule must
  not break opaque depth; 1.0 if none), "unguarded" = the smallest glass MAE (what the rule can do on glass);
* both are checked, unchanged, on viewpoint 0 of the tuning scene (the benchmark's glass evaluation set) and on
  both viewpoints of a held-out scene (scene_b); ``--check-width`` can render that one smaller;
* glass metrics on the GT glass mask against the GT first-surface depth (RMSE, MAE, delta_1.05, and
  ``nearer_background`` = fraction whose estimate is nearer the first opaque surface behind the glass than the
  glass, as the benchmark's ``argmax_nearer_background``); non-glass metrics on the other pixels whose GT surface
  point lies inside the workspace box;
* control: the argmax moved by the readout's median shift on the NON-glass pixels (no glass information), to tell
  "finds the glass" from "moves every estimate nearer";
* "clearly better" (fixed beforehand): on every check set glass MAE and RMSE at least 20 % lower and delta_1.05
  higher than the argmax, and non-glass MAE at most 1.1x the argmax's.

Writes ``OUT/dlv_first_surface.json`` and ``.md`` (tables below a marker; text above it is kept) and
``PICTURES/dlv_first_surface_depth.png``. Renders took 2-3.5 min per 320^2 viewpoint here (2 cores, shared);
the analysis ~8 min once cached. Run under ``nice -n 10``:
``nice -n 10 .venv/bin/python studies/dlv_first_surface.py [--check-width 160] [--render scene_a:320 ...]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from scipy.ndimage import gaussian_filter1d  # noqa: E402

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv, evaluation, fuse_cost_volumes  # noqa: E402
from glassloc_ros.dlv.evaluation import depth_errors, ray_argmax_depth  # noqa: E402
from glassloc_ros.dlv.fusion import sample_along_rays  # noqa: E402
from glassloc_ros.dlv.synthetic import look_at  # noqa: E402
from glassloc_ros.lightfield import LightField, LightFieldCamera  # noqa: E402
from glassloc_sim.benchmarks.dlv import EYES, NORMALISATION, TARGET, WORKSPACE  # noqa: E402

SPP = 16
Z_LO, Z_HI, STEP = 0.25, 0.75, 0.001  # the benchmark's ray sampling for the glass depth
FRACTIONS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.975, 0.99, 1.0)
OPAQUE_GUARD = 1.1  # tuning and verdict: non-glass MAE at most this times the argmax's
CLEARLY = 0.8  # verdict: glass MAE and RMSE at most this times the argmax's
# Readout rules: (kind, level, Gaussian smoothing sigma in samples). "peak_of_max" is the first-peak rule; the other two
# were added after looking at tuning-set profiles (scene_a viewpoint 1): the fused profile ripples at a few mm
# (viewpoint 1's epipolar line crosses texture) and plateaus behind the first surface, so a 5 mm smoothing, a
# level relative to the ray's range, and the onset of the plateau were tried.
RULES = {
    "peak_of_max": ("peak", "of_max", 0.0),
    "peak_of_range_smooth5mm": ("peak", "of_range", 5.0),
    "onset_of_range_smooth5mm": ("onset", "of_range", 5.0),
}
VOLUMES = ("two_viewpoints", "one_viewpoint")


def camera_for(width: int) -> LightFieldCamera:
    """The benchmark's camera at 320^2; other sizes scale the focal length (same field of view)."""
    return LightFieldCamera.scaled(width)


def cached_render(scene: str, width: int, i: int, cache: Path, progress=print):
    """Light field and ground truth of viewpoint ``i`` (the benchmark's EYES) of ``scene``, rendered once."""
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.render.ground_truth import GroundTruth
    from glassloc_sim.scenes.spec import load_scene

    stem = cache / f"{scene}_{width}px_spp{SPP}_v{i}"
    lf_path, gt_path = stem.with_name(stem.name + "_lf.npz"), stem.with_name(stem.name + "_gt.npz")
    if lf_path.is_file() and gt_path.is_file():
        return LightField.load(lf_path), GroundTruth.load(gt_path)
    spec = load_scene(ROOT / "config/scenes" / f"{scene}.yaml")
    t = time.perf_counter()
    progress(f"[study] rendering {scene} viewpoint {i} ({width}x{width}, spp {SPP}) -> {lf_path.name}")
    # seed and capture id as the benchmark's _glass, so scene_a at 320^2 is the benchmark's light field
    lf, gt = render_lightfield(
        spec, camera_for(width), look_at(EYES[i], TARGET), spp=SPP, seed=i, capture_id=f"glass{i}"
    )
    lf.save(lf_path)
    gt.save(gt_path)
    progress(f"[study] rendered in {time.perf_counter() - t:.0f} s")
    return lf, gt


def smooth_along_rays(samples: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (sigma in samples) that ignores off-grid NaN samples (normalised)."""
    if sigma <= 0:
        return samples
    m = np.isfinite(samples)
    a = gaussian_filter1d(np.where(m, samples, 0.0), sigma, axis=0, mode="constant")
    b = gaussian_filter1d(m.astype(samples.dtype), sigma, axis=0, mode="constant")
    return np.where(m, a / np.maximum(b, 1e-12), np.nan)


def first_index(samples: np.ndarray, rule: str, fractions: tuple[float, ...]) -> dict[float, np.ndarray]:
    """(P,) index of the rule's first-surface sample for each fraction r; -1 where the ray misses the grid.

    ``samples``: (K, P) along rays from the camera, NaN off-grid. Rules (``RULES``): ``level`` is v / max
    (``of_max``) or (v - min) / (max - min) (``of_range``); ``peak``: the first local maximum (a finite sample >=
    both neighbours, off-grid and the ends count as -inf) with level >= r; ``onset``: the first sample with
    level >= r. With r = 1 and no smoothing, ``peak``/``of_max`` is ``nanargmax``'s first maximum.
    """
    kind, level_of, sigma = RULES[rule]
    s = smooth_along_rays(samples, sigma)
    v = np.where(np.isnan(s), -np.inf, s)
    top = v.max(axis=0)
    bot = np.where(np.isfinite(v), v, np.inf).min(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        if level_of == "of_max":
            level = v / np.where(top > 0, top, np.inf)
        else:
            level = (v - bot) / np.where(top > bot, top - bot, np.inf)
    level = np.where(np.isfinite(v), np.nan_to_num(level, nan=1.0), -np.inf)  # flat ray: every sample is "top"
    ok0 = np.isfinite(v)
    if kind == "peak":
        pad = np.full((1, v.shape[1]), -np.inf, v.dtype)
        ok0 &= (v >= np.concatenate([pad, v[:-1]])) & (v >= np.concatenate([v[1:], pad]))
    out = {}
    for r in fractions:
        ok = ok0 & (level >= r)
        idx = ok.argmax(axis=0)
        idx[~ok.any(axis=0)] = -1
        out[r] = idx
    return out


def metrics(est: np.ndarray, gt, glass: np.ndarray, opaque_px: np.ndarray) -> dict:
    """Glass-mask and non-glass errors of an (H, W) depth estimate (as the benchmark's ``_glass_scores``)."""
    c = gt.camera.centre
    depth, opaque = gt.depth[c, c].astype(np.float64), gt.depth_opaque[c, c].astype(np.float64)
    g = depth_errors(est, depth, glass)
    ok = glass & np.isfinite(est) & np.isfinite(opaque) & np.isfinite(depth)
    g["nearer_background"] = float(np.mean(np.abs(est - opaque)[ok] < np.abs(est - depth)[ok]))
    return {"glass": g, "non_glass": depth_errors(est, depth, opaque_px)}


def _q(a: np.ndarray, qs=(0.1, 0.5, 0.9)) -> list[float]:
    a = a[np.isfinite(a)]
    return [round(float(x), 4) for x in np.quantile(a, qs)] if len(a) else []


def evaluate_set(volume: np.ndarray, grid: WorkspaceGrid, lf: LightField, gt, chunk: int = 8192) -> dict:
    """Every rule and fraction on the centre rays of ``lf`` through ``volume``, plus glass-ray diagnostics."""
    cam, c = lf.camera, lf.camera.centre
    depths = np.arange(Z_LO, Z_HI, STEP)
    depth = gt.depth[c, c].astype(np.float64)
    glass = gt.glass_mask[c, c].copy()
    _, dirs = cam.pixel_rays()
    p_world = (dirs * np.where(np.isfinite(depth), depth, 0.0)[..., None]) @ lf.T_world_cam[:3, :3].T
    p_world += lf.T_world_cam[:3, 3]
    lo, hi = np.asarray(WORKSPACE[0]), np.asarray(WORKSPACE[1])
    in_ws = np.isfinite(depth) & np.all((p_world >= lo) & (p_world <= hi), axis=-1)
    opaque_px = ~glass & in_ws
    P = cam.height * cam.width
    est = {(rule, r): np.full(P, np.nan) for rule in RULES for r in FRACTIONS}
    glass_flat, zg_all = glass.reshape(-1), depth.reshape(-1)
    diag_glass, diag_before, diag_opq = [], [], []
    opq_flat = opaque_px.reshape(-1)
    for i0 in range(0, P, chunk):
        sel = np.arange(i0, min(P, i0 + chunk))
        s = sample_along_rays(volume, grid, cam, lf.T_world_cam, depths, rows=sel // cam.width, cols=sel % cam.width)
        s = s.astype(np.float64)
        for rule in RULES:
            for r, idx in first_index(s, rule, FRACTIONS).items():
                est[rule, r][sel] = np.where(idx >= 0, depths[np.maximum(idx, 0)], np.nan)
        # Evidence along the rays (raw samples): on glass rays, the best local maximum within half the depth
        # resolution of the GT glass depth, and on glass and non-glass rays the best one nearer the camera than
        # (true depth - half the resolution), each relative to the ray's maximum.
        for px, near_out, before_out in ((glass_flat[sel], diag_glass, diag_before), (opq_flat[sel], None, diag_opq)):
            if not px.any():
                continue
            v = np.where(np.isnan(s[:, px]), -np.inf, s[:, px])
            pad = np.full((1, v.shape[1]), -np.inf)
            peak = np.isfinite(v) & (v >= np.concatenate([pad, v[:-1]])) & (v >= np.concatenate([v[1:], pad]))
            rel = v / np.maximum(v.max(0), 1e-30)
            z = zg_all[sel][px]
            half = 0.5 * cam.depth_resolution(1.0) * z**2
            if near_out is not None:
                near = np.abs(depths[:, None] - z[None]) <= half[None]
                near_out.append(np.where(near & peak, rel, -np.inf).max(0))
            before = depths[:, None] < (z - half)[None]
            before_out.append(np.where(before & peak, rel, -np.inf).max(0))
    est = {k: e.reshape(cam.height, cam.width) for k, e in est.items()}
    argmax = ray_argmax_depth(volume, grid, cam, lf.T_world_cam, Z_LO, Z_HI, STEP)
    sweeps = {
        rule: [{"fraction": r, **metrics(est[rule, r], gt, glass, opaque_px)} for r in FRACTIONS] for rule in RULES
    }
    bg, bb, bo = (np.concatenate(d) if d else np.zeros(0) for d in (diag_glass, diag_before, diag_opq))
    zg, zo = depth[glass], gt.depth_opaque[c, c].astype(np.float64)[glass]
    res_g = np.array([cam.depth_resolution(z) for z in zg])
    fin = np.isfinite(zo)
    diag = {
        "depth_resolution_m_median": round(float(np.median(res_g)), 4),
        "glass_to_background_gap_m_q10_50_90": _q(zo - zg),
        "gap_below_depth_resolution_fraction": round(float(np.mean((zo - zg)[fin] < res_g[fin])), 4),
        "glass_best_local_max_near_glass_level_q10_50_90": _q(np.where(np.isfinite(bg), bg, 0.0)),
        "glass_best_local_max_nearer_camera_level_q10_50_90": _q(np.where(np.isfinite(bb), bb, 0.0)),
        "non_glass_best_local_max_nearer_camera_level_q10_50_90": _q(np.where(np.isfinite(bo), bo, 0.0)),
    }  # fmt: skip
    return {
        "pixels_glass": int(glass.sum()), "pixels_non_glass": int(opaque_px.sum()),
        "argmax": metrics(argmax, gt, glass, opaque_px), "argmax_est": argmax,
        "argmax_equals_peak_of_max_r1": bool(np.array_equal(argmax, est["peak_of_max", 1.0], equal_nan=True)),
        "sweeps": sweeps, "diagnostics": diag, "est": est, "glass": glass, "opaque_px": opaque_px, "gt_depth": depth,
        "gt_opaque": gt.depth_opaque[c, c].astype(np.float64),
    }  # fmt: skip


def choose(sweep: list[dict], ref_non_glass_mae: float, guard: bool) -> float:
    """Tuning rule: the fraction with the smallest glass MAE (ties: the larger r), with ``guard`` among those whose
    non-glass MAE is <= OPAQUE_GUARD x the argmax's (1.0 if none: the readout then adds nothing)."""
    ok = [row for row in sweep if not guard or row["non_glass"]["mae_m"] <= OPAQUE_GUARD * ref_non_glass_mae]
    if not ok:
        return 1.0
    return min(ok, key=lambda row: (row["glass"]["mae_m"], -row["fraction"]))["fraction"]


def clearly_better(row: dict, ref: dict) -> bool:
    """The verdict's test (fixed before the run) of one readout against the argmax on one set."""
    g, a = row["glass"], ref["glass"]
    return bool(
        g["mae_m"] <= CLEARLY * a["mae_m"]
        and g["rmse_m"] <= CLEARLY * a["rmse_m"]
        and g["delta_1_05"] > a["delta_1_05"]
        and row["non_glass"]["mae_m"] <= OPAQUE_GUARD * ref["non_glass"]["mae_m"]
    )


SWEEP_COLUMNS = ("fraction", "glass_rmse_m", "glass_mae_m", "glass_delta_1_05", "glass_nearer_background",
                 "non_glass_rmse_m", "non_glass_mae_m", "non_glass_delta_1_05")  # fmt: skip


def sweep_row(row: dict) -> list[float]:
    """One sweep row as a compact list in ``SWEEP_COLUMNS`` order (keeps the JSON small)."""
    g, o = row["glass"], row["non_glass"]
    vals = [row["fraction"], g["rmse_m"], g["mae_m"], g["delta_1_05"], g["nearer_background"]]
    return [round(float(v), 4) for v in (*vals, o["rmse_m"], o["mae_m"], o["delta_1_05"])]


def _round(d):
    if isinstance(d, dict):
        return {k: _round(v) for k, v in d.items()}
    return round(d, 4) if isinstance(d, float) else d


def picture(rows: list[tuple[str, dict, np.ndarray | None, str]], path: Path) -> None:
    """Depth maps, one row per (name, set, mask, label of the third panel): GT | argmax | first surface (turbo)."""
    out = []
    for name, res, mask, third in rows:
        glass = res["glass"] if mask is None else mask
        vals = np.concatenate([res["gt_depth"][glass], res["gt_opaque"][res["glass"] & glass]])
        lo, hi = np.nanpercentile(vals[np.isfinite(vals)], [1, 99])
        panels = []
        for title, d in (("GT first surface", res["gt_depth"]), ("argmax", res["argmax_est"]), (third, res["third"])):
            u8 = (np.clip(np.nan_to_num((d - lo) / (hi - lo)), 0, 1) * 255).astype(np.uint8)
            img = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)
            img[~glass | ~np.isfinite(d)] = 60
            img = cv2.resize(img, (320, 320), interpolation=cv2.INTER_NEAREST)
            cv2.putText(img, title, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            panels.append(np.pad(img, ((2, 2), (2, 2), (0, 0)), constant_values=255))
        row = np.concatenate(panels, 1)
        label = f"{name}: {lo:.3f} (blue) - {hi:.3f} m (red)"
        cv2.putText(row, label, (6, 316), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        out.append(row)
    cv2.imwrite(str(path), np.concatenate(out, 0), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=str(ROOT / "out/study_first_surface"))
    ap.add_argument("--out", default=str(ROOT / "docs/studies/results"))
    ap.add_argument("--pictures", default=str(ROOT / "docs/benchmarks/pictures"))
    ap.add_argument("--tune-scene", default="scene_a")
    ap.add_argument("--check-scene", default="scene_b")
    ap.add_argument("--width", type=int, default=320, help="tuning scene's view size")
    ap.add_argument("--check-width", type=int, default=320, help="held-out scene's view size")
    ap.add_argument("--render", nargs="+", default=[], help="only render (cache) these scene:width items")
    ap.add_argument("--markdown-only", action="store_true", help="re-render OUT's .md from its .json")
    args = ap.parse_args()
    if args.markdown_only:
        out = Path(args.out)
        doc = json.loads((out / "dlv_first_surface.json").read_text())
        write_markdown(doc, out / "dlv_first_surface.md")
        return 0
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    if args.render:
        for item in args.render:
            scene, width = item.split(":")
            for i in range(len(EYES)):
                cached_render(scene, int(width), i, cache)
        return 0
    t_all, c_all = time.perf_counter(), time.process_time()
    cfg = DLVConfig(normalisation=NORMALISATION)
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    results, timings, cached_gt = {}, {}, {}
    for scene, width in ((args.tune_scene, args.width), (args.check_scene, args.check_width)):
        lfs, gts = zip(*(cached_render(scene, width, i, cache) for i in range(len(EYES))), strict=True)
        w, c = time.perf_counter(), time.process_time()
        res = build_dlv(list(lfs), grid, cfg, keep_cost_volumes=True)
        timings[f"{scene}_build_wall_cpu_s"] = [round(time.perf_counter() - w, 1), round(time.process_time() - c, 1)]
        for v, (lf, gt) in enumerate(zip(lfs, gts, strict=True)):
            key = f"{scene}_v{v}"
            cached_gt[key] = gt
            for vol_name in VOLUMES:
                print(f"[study] {key} ({width}^2), {vol_name}: {len(RULES)} rules x {len(FRACTIONS)} r", flush=True)
                w, c = time.perf_counter(), time.process_time()
                vol = res.volume
                if vol_name == "one_viewpoint":
                    vol = fuse_cost_volumes(res.cost_volumes[v : v + 1], [lf], grid, cfg).volume
                results[key, vol_name] = evaluate_set(vol, grid, lf, gt)
                results[key, vol_name]["width"] = width
                timings[f"{key}_{vol_name}_wall_cpu_s"] = [
                    round(time.perf_counter() - w, 1),
                    round(time.process_time() - c, 1),
                ]
        del res
    tune_key = f"{args.tune_scene}_v1"
    check_keys = [f"{args.tune_scene}_v0", f"{args.check_scene}_v0", f"{args.check_scene}_v1"]
    chosen, table, verdict = {}, [], {}
    for vol_name in VOLUMES:
        tune = results[tune_key, vol_name]
        for rule in RULES:
            for mode in ("guarded", "unguarded"):
                r = choose(tune["sweeps"][rule], tune["argmax"]["non_glass"]["mae_m"], mode == "guarded")
                chosen[vol_name, rule, mode] = r
                for key in [tune_key, *check_keys]:
                    res = results[key, vol_name]
                    row = next(x for x in res["sweeps"][rule] if x["fraction"] == r)
                    ok = clearly_better(row, res["argmax"])
                    # Control: does the readout find glass, or move every estimate nearer? The argmax moved by the
                    # readout's median shift on this set's NON-glass pixels (no glass information used).
                    e, a = res["est"][rule, r], res["argmax_est"]
                    shift = float(np.nanmedian((e - a)[res["opaque_px"]]))
                    gt_c = cached_gt[key]
                    control = metrics(a + shift, gt_c, res["glass"], res["opaque_px"])
                    if key != tune_key:
                        verdict.setdefault(f"{vol_name}/{rule}/{mode}", []).append(ok)
                    table.append({
                        "volume": vol_name, "rule": rule, "choice": mode, "fraction": r, "set": key,
                        "role": "tuning" if key == tune_key else "check", "width": res["width"],
                        "argmax": _round(res["argmax"]), "readout": _round({k: row[k] for k in ("glass", "non_glass")}),
                        "clearly_better": ok,
                        "control_argmax_plus_non_glass_median_shift": _round({"shift_m": shift, **control}),
                    })  # fmt: skip
    holds = {k: all(v) for k, v in verdict.items()}
    # The plain first-peak rule (first local max >= r x max, no smoothing) on the headline volume is the question asked.
    r_main = chosen["two_viewpoints", "peak_of_max", "unguarded"]
    r_guard = chosen["two_viewpoints", "peak_of_max", "guarded"]
    lib = getattr(evaluation, "ray_first_surface_depth", None)
    lib_check = None
    if lib is not None and r_guard < 1.0:
        key = check_keys[0]
        lf, _ = cached_render(args.tune_scene, args.width, 0, cache)
        lfs = [cached_render(args.tune_scene, args.width, i, cache)[0] for i in range(len(EYES))]
        got = lib(build_dlv(lfs, grid, cfg).volume, grid, lf.camera, lf.T_world_cam, Z_LO, Z_HI, STEP, fraction=r_guard)
        lib_check = bool(
            np.array_equal(got, results[key, "two_viewpoints"]["est"]["peak_of_max", r_guard], equal_nan=True)
        )
    pics = Path(args.pictures)
    pics.mkdir(parents=True, exist_ok=True)
    rows = []
    for key in (check_keys[0], check_keys[1]):
        res = results[key, "two_viewpoints"]
        res["third"] = res["est"]["peak_of_max", r_main]
        rows.append((f"{key} glass", res, None, f"first local max >= {r_main} max"))
    res = results[check_keys[0], "two_viewpoints"]
    rows.append((f"{check_keys[0]} all pixels", res, np.isfinite(res["gt_depth"]), f"first local max >= {r_main} max"))
    picture(rows, pics / "dlv_first_surface_depth.png")
    timings["total_wall_cpu_s"] = [round(time.perf_counter() - t_all, 1), round(time.process_time() - c_all, 1)]
    flat = list(results.items())
    doc = {
        "params": {
            "tune_scene": args.tune_scene, "check_scene": args.check_scene, "width": args.width,
            "check_width": args.check_width, "spp": SPP, "integrator": "glass (simulator default)",
            "viewpoints": [list(e) for e in EYES], "target": TARGET, "workspace_m": WORKSPACE, "voxel_m": 0.002,
            "normalisation": cfg.normalisation, "fusion": cfg.fusion, "suppress_reflections": cfg.suppress_reflections,
            "ray_sampling_m": [Z_LO, Z_HI, STEP], "fractions": list(FRACTIONS),
            "rules": {k: {"kind": a, "level": b, "sigma_mm": s * STEP * 1e3} for k, (a, b, s) in RULES.items()},
            "tuning_set": tune_key,
            "tuning_rules": {
                "guarded": f"min glass MAE s.t. non-glass MAE <= {OPAQUE_GUARD} x the argmax's (1.0 if none)",
                "unguarded": "min glass MAE (what the readout can do on glass when opaque depth is ignored)",
            },
            "clearly_better": f"glass MAE and RMSE <= {CLEARLY} x the argmax's, delta_1.05 higher, non-glass MAE <= "
            f"{OPAQUE_GUARD} x the argmax's; 'holds' = on every check set",
            "non_glass_pixels": "not on the glass mask, GT surface point inside the workspace box",
            "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()],
        },
        "question": "the first-peak rule (peak_of_max) on two_viewpoints",
        "holds_first_peak_rule": holds["two_viewpoints/peak_of_max/guarded"],
        "chosen_fraction_guarded": r_guard, "chosen_fraction_unguarded": r_main,
        "library_function_equals_study_rule": lib_check,
        "check_sets": check_keys, "holds": holds,
        "chosen": {"/".join(k): v for k, v in chosen.items()},
        "argmax_equals_ray_argmax_depth": {f"{k}/{n}": r["argmax_equals_peak_of_max_r1"] for (k, n), r in flat},
        "table": table,
        "diagnostics": {f"{k}/{n}": r["diagnostics"] for (k, n), r in flat},
        "sweep_columns": list(SWEEP_COLUMNS),
        "sweeps": {f"{k}/{n}": {ru: [sweep_row(x) for x in w] for ru, w in r["sweeps"].items()} for (k, n), r in flat},
        "timings": timings,
    }  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "dlv_first_surface.json").write_text(json.dumps(doc, indent=1))
    write_markdown(doc, out / "dlv_first_surface.md")
    return 0


MARK = "<!-- Everything below is generated by studies/dlv_first_surface.py; the text above is kept. -->"


def write_markdown(doc: dict, path: Path) -> None:
    """Write the generated tables below ``MARK``, keeping the hand-written reading above it."""
    head = ""
    if path.is_file() and MARK in (text := path.read_text()):
        head = text.split(MARK)[0]
    path.write_text(head + MARK + "\n\n" + markdown(doc))
    print(markdown(doc))


def markdown(doc: dict) -> str:
    """Tables of the JSON (the reading of them is hand-written above ``MARK`` in the committed file)."""
    lines = [
        "| volume | rule | r from tuning | set | role | glass RMSE m | glass MAE m | glass δ1.05 | nearer background "
        "| non-glass MAE m | non-glass δ1.05 | clearly better | control: shift m, glass MAE m, δ1.05 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    seen = set()
    for t in doc["table"]:
        if (t["volume"], t["set"]) not in seen:  # the argmax reference once per volume and set
            seen.add((t["volume"], t["set"]))
            g, o = t["argmax"]["glass"], t["argmax"]["non_glass"]
            lines.append(
                f"| {t['volume']} | argmax | - | {t['set']} | {t['role']} | {g['rmse_m']} | {g['mae_m']} | "
                f"{g['delta_1_05']} | {g['nearer_background']} | {o['mae_m']} | {o['delta_1_05']} | - | - |"
            )
    for t in doc["table"]:
        g, o = t["readout"]["glass"], t["readout"]["non_glass"]
        cs = t["control_argmax_plus_non_glass_median_shift"]
        cg = cs["glass"]
        lines.append(
            f"| {t['volume']} | {t['rule']} | {t['fraction']} ({t['choice']}) | {t['set']} | {t['role']} | "
            f"{g['rmse_m']} | {g['mae_m']} | {g['delta_1_05']} | {g['nearer_background']} | {o['mae_m']} | "
            f"{o['delta_1_05']} | {'yes' if t['clearly_better'] else 'no'} | {cs['shift_m']}, {cg['mae_m']}, "
            f"{cg['delta_1_05']} |"
        )
    lines += ["", "Sweep of the first-peak rule (`peak_of_max`, 2 viewpoints): glass MAE / δ1.05 / nearer background;"]
    lines += ["non-glass MAE (metres)", ""]
    keys = [k for k in doc["sweeps"] if k.endswith("/two_viewpoints")]
    lines += ["| r | " + " | ".join(k.split("/")[0] for k in keys) + " |", "|---|" + "---|" * len(keys)]
    for i, frac in enumerate(doc["params"]["fractions"]):
        cells = []
        for k in keys:
            row = dict(zip(doc["sweep_columns"], doc["sweeps"][k]["peak_of_max"][i], strict=True))
            cells.append(
                f"{row['glass_mae_m']} / {row['glass_delta_1_05']} / {row['glass_nearer_background']}; "
                f"{row['non_glass_mae_m']}"
            )
        lines.append(f"| {frac} | " + " | ".join(cells) + " |")
    lines += ["", "Glass-ray diagnostics (raw samples):", ""]
    for key, d in doc["diagnostics"].items():
        lines.append(f"- {key}: " + ", ".join(f"{k} {v}" for k, v in d.items()))
    lines += ["", f"Timings (wall, CPU s): {doc['timings']}; load average {doc['params']['load_average_1_5_15']}.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
