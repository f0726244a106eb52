"""``glassloc-bench protocol``: the paper's grasp-success protocol over the simulated node graph.

Eight scenes (``config/scenes/``, or ``--scenes`` files/folders) x ``--runs`` runs (10, the paper's), each run
set up again with a seeded perturbation and picked until clear or until the trials reach the number of objects
(:mod:`glassloc_sim.protocol.runner`). ``--perception`` modes, on the same scenes and seeds:

- ``dlv``: the system (captures, DLV, LeNet + particle search, the ``pick`` action); no ground truth in the loop;
- ``gt-grasps``: grasps from the ground-truth meshes (an oracle: the ceiling that execution sets);
- ``gt-volume``: a glass-cue volume made from the ground-truth shapes, through the same detector and executor
  (an oracle: the ceiling that perception's volume sets);
- ``random``: random valid grasps in the workspace (the floor).

Metrics (per mode ``<mode>_<key>`` with ``-`` written ``_``; the unprefixed keys are the ``dlv`` mode's, the
system's): ``success_rate`` (successful trials / trials, the paper's measure), ``declutter_rate`` (objects on
the tray / objects placed on the table), ``trials``, ``runs``, ``planning_refusals`` (grasps refused before the
arm moved; never trials), ``idle_picks``, ``success_rate_<object>``, ``object_grasp_percentage_<scene>``,
``median_trial_s``, ``median_perception_s`` (downloads, decodes, DLV, detection; the camera's own time,
rendering in simulation, is ``median_camera_s``), ``wall_s``. The markdown adds the paper's Tables I and II
with the paper's numbers beside ours. Pictures (``protocol_files/``): an outcome strip per scene and mode, and
for failed ``dlv`` trials the grasp on the DLV with the true objects.

Every run's record is kept under ``--work`` (default ``out/protocol``): a stopped benchmark resumes where it
stopped (``--fresh`` starts over; ``--report-only`` reports the records there without running). One progress
line per trial.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from glassloc_ros.arm.description import config_dir
from glassloc_sim.protocol.runner import MODES, ORACLE_MODES, RunRecord, run_scene
from glassloc_sim.protocol.scenes import scene_files

#: The paper's Table I (object grasp percentage per scene) and Table II (success rate per object; trials).
PAPER_SCENES = {"scene_a": 0.70, "scene_b": 0.80, "scene_c": 1.0, "scene_d": 0.75, "scene_e": 0.87,
                "scene_f": 0.43, "scene_g": 1.0, "scene_h": 0.85}  # fmt: skip
PAPER_OBJECTS = {"toothbrush_holder": (60, 0.92), "wine_cup": (50, 0.82), "short_cup": (40, 0.65),
                 "tall_cup": (40, 0.88), "spoon": (30, 0.70)}  # fmt: skip
PAPER_OVERALL = (220, 0.81)


def add_arguments(p: argparse._ArgumentGroup) -> None:
    p.add_argument("--scenes", nargs="+", default=None, help="scene-spec files or folders (default config/scenes)")
    p.add_argument("--runs", type=int, default=10, help="runs per scene (the paper: 10)")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed (perturbations, random grasps)")
    p.add_argument("--perception", nargs="+", default=list(MODES), choices=MODES, help="modes to run")
    p.add_argument("--work", type=Path, default=Path("out/protocol"), help="run records (resume) and logs")
    p.add_argument("--fresh", action="store_true", help="ignore the records of earlier runs")
    p.add_argument("--max-attempts", type=int, default=20, help="ranked grasps tried per pick while refused")
    p.add_argument("--max-idle", type=int, default=2, help="picks in a row without a trial that end a run")
    p.add_argument("--keep-logs", action="store_true", help="keep each run's node logs and captures")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: report the records under --work (a mode or scene may have fewer runs)",
    )
    p.add_argument(
        "--param", action="append", default=[], metavar="NODE.NAME=YAML",
        help="change a node parameter of the simulated graph, e.g. grasp_detector.particles=100",
    )  # fmt: skip


def _graph_params(items: list[str]) -> dict[str, dict]:
    import yaml

    out: dict[str, dict] = defaultdict(dict)
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot or not node or not name:
            raise ValueError(f"--param {item!r}: expected NODE.NAME=VALUE")
        out[node][name] = yaml.safe_load(value)
    return dict(out)


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None], options=None) -> dict:
    opts = options or argparse.Namespace(
        scenes=None, runs=10, seed=0, perception=list(MODES), work=Path("out/protocol"), fresh=False,
        max_attempts=20, max_idle=2, keep_logs=False, param=[], report_only=False,
    )  # fmt: skip
    scenes = scene_files(opts.scenes or [config_dir() / "scenes"])
    runs = 1 if quick else int(opts.runs)
    if quick and not opts.scenes:
        scenes = scenes[:1]
    params = _graph_params(opts.param)
    t0 = time.monotonic()
    records: dict[str, list[RunRecord]] = {m: [] for m in opts.perception}
    for mode in opts.perception:
        for scene in scenes:
            for r in range(runs):
                work = opts.work / mode / scene.stem / f"run{r}"
                saved = work / "run.json"
                if saved.is_file() and not opts.fresh:
                    rec = RunRecord.from_json(json.loads(saved.read_text()))
                    if not rec.error and rec.seed is not None:
                        progress(f"{mode} {rec.scene} run {r}: resumed ({len(rec.trials)} trials, {rec.placed} placed)")
                        records[mode].append(rec)
                        continue
                if getattr(opts, "report_only", False):
                    continue
                if work.exists():
                    shutil.rmtree(work)
                rec = run_scene(scene, r, mode, seed=opts.seed, out_dir=work, progress=progress, graph_params=params,
                                max_attempts=opts.max_attempts, max_idle=opts.max_idle)  # fmt: skip
                if not opts.keep_logs and not rec.error:
                    shutil.rmtree(work / "captures", ignore_errors=True)
                records[mode].append(rec)
                progress(f"{mode} {rec.scene} run {r}: {rec.placed}/{len(rec.objects)} placed in {len(rec.trials)} "
                         f"trials, {rec.planning_refusals} refusals, {rec.wall_s:.0f} s"
                         + (f", error: {rec.error}" if rec.error else ""))  # fmt: skip
    metrics: dict[str, float] = {}
    for mode, recs in records.items():
        m = mode_metrics(recs)
        prefix = mode.replace("-", "_") + "_"
        metrics.update({prefix + k: v for k, v in m.items()})
        if mode == "dlv":
            metrics.update(m)
    metrics["wall_s"] = round(time.monotonic() - t0, 1)
    pictures(out_dir, records, progress)
    return {
        "params": {"scenes": [s.stem for s in scenes], "runs": runs, "seed": opts.seed, "modes": opts.perception,
                   "oracle_modes": [m for m in opts.perception if m in ORACLE_MODES],
                   "max_attempts": opts.max_attempts, "max_idle": opts.max_idle, "graph_params": params},
        "metrics": metrics,
        "markdown": tables(records),
    }  # fmt: skip


def mode_metrics(recs: list[RunRecord]) -> dict[str, float]:
    trials = [t for r in recs for t in r.trials]
    n = len(trials)
    ok = sum(t.success for t in trials)
    placed = sum(len(r.objects) for r in recs)
    out: dict[str, float] = {
        "success_rate": round(ok / n, 4) if n else 0.0,
        "declutter_rate": round(sum(r.placed for r in recs) / placed, 4) if placed else 0.0,
        "trials": n,
        "runs": len(recs),
        "run_errors": sum(bool(r.error) for r in recs),
        "planning_refusals": sum(r.planning_refusals for r in recs),
        "idle_picks": sum(r.idle_picks for r in recs),
    }
    by_obj: dict[str, list[bool]] = defaultdict(list)
    for t in trials:
        by_obj[t.object or "none"].append(t.success)
    for name, v in sorted(by_obj.items()):
        out[f"success_rate_{name}"] = round(sum(v) / len(v), 4)
        out[f"trials_{name}"] = len(v)
    by_scene: dict[str, list[RunRecord]] = defaultdict(list)
    for r in recs:
        by_scene[r.scene].append(r)
    for scene, rs in sorted(by_scene.items()):
        out[f"object_grasp_percentage_{scene}"] = round(sum(r.placed for r in rs) / sum(len(r.objects) for r in rs), 4)
    secs = [t.seconds for t in trials]
    perc = [p for r in recs for p in r.perception_s]
    cam = [p for r in recs for p in r.camera_s]
    out["median_trial_s"] = round(statistics.median(secs), 2) if secs else 0.0
    if perc:
        out["median_perception_s"] = round(statistics.median(perc), 2)
    if cam:
        out["median_camera_s"] = round(statistics.median(cam), 2)
    aucs = [a for r in recs for a in r.volume_auc]
    if aucs:  # the glass voxel AUC of the volumes the detector received (dlv mode)
        out["deployed_voxel_auc"] = round(statistics.mean(aucs), 4)
        out["deployed_voxel_auc_min"] = round(min(aucs), 4)
    out["median_run_wall_s"] = round(statistics.median([r.wall_s for r in recs]), 1) if recs else 0.0
    return out


def tables(records: dict[str, list[RunRecord]]) -> str:
    modes = list(records)
    m = {mode: mode_metrics(recs) for mode, recs in records.items()}
    scenes = sorted({r.scene for recs in records.values() for r in recs})
    lines = ["### Table I: object grasp percentage per scene", "",
             "| scene | objects | runs (" + " / ".join(modes) + ") | paper | " + " | ".join(modes) + " |",
             "|---|---|---|---|" + "---|" * len(modes)]  # fmt: skip
    for s in scenes:
        any_recs = next(r for recs in records.values() for r in recs if r.scene == s)
        runs = " / ".join(str(sum(r.scene == s for r in recs)) for recs in records.values())
        cells = [f"{m[mode].get(f'object_grasp_percentage_{s}', float('nan')):.2f}" for mode in modes]
        paper = f"{PAPER_SCENES[s]:.2f}" if s in PAPER_SCENES else "-"
        lines.append(f"| {s} | {len(any_recs.objects)} | {runs} | {paper} | " + " | ".join(cells) + " |")
    lines += ["", "### Table II: success rate per object (trials)", "",
              "| object | paper | " + " | ".join(modes) + " |", "|---|---|" + "---|" * len(modes)]  # fmt: skip
    names = sorted({k.removeprefix("success_rate_") for mm in m.values() for k in mm if k.startswith("success_rate_")})
    for name in names:
        paper = f"{PAPER_OBJECTS[name][1]:.2f} ({PAPER_OBJECTS[name][0]})" if name in PAPER_OBJECTS else "-"
        cells = [f"{m[mode][f'success_rate_{name}']:.2f} ({m[mode][f'trials_{name}']})"
                 if f"success_rate_{name}" in m[mode] else "-" for mode in modes]  # fmt: skip
        lines.append(f"| {name} | {paper} | " + " | ".join(cells) + " |")
    overall = [f"{m[mode]['success_rate']:.2f} ({m[mode]['trials']})" for mode in modes]
    lines.append(f"| **overall** | {PAPER_OVERALL[1]:.2f} ({PAPER_OVERALL[0]}) | " + " | ".join(overall) + " |")
    lines += ["", "Modes: `dlv` is the system (no ground truth in the loop); `gt-grasps` is an oracle (grasps from "
              "the ground-truth meshes: the ceiling execution sets); `gt-volume` is an oracle (a volume made from "
              "the ground-truth shapes through the same detector: the ceiling the volume sets); `random` is the "
              "floor."]  # fmt: skip
    return "\n".join(lines)


def pictures(out_dir: Path, records: dict[str, list[RunRecord]], progress: Callable[[str], None]) -> None:
    """Outcome strips (one row per run, one cell per trial: green success, red failure, grey idle end) per
    scene and mode, and the first failed dlv trial's picture of each scene."""
    import cv2

    from glassloc_ros.grasp.pictures import write_png

    out_dir.mkdir(parents=True, exist_ok=True)
    cell = 28
    for mode, recs in records.items():
        by_scene: dict[str, list[RunRecord]] = defaultdict(list)
        for r in recs:
            by_scene[r.scene].append(r)
        for scene, rs in by_scene.items():
            width = max(max(len(r.objects) for r in rs), 1)
            img = np.full((cell * len(rs) + 24, cell * width + 70, 3), 255, np.uint8)
            cv2.putText(img, f"{scene} {mode}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
            for i, r in enumerate(rs):
                y = 24 + i * cell
                cv2.putText(img, f"run {r.run}", (4, y + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
                for j in range(width):
                    x = 66 + j * cell
                    colour = (220, 220, 220)
                    if j < len(r.trials):
                        colour = (60, 180, 60) if r.trials[j].success else (60, 60, 220)
                    elif r.error:
                        colour = (0, 140, 255)
                    cv2.rectangle(img, (x, y + 2), (x + cell - 4, y + cell - 2), colour, -1)
                    if j < len(r.trials) and r.trials[j].object:
                        cv2.putText(img, r.trials[j].object[:2], (x + 3, y + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                                    (255, 255, 255), 1)  # fmt: skip
            write_png(out_dir / f"outcomes_{mode}_{scene}.png", img)
            if mode == "dlv":
                failed = [t for r in rs for t in r.trials if not t.success and t.picture and Path(t.picture).is_file()]
                if failed:
                    shutil.copy(failed[0].picture, out_dir / f"failed_{scene}.png")
    progress(f"pictures in {out_dir}")
