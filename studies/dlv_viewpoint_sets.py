#!/usr/bin/env python3
"""Study: how many ring viewpoints the simulated graph captures from.

For each scene spec: render it from the six ``ring_*`` viewpoints as the graph renders a capture (the launch
file's camera, spp and depths; ``protocol.graph.deployed_perception``), compute the ray differences once, and
fuse each viewpoint set of the DLV benchmark (``benchmarks.dlv.DEPLOYED_SETS``, less the left/right pair) under
the launch file's build (``fusion: nofit``, ``cost_window_px: 3``, ``cue_min_views: 2``). Per set:

* the cue's voxel AUC over every box voxel above the table (positives within 1 cm of glass, negatives at least
  2 cm from it: the DLV benchmark's ``deployed_voxel_auc`` classes);
* the launch file's column finder (``grasp_detector``'s ``columns`` settings) against the spec's objects: an
  object is found when an upright or flat column lies within 5 cm of its position (each column once), a column
  matching none is a ghost, and a spoon found as upright (or a cup as flat) is the wrong kind.

Each spec's record is written to ``CACHE/<spec>.json`` (a rerun skips specs already there); the summary to
``OUT/dlv_viewpoint_sets.json`` and ``.md``. About 2 min per spec here (2 cores, niced beside two protocol
graphs). ``.venv/bin/python studies/dlv_viewpoint_sets.py SPEC.yaml ... [--out docs/studies/results]
[--cache out/dlv_viewpoint_sets]``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import numpy as np  # noqa: E402
import spec_records  # noqa: E402  (studies/spec_records.py: the shared command line and cache)

import glassloc_ros  # noqa: E402, F401  (OMP policy before torch's threads start)

MATCH_M = 0.05


def spec_record(spec) -> dict:
    """AUC and columns of every viewpoint set for one scene spec (see the module's docstring)."""
    from glassloc_ros.dlv import build_dlv, fuse_cost_volumes
    from glassloc_ros.dlv.evaluation import roc_auc
    from glassloc_ros.grasp import LikelihoodVolume
    from glassloc_ros.grasp.columns import find_columns
    from glassloc_ros.world import load_world
    from glassloc_sim.benchmarks.dlv import DEPLOYED_SETS, glass_auc_labels
    from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world
    from glassloc_sim.protocol.graph import deployed_perception, dlv_config
    from glassloc_sim.protocol.offline import deployed_camera_and_grid, deployed_detector_config
    from glassloc_sim.render import render_lightfield

    d = deployed_perception()
    cam, grid = deployed_camera_and_grid(d)
    cfg, columns = dlv_config(d["dlv"]), deployed_detector_config().columns
    sets = {k: v for k, v in DEPLOYED_SETS.items() if k != "two_current"}
    names = list(dict.fromkeys(n for s in sets.values() for n in s))
    poses = named_viewpoints_world(names)
    t = time.perf_counter()
    lfs = {
        n: render_lightfield(spec, cam, poses[n], spp=d["camera"]["spp"], seed=i, ground_truth=False, capture_id=n)[0]
        for i, n in enumerate(names)
    }
    costs = dict(zip(names, build_dlv(list(lfs.values()), grid, cfg, keep_cost_volumes=True).cost_volumes, strict=True))
    pos, neg = glass_auc_labels(grid, spec)
    rec = {
        "objects": [(o.name, [float(v) for v in o.pose.position[:2]]) for o in spec.objects],
        "render_s": round(time.perf_counter() - t, 1),
        "sets": {},
    }
    for k, members in sets.items():
        res = fuse_cost_volumes(
            [costs[n] for n in members], [lfs[n] for n in members], grid, cfg, static_boxes=load_world().static_boxes()
        )
        vol = LikelihoodVolume(res.volume, grid.T_world_grid, grid.voxel_size_m, grid.frame_id)
        cols = find_columns(vol, config=columns)
        rec["sets"][k] = {
            "auc": round(roc_auc(res.volume[pos], res.volume[neg]), 4),
            "columns": [
                {
                    "xy": [round(c.xy[0], 3), round(c.xy[1], 3)],
                    "up": c.upright,
                    "flat": c.flat,
                    "h": round(c.height_m, 3),
                    "sup": round(c.support, 3),
                }
                for c in cols
            ],
        }
    return rec


def score(rec: dict, set_name: str) -> dict:
    """Found / missed / ghost / wrong-kind counts of one set's columns against the record's objects."""
    cols = [c for c in rec["sets"][set_name]["columns"] if c["up"] or c["flat"]]
    used, missed, wrong = set(), [], []
    for name, xy in rec["objects"]:
        dist = [np.hypot(c["xy"][0] - xy[0], c["xy"][1] - xy[1]) for c in cols]
        j = int(np.argmin(dist)) if dist else -1
        if j >= 0 and dist[j] < MATCH_M and j not in used:
            used.add(j)
            if (name == "spoon") != cols[j]["flat"]:
                wrong.append(name)
        else:
            missed.append(name)
    return {"found": len(rec["objects"]) - len(missed), "missed": missed, "ghosts": len(cols) - len(used),
            "wrong_kind": wrong}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from glassloc_sim.scenes.spec import load_scene

    a = spec_records.parser(__doc__, "dlv_viewpoint_sets").parse_args(argv)
    a.cache.mkdir(parents=True, exist_ok=True)
    records = {}
    for f in a.specs:
        make = lambda f=f: spec_record(load_scene(f))  # noqa: E731
        records[f.stem] = spec_records.cached(a.cache / f"{f.stem}.json", make, f"{f.stem}: rendering and fusing")
    set_names = list(next(iter(records.values()))["sets"])
    per_spec = {s: {k: {"auc": r["sets"][k]["auc"], **score(r, k)} for k in set_names} for s, r in records.items()}
    summary = {}
    for k in set_names:
        rows = [per_spec[s][k] for s in records]
        summary[k] = {
            "auc_mean": round(float(np.mean([r["auc"] for r in rows])), 3),
            "auc_min": round(float(min(r["auc"] for r in rows)), 3),
            "objects": sum(len(records[s]["objects"]) for s in records),
            "found": sum(r["found"] for r in rows),
            "ghosts": sum(r["ghosts"] for r in rows),
            "wrong_kind": sum(len(r["wrong_kind"]) for r in rows),
        }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "dlv_viewpoint_sets.json").write_text(json.dumps({"summary": summary, "per_spec": per_spec}, indent=1))
    lines = ["| set | voxel AUC mean (min) | objects found | ghosts | wrong kind |", "|---|---|---|---|---|"]
    for k, v in summary.items():
        lines.append(f"| {k} | {v['auc_mean']:.3f} ({v['auc_min']:.3f}) | {v['found']} of {v['objects']} | "
                     f"{v['ghosts']} | {v['wrong_kind']} |")  # fmt: skip
    (a.out / "dlv_viewpoint_sets.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
