#!/usr/bin/env python3
"""Train the GlassLoc LeNet on simulator grasp shards; write a checkpoint, a JSON + markdown report, a loss PNG.

Scenes are split (not samples), so held-out numbers are on scenes the network never saw. The report compares
held-out accuracy with the majority-class baseline (always answering the training set's majority class).

    python scripts/train_grasp_classifier.py --data /tmp/grasp_data --out /tmp/grasp_model --epochs 20
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from glassloc_ros.fileio import atomic_write
from glassloc_ros.grasp import CheckpointError, FeatureConfig, GraspClassifier, TrainConfig
from glassloc_ros.grasp.classifier import DLV_OPTION_DEFAULTS
from glassloc_ros.grasp.features import half_turn_features
from glassloc_sim.grasp_data.dataset import GraspDataError, dlv_build_options, load_shards
from glassloc_sim.grasp_data.viewpoints import training_viewpoint_names


def binary_metrics(scores: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> dict:
    """Accuracy, precision, recall, positive rate of thresholded scores."""
    pred = scores >= threshold
    y = labels == 1
    tp = int(np.sum(pred & y))
    fp = int(np.sum(pred & ~y))
    fn = int(np.sum(~pred & y))
    return {
        "samples": len(y),
        "positive_rate": float(y.mean()) if len(y) else 0.0,
        "accuracy": float(np.mean(pred == y)) if len(y) else 0.0,
        "precision": tp / (tp + fp) if tp + fp else 0.0,
        "recall": tp / (tp + fn) if tp + fn else 0.0,
        "predicted_positive_rate": float(pred.mean()) if len(y) else 0.0,
    }


def loss_curve_png(path: Path, train: list[float], held_out: list[float]) -> None:
    """Train (blue) and held-out (orange) loss per epoch, drawn with OpenCV (no matplotlib in the venv)."""
    w, h, m = 640, 400, 50
    img = np.full((h, w, 3), 255, np.uint8)
    values = [v for v in train + held_out if np.isfinite(v)]
    hi = max(values) * 1.05 if values else 1.0
    n = max(len(train), 2)
    cv2.rectangle(img, (m, m // 2), (w - m // 2, h - m), (0, 0, 0), 1)

    def pt(i: int, v: float) -> tuple[int, int]:
        return int(m + i / (n - 1) * (w - 1.5 * m)), int(h - m - v / hi * (h - 1.5 * m))

    for series, colour in ((train, (200, 90, 30)), (held_out, (30, 140, 255))):
        pts = np.array([pt(i, v) for i, v in enumerate(series)], np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
    cv2.putText(img, "train", (w - 170, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (200, 90, 30), 1)
    cv2.putText(img, "held-out", (w - 110, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 140, 255), 1)
    cv2.putText(img, f"loss (max {hi:.3f})", (5, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    cv2.putText(img, f"epoch 1..{len(train)}", (w // 2 - 40, h - 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def markdown(report: dict) -> str:
    rows = [
        "| set | samples | positive rate | accuracy | majority baseline | precision | recall |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ("train", "held_out", "held_out_gt_seeded"):
        if name not in report:
            continue
        r = report[name]
        rows.append(
            f"| {name} | {r['samples']} | {r['positive_rate']:.3f} | {r['accuracy']:.3f} | "
            f"{r['majority_baseline']:.3f} | {r['precision']:.3f} | {r['recall']:.3f} |"
        )
    verdict = "beats" if report["beats_baseline"] else "does NOT beat"
    return (
        f"# Grasp classifier training report\n\n{report['date']}, {report['machine']}\n\n"
        f"Data: `{report['data']}` ({report['train_scenes']} training scenes, {report['held_out_scenes']} held-out "
        f"scenes). Features {report['features']}, DLV normalisation '{report['dlv_normalisation']}', "
        f"other DLV options {report.get('dlv_options', DLV_OPTION_DEFAULTS)}. "
        f"{report['epochs']} epochs in {report['seconds']:.0f} s.\n\n"
        + "\n".join(rows)
        + f"\n\nHeld-out accuracy {report['held_out']['accuracy']:.3f} {verdict} the majority baseline "
        f"{report['held_out']['majority_baseline']:.3f}. `held_out_gt_seeded`: only the held-out candidates seeded on "
        "ground-truth surfaces (where almost all positives come from), baseline = its own majority class.\n"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="folder of shard_*.npz (python -m glassloc_sim.grasp_data)")
    p.add_argument("--out", required=True, help="output folder: <name>.pt/.json, report.json/.md, loss.png")
    p.add_argument("--name", default="grasp_lenet")
    p.add_argument("--held-out-fraction", type=float, default=0.2, help="fraction of scenes held out")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=1234)
    p.add_argument("--device", default="cpu")
    p.add_argument("--init", help="start from this checkpoint (its weights and input standardisation)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    p.add_argument(
        "--no-half-turn", action="store_true", help="do not add the pi-about-approach copies (same grasp, same label)"
    )
    a = p.parse_args(argv)
    out = Path(a.out)
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    try:
        data = load_shards(a.data)
        manifest = json.loads((Path(a.data) / "manifest.json").read_text())
        features = FeatureConfig.from_dict(manifest["config"]["features"])
        # data sets from grasp_data.rebuild record their DLV options; the original generator used eq. 3
        normalisation, dlv_options = dlv_build_options(manifest)
    except (GraspDataError, OSError, KeyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    scenes = np.unique(data["scene"])
    n_held = max(1, round(a.held_out_fraction * len(scenes))) if len(scenes) > 1 else 0
    held = scenes[len(scenes) - n_held :]
    test = np.isin(data["scene"], held)
    X, y = data["features"][~test], data["labels"][~test]
    Xt, yt = data["features"][test], data["labels"][test]
    print(f"{len(y)} training samples ({y.mean():.3f} positive) from {len(scenes) - n_held} scenes, "
          f"{len(yt)} held-out from {n_held} scenes", flush=True)  # fmt: skip
    if len(y) == 0 or y.min() == y.max():
        print("error: the training set needs both classes", file=sys.stderr)
        return 2
    X_fit, y_fit = X, y
    if not a.no_half_turn:
        X_fit, y_fit = np.concatenate([X, half_turn_features(X)]), np.concatenate([y, y])
    clf = GraspClassifier(features, device=a.device, dlv_normalisation=normalisation, dlv_options=dlv_options)
    if a.init:
        try:
            clf = GraspClassifier.load(a.init, device=a.device)
        except CheckpointError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        if clf.feature_config != features or (clf.dlv_normalisation, clf.dlv_options) != (normalisation, dlv_options):
            print(f"error: {a.init} was trained on other features or DLVs than {a.data}", file=sys.stderr)
            return 2
    cfg = TrainConfig(
        epochs=a.epochs,
        batch_size=a.batch_size,
        learning_rate=a.lr,
        weight_decay=a.weight_decay,
        seed=a.seed,
        warm_start=bool(a.init),
    )
    start = time.perf_counter()
    validation = (Xt, yt) if len(yt) else None
    history = clf.train(X_fit, y_fit, cfg, progress=lambda m: print(m, flush=True), validation=validation)
    seconds = time.perf_counter() - start
    majority = int(y.mean() >= 0.5)
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.processor() or 'cpu'}, {os.cpu_count()} cores, torch {torch.__version__}",
        "data": Path(a.data).name,
        "train_scenes": int(len(scenes) - n_held),
        "held_out_scenes": int(n_held),
        "held_out_scene_seeds": [int(s) for s in held],
        "features": features.to_dict(),
        "dlv_normalisation": normalisation,
        "dlv_options": dlv_options,
        "train_config": cfg.__dict__,
        "init": a.init,
        "half_turn_augmentation": not a.no_half_turn,
        "epochs": len(history),
        "seconds": seconds,
        "majority_class": majority,
        "train_loss": history,
        "held_out_loss": clf.info.get("validation_loss", []),
    }
    for name, xs, ys in (("train", X, y), ("held_out", Xt, yt)):
        r = binary_metrics(clf.scores(xs), ys) if len(ys) else binary_metrics(np.zeros(0), np.zeros(0))
        r["majority_baseline"] = float(np.mean(ys == majority)) if len(ys) else 0.0
        report[name] = r
    # Positives come almost only from ground-truth-seeded candidates; accuracy within that source alone shows
    # whether the network separates good from bad grasps near objects, not just candidate sources.
    gt_seeded = data["source"][test] == 0
    if np.any(gt_seeded):
        r = binary_metrics(clf.scores(Xt[gt_seeded]), yt[gt_seeded])
        r["majority_baseline"] = float(max(np.mean(yt[gt_seeded]), 1 - np.mean(yt[gt_seeded])))
        report["held_out_gt_seeded"] = r
    report["beats_baseline"] = bool(
        len(yt) and report["held_out"]["accuracy"] > report["held_out"]["majority_baseline"]
    )
    clf.info.update({"report": {k: report[k] for k in ("train", "held_out", "beats_baseline", "data", "date")}})
    # What the training volumes were captured like: the detector's users must capture the same way.
    dc = manifest["config"]
    clf.info["training_data"] = {
        "viewpoints": dc.get("viewpoints", "default"),
        "viewpoint_names": list(training_viewpoint_names(dc.get("viewpoints", "default"))),
        **{k: dc[k] for k in ("scenes", "first_seed", "spp", "num_depths", "voxel_size_m", "candidates") if k in dc},
        "camera_width_px": dc.get("camera", {}).get("width"),
        "camera_grid": dc.get("camera", {}).get("grid"),
    }
    pt = clf.save(out / a.name)
    atomic_write(out / "report.json", json.dumps(report, indent=2).encode())
    atomic_write(out / "report.md", markdown(report).encode())
    loss_curve_png(out / "loss.png", history, report["held_out_loss"])
    print(markdown(report))
    print(f"checkpoint {pt}; report {out / 'report.md'}; loss curve {out / 'loss.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
