#!/usr/bin/env python3
"""Study: the glass cue with the fixed table's and tray's outlines left out (``cue_static_edge_px``).

For each scene spec and each state a run passes through (all objects, then each object taken away in turn):
render it from the launch file's capture viewpoints as the graph renders a capture and pass each light field
through the lenslet encoding and decoding of the graph's capture path (``protocol.offline.deployed_light_fields``
with ``lenslet``; ``--direct``: the renders as they are), compute the ray differences once, and fuse them under
the launch file's build with ``cue_static_edge_px`` = each of EDGES (0: the build as shipped), the fixed scene
from config/world.yaml. Per state and setting:

* the launch file's column finder against the state's objects, as in ``studies/dlv_viewpoint_sets.py``: an object
  is found when an upright or flat column lies within 5 cm of it (each column once); a column matching none is a
  ghost;
* the cue's voxel AUC over every box voxel above the table (the DLV benchmark's ``deployed_voxel_auc`` classes);
* on the shipped build's columns, the same counts for the columns the detector keeps as targets with
  ``column_edge_margin_m`` = each of MARGINS (centre at least that far inside the detector's workspace).

Each spec's record goes to ``CACHE/lenslet/<spec>.json`` (``--direct``: ``CACHE/direct/``; a rerun skips specs
already there), the summary to ``OUT/dlv_static_edges.json`` and ``.md``, and a picture of the first spec's masks
to ``OUT/dlv_static_edges_masks.png``. About 4-5 min per spec at nice 19 beside two protocol graphs on 2 cores.
``.venv/bin/python studies/dlv_static_edges.py SPEC.yaml ... [--out docs/studies/results] [--cache
out/dlv_static_edges]``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import numpy as np  # noqa: E402
import spec_records  # noqa: E402  (studies/spec_records.py: the shared command line and cache)

import glassloc_ros  # noqa: E402, F401  (OMP policy before torch's threads start)

EDGES = (0, 2, 3, 4)
MARGINS = (0.02, 0.03, 0.04, 0.05)  # the detector's column_edge_margin_m, scored on the shipped build's columns
MATCH_M = 0.05


def _states(spec):
    yield "all", spec
    if len(spec.objects) > 1:
        for k, o in enumerate(spec.objects):
            yield f"without_{o.name}_{k}", dataclasses.replace(spec, objects=[x for x in spec.objects if x is not o])


def spec_record(spec, picture: Path | None = None, *, lenslet: bool = True) -> dict:
    """Columns and AUC of every state and EDGES setting for one scene spec (see the module's docstring)."""
    from glassloc_ros.dlv import build_dlv, fuse_cost_volumes
    from glassloc_ros.dlv.evaluation import roc_auc
    from glassloc_ros.grasp import LikelihoodVolume
    from glassloc_ros.grasp.columns import find_columns
    from glassloc_ros.world import load_world
    from glassloc_sim.benchmarks.dlv import glass_auc_labels
    from glassloc_sim.protocol.graph import deployed_perception, dlv_config
    from glassloc_sim.protocol.offline import deployed_camera_and_grid, deployed_detector_config, deployed_light_fields

    d = deployed_perception()
    _, grid = deployed_camera_and_grid(d)
    cfg = dlv_config(d["dlv"])
    det = deployed_detector_config()
    boxes = load_world().static_boxes()
    rec = {"states": {}}
    for state, s in _states(spec):
        lfs = deployed_light_fields(s, lenslet=lenslet)
        costs = build_dlv(
            lfs, grid, dataclasses.replace(cfg, cue_static_edge_px=0), keep_cost_volumes=True
        ).cost_volumes
        pos, neg = glass_auc_labels(grid, s)
        out = {"objects": [(o.name, [float(v) for v in o.pose.position[:2]]) for o in s.objects], "edges": {}}
        for px in EDGES:
            res = fuse_cost_volumes(costs, lfs, grid, dataclasses.replace(cfg, cue_static_edge_px=px),
                                    static_boxes=boxes)  # fmt: skip
            vol = LikelihoodVolume(res.volume, grid.T_world_grid, grid.voxel_size_m, grid.frame_id)
            cols = [c for c in find_columns(vol, table_height_m=det.table_height_m, config=det.columns)
                    if c.upright or c.flat]  # fmt: skip
            out["edges"][str(px)] = {
                "auc": round(roc_auc(res.volume[pos], res.volume[neg]), 4) if pos.any() else None,
                "columns": [[round(c.xy[0], 3), round(c.xy[1], 3), "flat" if c.flat else "upright"] for c in cols],
            }
        rec["states"][state] = out
        if picture is not None and state == "all":
            _picture(lfs, boxes, EDGES[1], picture)
    return rec


def _picture(lfs, boxes, px: int, path: Path) -> None:
    """Each capture's centre view with the masked pixels in green (``px``), side by side."""
    import cv2

    from glassloc_ros.dlv.static_edges import static_edge_mask

    tiles = []
    for lf in lfs:
        img = (np.clip(lf.views[lf.camera.centre, lf.camera.centre], 0, 1)[..., ::-1] * 255).astype(np.uint8)
        img[static_edge_mask(lf.camera, lf.T_world_cam, boxes, px)] = (60, 220, 60)
        tiles.append(cv2.resize(img, (3 * img.shape[1], 3 * img.shape[0]), interpolation=cv2.INTER_NEAREST))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate(tiles, axis=1))


