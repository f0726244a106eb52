#!/usr/bin/env python3
"""Study: normalise each pixel's ray over its hypotheses inside the workspace, not over all of the viewpoint's.

Each viewpoint's depth hypotheses span the nearest to the farthest workspace point it sees, but a single pixel's
ray is inside the workspace box for only about three quarters of them, and fusion (eq. 1) never reads the rest.
Skipping them would save about a quarter of the cost kernel (docs/dlv.md, "The next lever"), but eq. 3 and the
per-ray distribution normalise over all of a ray's hypotheses, so the values would change. This measures that
other reading's accuracy before anyone builds its speed:

* the benchmark's scenes, viewpoints, grid and headline configuration (``glassloc_sim.benchmarks.dlv``): the
  glass-free scene_a (plane and box) and scene_a with its glass, two viewpoints at 320^2, spp 16, seeds as the
  benchmark;
* the same ray differences (one build per scene) fused twice: normalised over the viewpoint's hypotheses (now),
  and over the ray's hypotheses inside the box grown by one voxel, plus one hypothesis either side (the
  trilinear reads at the box edge); hypotheses outside get likelihood 0;
* for ``ray_distribution`` with the headline cost window and for ``eq3`` as printed: the plane's
  within-resolution fractions (textured pixels, the benchmark's definition with its measured render noise) and
  the glass scores of the benchmark (``_glass_scores``).

Writes ``OUT/study_dlv_ray_range.json`` and ``.md``. About 6 min here (2 cores): renders ~3.5 min, builds and
fusions ~2.5 min. ``.venv/bin/python scripts/study_dlv_ray_range.py [--out docs/benchmarks] [--cache DIR]``.
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import numpy as np  # noqa: E402
import torch  # noqa: E402

import glassloc_ros  # noqa: E402, F401  (OMP policy before torch's threads start)
from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv, fuse_cost_volumes  # noqa: E402
from glassloc_ros.dlv.cost import CostVolume, aggregate  # noqa: E402
from glassloc_ros.dlv.synthetic import look_at  # noqa: E402
from glassloc_ros.lightfield import LightFieldCamera  # noqa: E402
from glassloc_sim.benchmarks.dlv import (  # noqa: E402
    COST_WINDOW,
    EYES,
    NORMALISATION,
    TARGET,
    WORKSPACE,
    _glass_ray_voxels,
    _glass_scores,
    _scene_a_path,
    _seen_by_both,
    _within_resolution,
    scene_voxel_labels,
    textured_pixels,
)

SPP = 16
RENDER_NOISE = 0.0152  # the benchmark's measured noise of these renders (params plane_simulator.render_noise)


class WorkspaceRangeCost(CostVolume):
    """A cost volume whose along-ray likelihood uses only the hypotheses in ``inside`` (K, H, W) bool."""

    inside: torch.Tensor

    def normalised(self, mode: str = "eq3", window_px: int = 1) -> torch.Tensor:
        S = aggregate(self.S, window_px)
        m = self.inside
        top = torch.where(m, S, torch.full_like(S, -torch.inf)).max(dim=0, keepdim=True).values
        num = torch.where(m, top - S, torch.zeros_like(S))
        total = num.sum(0, keepdim=True) if mode == "ray_distribution" else torch.where(m, S, 0.0).sum(0, keepdim=True)
        safe = torch.where(total > 0, total, torch.ones_like(total))
        return torch.where(total > 0, num / safe, torch.zeros_like(S))


def in_workspace(lf, hyp, grow_m: float) -> torch.Tensor:
    """(K, H, W) bool: hypothesis k of pixel (v, u) lies in the workspace box grown by ``grow_m``, or next to one."""
    cam = lf.camera
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    rays = (
        np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], axis=-1) @ lf.T_world_cam[:3, :3].T
    )
    pts = lf.T_world_cam[:3, 3] + rays[:, :, None, :] * hyp.depths[None, None, :, None]  # (H, W, K, 3)
    lo, hi = np.asarray(WORKSPACE[0]) - grow_m, np.asarray(WORKSPACE[1]) + grow_m
    inside = np.all((pts >= lo) & (pts <= hi), axis=-1)
    inside[..., 1:] |= inside[..., :-1].copy()
    inside[..., :-1] |= inside[..., 1:].copy()
    return torch.from_numpy(np.ascontiguousarray(inside.transpose(2, 0, 1)))


def workspace_range(costs, lfs, grow_m: float) -> list[CostVolume]:
    out = []
    for cv, lf in zip(costs, lfs, strict=True):
        ranged = WorkspaceRangeCost(**{k: getattr(cv, k) for k in cv.__dataclass_fields__})
        ranged.inside = in_workspace(lf, cv.hypotheses, grow_m)
        out.append(ranged)
    return out


def render(include_glass: bool, cache: Path | None):
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    path = cache / f"scene_a_{'glass' if include_glass else 'noglass'}_320_{SPP}.pkl" if cache else None
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    spec, cam = load_scene(_scene_a_path()), LightFieldCamera()
    lfs, gts = [], []
    for i, eye in enumerate(EYES):
        print(f"rendering scene_a{'' if include_glass else ' without glass'}, viewpoint {i + 1}/2", flush=True)
        lf, gt = render_lightfield(spec, cam, look_at(eye, TARGET), spp=SPP, seed=i, include_glass=include_glass)
        lfs.append(lf)
        gts.append(gt)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps((lfs, gts)))
    return lfs, gts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks")
    ap.add_argument("--cache", type=Path, default=None, help="keep the renders here (pickles) for reruns")
    args = ap.parse_args()
    t0 = time.perf_counter()
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    grow = grid.voxel_size_m
    doc = {"study": "dlv_ray_range", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "spp": SPP,
           "grid_shape": list(grid.shape), "grow_m": grow, "rows": []}  # fmt: skip
    plane_lfs, plane_gts = render(False, args.cache)
    glass_lfs, glass_gts = render(True, args.cache)
    c = plane_lfs[0].camera.centre
    textured = textured_pixels(plane_lfs[0].centre_view.mean(axis=-1), RENDER_NOISE)
    depth = plane_gts[0].depth[c, c].astype(np.float64)
    both = _seen_by_both(plane_lfs, depth)
    res_m = plane_lfs[0].camera.depth_resolution(0.5)
    from glassloc_sim.scenes.spec import load_scene

    labels = scene_voxel_labels(grid, glass_gts, load_scene(_scene_a_path()))
    for norm, window in ((NORMALISATION, COST_WINDOW), ("eq3", 1)):
        cfg = DLVConfig(normalisation=norm, cost_window_px=window)
        plane_costs = build_dlv(plane_lfs, grid, cfg, keep_cost_volumes=True).cost_volumes
        glass_res = build_dlv(glass_lfs, grid, cfg, keep_cost_volumes=True)
        glass_rays = _glass_ray_voxels(grid, glass_lfs[0], glass_gts[0], glass_res.hypotheses[0])
        readings = {
            "viewpoint": (plane_costs, glass_res.cost_volumes),
            "workspace": (workspace_range(plane_costs, plane_lfs, grow), workspace_range(glass_res.cost_volumes,
                                                                                         glass_lfs, grow)),
        }  # fmt: skip
        for reading, (pc, gc) in readings.items():
            one = fuse_cost_volumes(pc[:1], plane_lfs[:1], grid, cfg)
            two = fuse_cost_volumes(pc, plane_lfs, grid, cfg)
            glass = _glass_scores(fuse_cost_volumes(gc, glass_lfs, grid, cfg), labels, glass_lfs[0], glass_gts[0],
                                  glass_rays)  # fmt: skip
            row = {
                "normalisation": norm,
                "cost_window_px": window,
                "ray_range": reading,
                "hypotheses_used": round(float(np.mean([float(cv.inside.float().mean()) for cv in pc])), 4)
                if reading == "workspace" else 1.0,
                "plane_single_textured": round(_within_resolution(one.volume, grid, plane_lfs[0], depth, textured,
                                                                  res_m), 4),
                "plane_fused_textured": round(_within_resolution(two.volume, grid, plane_lfs[0], depth,
                                                                 textured & both, res_m), 4),
                **{k: round(v, 4) if isinstance(v, float) else v for k, v in glass.items() if k != "est"},
            }  # fmt: skip
            doc["rows"].append(row)
            print(row, flush=True)
        del plane_costs, glass_res
    doc["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "study_dlv_ray_range.json").write_text(json.dumps(doc, indent=1))
    keys = ["normalisation", "cost_window_px", "ray_range", "hypotheses_used", "plane_single_textured",
            "plane_fused_textured", "voxel_auc", "voxel_auc_glass_rays", "rmse_m", "mae_m", "delta_1_05",
            "argmax_nearer_background"]  # fmt: skip
    lines = [f"### study_dlv_ray_range ({doc['date']}, `scripts/study_dlv_ray_range.py`, {doc['seconds']} s)", "",
             "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]  # fmt: skip
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in doc["rows"]]
    (args.out / "study_dlv_ray_range.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out / 'study_dlv_ray_range.json'} and .md", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
