#!/usr/bin/env python3
"""Study: what limits the DLV's glass discrimination (voxel ROC AUC) on a rendered scene, and what does not help.

Renders ``--scene`` (default the paper's scene A) from up to six viewpoints around the objects at a reduced size
(7x7 views of ``--width``^2, spp 8), computes each viewpoint's ray differences once and fuses them under
variants: the along-ray likelihood f(s) (eq. 3 as printed, the per-ray distribution option, and sharper
choices: powers of the eq.-3 numerator, a soft-min with a temperature), eq.-1 sum vs mean/geometric/min
fusion, and 1/2/4/6 viewpoints. The AUC is the benchmark's ("within 1 cm of glass" vs "free space >= 2 cm from every
surface") on voxels seen by any viewpoint and, separately, on voxels seen by all of them (that removes the
coverage effect: voxels seen by more viewpoints get larger sums whatever they hold).

Writes ``OUT/dlv_glass.json`` and ``.md``. About 6 minutes on 2 cores at the defaults. Usage:
``studies/dlv_glass.py [--out docs/studies/results] [--width 128] [--voxel 0.004]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import numpy as np  # noqa: E402
import torch  # noqa: E402

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid  # noqa: E402
from glassloc_ros.dlv.builder import hypotheses_for  # noqa: E402
from glassloc_ros.dlv.cost import normalise, ray_difference_volume  # noqa: E402
from glassloc_ros.dlv.evaluation import roc_auc  # noqa: E402
from glassloc_ros.dlv.fusion import ViewProjection, fuse  # noqa: E402
from glassloc_ros.dlv.synthetic import look_at  # noqa: E402
from glassloc_ros.lightfield import LightFieldCamera  # noqa: E402
from glassloc_sim.benchmarks.dlv import EYES as BENCH_EYES  # noqa: E402
from glassloc_sim.benchmarks.dlv import TARGET, WORKSPACE, scene_voxel_labels  # noqa: E402

# The benchmark's two viewpoints first, then four more around the objects.
EYES = (*BENCH_EYES, [0.12, 0.10, 0.46], [0.12, -0.10, 0.46], [0.0, 0.18, 0.42], [0.0, -0.18, 0.42])


def likelihood(S: torch.Tensor, kind: str, p: float) -> torch.Tensor:
    """Along-ray likelihood variants of a (K, H, W) cost; the printed eq. 3 and the option come from the core."""
    if kind in ("eq3", "ray_distribution"):
        return normalise(S, kind)
    top, bot = S.max(0, keepdim=True).values, S.min(0, keepdim=True).values
    if kind == "power":  # (max - S)^p per-ray distribution: p > 1 sharpens around the best match
        num = (top - S).clamp(min=0) ** p
    elif kind == "softmin":  # exp(-(S - min) / (p * range)): temperature as a fraction of the ray's cost range
        num = torch.exp(-(S - bot) / (p * (top - bot).clamp(min=1e-12)))
    else:
        raise ValueError(kind)
    total = num.sum(0, keepdim=True)
    return torch.where(total > 0, num / total.clamp(min=1e-30), torch.zeros_like(S))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "config/scenes/scene_a.yaml"))
    ap.add_argument("--out", default=str(ROOT / "docs/studies/results"))
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--voxel", type=float, default=0.004)
    ap.add_argument("--spp", type=int, default=8)
    args = ap.parse_args()
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    torch.manual_seed(1234)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = load_scene(args.scene)
    w = args.width
    cam = LightFieldCamera.scaled(w)
    t0 = time.perf_counter()
    lfs, gts = [], []
    for i, eye in enumerate(EYES):
        print(f"[study] rendering viewpoint {i + 1}/{len(EYES)} ({w}x{w}, spp {args.spp})", flush=True)
        lf, gt = render_lightfield(spec, cam, look_at(eye, TARGET), spp=args.spp, seed=i, capture_id=f"v{i}")
        lfs.append(lf)
        gts.append(gt)
    grid = WorkspaceGrid.from_box(*WORKSPACE, args.voxel)
    labels = scene_voxel_labels(grid, gts, spec)
    cfg = DLVConfig()
    costs, crude = [], []
    for i, lf in enumerate(lfs):
        print(f"[study] ray differences of viewpoint {i + 1}/{len(lfs)}", flush=True)
        hyp = hypotheses_for(lf, grid, cfg)
        costs.append((ray_difference_volume(lf, hyp, keep_squares=False), hyp))
        # The crude plane sweep (the baseline): whole-pixel shifts, no phase shift (same ray difference otherwise).
        crude.append((ray_difference_volume(lf, hyp, keep_squares=False, integer_shifts=True), hyp))

    def per_view(kind: str, p: float) -> list[tuple[np.ndarray, np.ndarray]]:
        views = []
        source = crude if kind.startswith("crude ") else costs
        kind = kind.removeprefix("crude ")
        for (cv, hyp), lf in zip(source, lfs, strict=True):
            vol, seen = fuse([likelihood(cv.S, kind, p)], [ViewProjection(lf.camera, lf.T_world_cam, hyp)], grid)
            views.append((vol, seen > 0))
        return views

    def aucs(L: np.ndarray, mask: np.ndarray) -> float:
        return round(roc_auc(L[labels.positive & mask], L[labels.negative & mask]), 4)

    rows = []
    variants = [("crude eq3", 1), ("crude ray_distribution", 1), ("eq3", 1), ("ray_distribution", 1)]
    variants += [("power", 2), ("power", 4), ("power", 8), ("softmin", 0.3), ("softmin", 0.1)]
    for kind, p in variants:
        print(f"[study] fusing f = {kind} {p}", flush=True)
        views = per_view(kind, p)
        for n in (1, 2, 4, 6):
            V = np.stack([v for v, _ in views[:n]])
            seen = np.stack([s for _, s in views[:n]])
            fusions = {"sum": V.sum(0)}
            if kind in ("eq3", "ray_distribution") and n > 1:  # the fusion variants on the method's own costs
                cnt = np.maximum(seen.sum(0), 1)
                fusions["mean"] = V.sum(0) / cnt
                fusions["geometric"] = np.exp(np.where(seen, np.log(V + 1e-6), 0.0).sum(0) / cnt)
                fusions["min"] = np.where(seen, V, np.inf).min(0)
            for fusion, L in fusions.items():
                rows.append({
                    "f": kind if "eq3" in kind or "ray_distribution" in kind else f"{kind} {p}",
                    "viewpoints": n, "fusion": fusion,
                    "auc_seen_by_any": aucs(L, seen.any(0)), "auc_seen_by_all": aucs(L, seen.all(0)),
                })  # fmt: skip
    result = {
        "scene": spec.name, "views": f"7x7 of {w}x{w}", "spp": args.spp, "voxel_m": args.voxel,
        "positive_voxels": int(labels.positive.sum()), "negative_voxels": int(labels.negative.sum()),
        "seconds": round(time.perf_counter() - t0, 1), "rows": rows,
    }  # fmt: skip
    (out / "dlv_glass.json").write_text(json.dumps(result, indent=1))
    lines = ["| f(s) | viewpoints | fusion | AUC (seen by any) | AUC (seen by all) |", "|---|---|---|---|---|"]
    lines += [
        f"| {r['f']} | {r['viewpoints']} | {r['fusion']} | {r['auc_seen_by_any']} | {r['auc_seen_by_all']} |"
        for r in rows
    ]
    (out / "dlv_glass.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
