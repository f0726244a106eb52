"""``glassloc-bench grasp``: speed of features / LeNet / search, search convergence, synthetic-data training.

Metric keys (see docs/grasp.md):
- features_grasps_per_s: 9-channel features at paper size (100 x 60 x 100 samples -> 100 x 100), grasps/s.
- classifier_samples_per_s: LeNet inference at 9 x 100 x 100, batch 256, samples/s.
- search_s_per_iteration: one particle-search iteration (100 particles, features + LeNet) at paper size, s.
- search_s_per_volume: that times the iterations + 1 scorings of the full search (100 x 100: paper), s; measured
  over the whole search when not --quick, extrapolated from a few iterations with --quick.
- convergence_best_error_m / convergence_best_score / convergence_median_final_error_m: the analytic side-grasp
  scorer on a synthetic cup, 100 particles x 100 iterations from uniform candidates.
- synthetic_train_samples, synthetic_heldout_accuracy, synthetic_heldout_positive_rate: a LeNet trained on
  geometric labels of synthetic cup scenes (small features) and tested on unseen scenes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, GraspClassifier, SearchConfig, TrainConfig, Workspace
from glassloc_ros.grasp.pictures import feature_grid, grasps_on_volume, write_png
from glassloc_ros.grasp.sampling import sample_uniform
from glassloc_ros.grasp.search import particle_search
from glassloc_ros.grasp.synthetic import make_scene, make_training_set, side_grasp_score

SMALL = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(25, 15, 25), image_size=32)


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    rng = np.random.default_rng(1234)
    device = "cpu"
    scene = make_scene(rng, cups=2, voxel_size_m=0.002)
    ws = Workspace.around(scene.volume, table_height_m=0.0)
    progress(f"synthetic scene: volume {scene.volume.shape} at 2 mm, {torch.get_num_threads()} torch threads")
    paper = FeatureConfig()
    extractor = FeatureExtractor(scene.volume, paper, device=device)
    n_feat = 32 if quick else 128
    T = sample_uniform(n_feat, ws, rng=rng)
    extractor.extract(T[:4])  # warm-up
    t0 = time.perf_counter()
    feats = extractor.extract(T, progress=lambda d, n: progress(f"features {d}/{n}") if d % 64 == 0 else None)
    features_rate = n_feat / (time.perf_counter() - t0)
    progress(f"features: {features_rate:.1f} grasps/s")

    clf = GraspClassifier(paper, device=device)
    n_cls = 512 if quick else 2048
    x = feats.repeat((n_cls + len(feats) - 1) // len(feats), 1, 1, 1)[:n_cls]
    clf.scores(x[:8])
    t0 = time.perf_counter()
    clf.scores(x)
    classifier_rate = n_cls / (time.perf_counter() - t0)
    progress(f"classifier: {classifier_rate:.0f} samples/s")

    def lenet(Tq: np.ndarray) -> np.ndarray:
        return clf.scores(extractor.extract(Tq))

    iters = 3 if quick else 100
    init = sample_uniform(100, ws, rng=rng)
    t0 = time.perf_counter()
    particle_search(lenet, init, ws, config=SearchConfig(iterations=iters, min_score=0.0), rng=rng)
    per_iter = (time.perf_counter() - t0) / (iters + 1)
    search_volume = per_iter * 101
    progress(f"search: {per_iter:.2f} s per iteration -> {search_volume:.0f} s per volume (100 x 100)")

    cup = scene.cups[0]
    centre = np.array([*cup.centre_xy, cup.height_m / 2])
    res = particle_search(
        lambda Tq: side_grasp_score(Tq, centre),
        sample_uniform(100, ws, rng=rng),
        ws,
        config=SearchConfig(particles=100, iterations=100),
        rng=rng,
    )
    err = float(np.linalg.norm(res.poses[0, :3, 3] - centre))
    med = float(np.median(np.linalg.norm(res.final_particles[:, :3, 3] - centre, axis=1)))
    progress(f"convergence: best {err * 1000:.1f} mm from the optimum, score {res.scores[0]:.3f}")
    write_png(out_dir / "grasp_features_best.png", feature_grid(extractor.extract(res.poses[:1]).numpy()[0]))
    write_png(out_dir / "grasps_on_dlv.png", grasps_on_volume(scene.volume, res.poses, res.scores))

    n_train, n_test = (6, 3) if quick else (50, 10)
    X, y = make_training_set(
        np.random.default_rng(1), scenes=n_train, per_scene=120, feature_config=SMALL, progress=progress
    )
    Xt, yt = make_training_set(np.random.default_rng(2), scenes=n_test, per_scene=120, feature_config=SMALL)
    small = GraspClassifier(SMALL, device=device)
    small.train(X, y, TrainConfig(epochs=8 if quick else 30, batch_size=64), progress=progress)
    pred = small.scores(Xt) > 0.5
    acc = float(np.mean(pred == (yt == 1)))
    small.save(out_dir / "synthetic_lenet")
    progress(f"synthetic training: {len(y)} samples ({y.mean():.2f} positive), held-out accuracy {acc:.3f}")
    pos = np.flatnonzero(yt == 1)
    if len(pos):
        write_png(out_dir / "positive_sample_features.png", feature_grid(Xt[pos[0]]))
    return {
        "params": {
            "device": device,
            "volume_shape": list(scene.volume.shape),
            "voxel_size_m": 0.002,
            "features": paper.to_dict(),
            "search_iterations_timed": iters,
            "train_scenes": n_train,
            "test_scenes": n_test,
            "small_features": SMALL.to_dict(),
        },
        "metrics": {
            "features_grasps_per_s": features_rate,
            "classifier_samples_per_s": classifier_rate,
            "search_s_per_iteration": per_iter,
            "search_s_per_volume": search_volume,
            "convergence_best_error_m": err,
            "convergence_best_score": float(res.scores[0]),
            "convergence_median_final_error_m": med,
            "synthetic_train_samples": len(y),
            "synthetic_heldout_accuracy": acc,
            "synthetic_heldout_positive_rate": float(np.mean(yt == 1)),
        },
    }
