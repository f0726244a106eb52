#!/usr/bin/env python3
"""Study: normalise each pixel's ray over its hypotheses inside the workspace, not over all of the viewpoint's.

Each viewpoint's depth hypotheses span the nearest to the farthest workspace point it sees, but a single pixel's
ray is inside the workspace box for only about three quarters of them, and fusion (eq. 1) never reads the rest.
``DLVConfig.ray_range = "workspace"`` skips them in the cost kernel and normalises each ray over its own range
(``glassloc_ros.dlv.ray_range``, ``cost.normalise``). This measures that reading's accuracy against the default:

* the benchmark's scenes, viewpoints, grid and headline configuration (``glassloc_sim.benchmarks.dlv``): the
  glass-free scene_a (plane and box) and scene_a with its glass, two viewpoints at 320^2, spp 16, seeds as the
  benchmark;
* each scene built with ``ray_range`` "viewpoint" and "workspace", and the workspace build also fused without the
  K / n factor of the normalisation (``workspace_unscaled``: each ray's in-workspace part sums to 1 on its own);
* for ``ray_distribution`` with the headline cost window and for ``eq3`` as printed: the plane's
  within-resolution fractions (textured pixels, the benchmark's definition with its measured render noise) and
  the glass scores of the benchmark (``_glass_scores``).

Writes ``OUT/dlv_ray_range.json`` and ``.md``. About 6 min here (2 cores): renders ~3.5 min, builds and
fusions ~2.5 min. ``.venv/bin/python studies/dlv_ray_range.py [--out docs/studies/results] [--cache DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from glassloc_ros.dlv.cost import CostVolume  # noqa: E402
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


class Unscaled(CostVolume):
    """The workspace reading without the K / n factor of ``cost.normalise`` (each ray's hypotheses inside the
    workspace sum to 1 on their own): the first version of this study, kept as a row to show what the factor does."""

    def normalised(self, mode: str = "eq3", window_px: int = 1) -> torch.Tensor:
        lo, hi = self.ray_range
        n = torch.from_numpy(np.clip(hi - lo, 1, None).astype(np.float32))
        return super().normalised(mode, window_px) * (self.hypotheses.count / n)


def unscaled(costs: list[CostVolume]) -> list[CostVolume]:
    return [Unscaled(**{k: getattr(cv, k) for k in cv.__dataclass_fields__}) for cv in costs]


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
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "results")
    ap.add_argument("--cache", type=Path, default=None, help="keep the renders here (pickles) for reruns")
    args = ap.parse_args()
    t0 = time.perf_counter()
    grid = WorkspaceGrid.from_box(*WORKSPACE, 0.002)
    doc = {"study": "dlv_ray_range", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "spp": SPP,
           "grid_shape": list(grid.shape), "rows": []}  # fmt: skip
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
        readings = {}
        for ray_range in ("viewpoint", "workspace"):
            rcfg = dataclasses.replace(cfg, ray_range=ray_range)
            plane_costs = build_dlv(plane_lfs, grid, rcfg, keep_cost_volumes=True).cost_volumes
            glass_res = build_dlv(glass_lfs, grid, rcfg, keep_cost_volumes=True)
            readings[ray_range] = (plane_costs, glass_res.cost_volumes)
        readings["workspace_unscaled"] = tuple(unscaled(c) for c in readings["workspace"])
        glass_rays = _glass_ray_voxels(grid, glass_lfs[0], glass_gts[0], glass_res.hypotheses[0])
        for reading, (pc, gc) in readings.items():
            one = fuse_cost_volumes(pc[:1], plane_lfs[:1], grid, cfg)
            two = fuse_cost_volumes(pc, plane_lfs, grid, cfg)
            glass = _glass_scores(fuse_cost_volumes(gc, glass_lfs, grid, cfg), labels, glass_lfs[0], glass_gts[0],
                                  glass_rays)  # fmt: skip
            row = {
                "normalisation": norm,
                "cost_window_px": window,
                "ray_range": reading,
                "hypotheses_used": round(float(np.mean([cv.hypotheses_used for cv in pc])), 4),
                "plane_single_textured": round(_within_resolution(one.volume, grid, plane_lfs[0], depth, textured,
                                                                  res_m), 4),
                "plane_fused_textured": round(_within_resolution(two.volume, grid, plane_lfs[0], depth,
                                                                 textured & both, res_m), 4),
                **{k: round(v, 4) if isinstance(v, float) else v for k, v in glass.items() if k != "est"},
            }  # fmt: skip
            doc["rows"].append(row)
            print(row, flush=True)
        del readings, plane_costs, glass_res
    doc["seconds"] = round(time.perf_counter() - t0, 1)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "dlv_ray_range.json").write_text(json.dumps(doc, indent=1))
    keys = ["normalisation", "cost_window_px", "ray_range", "hypotheses_used", "plane_single_textured",
            "plane_fused_textured", "voxel_auc", "voxel_auc_glass_rays", "rmse_m", "mae_m", "delta_1_05",
            "argmax_nearer_background"]  # fmt: skip
    lines = [f"### dlv_ray_range ({doc['date']}, `studies/dlv_ray_range.py`, {doc['seconds']} s)", "",
             "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]  # fmt: skip
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in doc["rows"]]
    (args.out / "dlv_ray_range.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out / 'dlv_ray_range.json'} and .md", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