def score(state: dict, px: str, margin: float = 0.0, box=None) -> dict:
    """Found / missed / ghost counts of one setting's columns against the state's objects; ``margin`` > 0: only
    the columns the detector's ``column_edge_margin_m`` keeps as targets (centre that far inside ``box``, the
    detector's workspace (min, max))."""
    from glassloc_ros.grasp.columns import inside_margin

    cols = state["edges"][px]["columns"]
    if margin > 0 and cols:
        cols = [c for c, keep in zip(cols, inside_margin([c[:2] for c in cols], *box, margin), strict=True) if keep]
    used, missed = set(), []
    for name, xy in state["objects"]:
        dist = [np.hypot(c[0] - xy[0], c[1] - xy[1]) for c in cols]
        j = int(np.argmin(dist)) if dist else -1
        if j >= 0 and dist[j] < MATCH_M and j not in used:
            used.add(j)
        else:
            missed.append(name)
    return {"found": len(state["objects"]) - len(missed), "missed": missed,
            "ghosts": [c for i, c in enumerate(cols) if i not in used]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from glassloc_sim.protocol.offline import deployed_detector_config
    from glassloc_sim.scenes.spec import load_scene

    ap = spec_records.parser(__doc__, "dlv_static_edges")
    ap.add_argument("--direct", action="store_true", help="the renders, not passed through the lenslet capture path")
    a = ap.parse_args(argv)
    cache = a.cache / ("direct" if a.direct else "lenslet")  # one cache per capture path
    cache.mkdir(parents=True, exist_ok=True)
    records = {}
    for i, f in enumerate(a.specs):
        pic = a.out / "dlv_static_edges_masks.png" if i == 0 else None
        make = lambda f=f, pic=pic: spec_record(load_scene(f), pic, lenslet=not a.direct)  # noqa: E731
        records[f.stem] = spec_records.cached(cache / f"{f.stem}.json", make, f"{f.stem}: rendering and fusing")
    per_state = {f"{s}/{st}": {px: score(r["states"][st], px) for px in map(str, EDGES)} for s, r in records.items()
                 for st in r["states"]}  # fmt: skip
    summary = {}
    for px in map(str, EDGES):
        aucs = [r["states"][st]["edges"][px]["auc"] for r in records.values() for st in r["states"]]
        aucs = [x for x in aucs if x is not None]
        summary[px] = {
            "states": len(per_state),
            "objects": sum(v[px]["found"] + len(v[px]["missed"]) for v in per_state.values()),
            "found": sum(v[px]["found"] for v in per_state.values()),
            "ghosts": sum(len(v[px]["ghosts"]) for v in per_state.values()),
            "auc_mean": round(float(np.mean(aucs)), 3),
        }
    det = deployed_detector_config()
    box = (det.workspace_min, det.workspace_max)
    margins = {}
    for m in MARGINS:
        scored = [score(r["states"][st], "0", m, box) for r in records.values() for st in r["states"]]
        margins[str(m)] = {"found": sum(v["found"] for v in scored), "ghosts": sum(len(v["ghosts"]) for v in scored),
                           "missed": [n for v in scored for n in v["missed"]]}  # fmt: skip
    a.out.mkdir(parents=True, exist_ok=True)
    doc = {"summary": summary, "edge_margin": margins, "per_state": per_state, "specs": [str(f) for f in a.specs],
           "lenslet": not a.direct}  # fmt: skip
    (a.out / "dlv_static_edges.json").write_text(json.dumps(doc, indent=1))
    lines = ["| cue_static_edge_px | states | objects found | ghosts | voxel AUC (mean over states) |",
             "|---|---|---|---|---|"]  # fmt: skip
    for px, v in summary.items():
        lines.append(f"| {px} | {v['states']} | {v['found']} / {v['objects']} | {v['ghosts']} | {v['auc_mean']} |")
    n = summary["0"]["objects"]
    lines += ["", "| column_edge_margin_m (edge 0) | targets found | ghost targets |", "|---|---|---|"]
    lines += [f"| {m} | {v['found']} / {n} | {v['ghosts']} |" for m, v in margins.items()]
    lines += ["", "| state | " + " | ".join(f"edge {px}: missed; ghosts" for px in map(str, EDGES)) + " |",
              "|---|" + "---|" * len(EDGES)]  # fmt: skip
    for key, v in per_state.items():
        if any(v[px]["missed"] or v[px]["ghosts"] for px in v):
            cells = [f"{', '.join(v[px]['missed']) or '-'}; {len(v[px]['ghosts'])}" for px in map(str, EDGES)]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
    (a.out / "dlv_static_edges.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
