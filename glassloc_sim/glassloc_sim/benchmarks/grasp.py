"""``glassloc-bench grasp``: speed of features / LeNet / search, fast-vs-paper features, convergence, training.

Metric keys (see docs/grasp.md):
- features_grasps_per_s / features_grasps_per_s_fast: 9-channel features, grasps/s, at paper size (100 x 60 x 100
  samples -> 100 x 100) and with ``FAST_FEATURES`` (50 x 30 x 50 -> 50 x 50), 100 grasps per call.
- classifier_samples_per_s / classifier_samples_per_s_fast: LeNet inference at 9 x 100 x 100 / 9 x 50 x 50.
- search_s_per_iteration / search_s_per_volume: one particle-search iteration (100 particles, features + LeNet)
  at paper size, and that x 101 scorings (100 x 100 search; extrapolated from a few iterations).
- search_s_per_volume_fast / search_cpu_s_per_volume_fast: a whole 100 x 100 search with the fast features,
  wall-clock and process CPU seconds (CPU time is less sensitive to other jobs on a shared machine);
  --quick extrapolates from 10 iterations. ``_1thread``: the same with ``torch.set_num_threads(1)``.
- fast_feature_rel_diff_centre / _mean / _diff: mean |fast - paper| / mean |paper| of the centre-slice, mean and
  slice-difference channels when the cuboid is sampled at 2 mm instead of 1 mm (both resized to 100 x 100, a 2 mm
  DLV; the difference channel is compared as a total variation, sum |L_i - L_i+1|, since eq. 9 divides by n).
- convergence_best_error_m / convergence_best_score / convergence_median_final_error_m: the analytic side-grasp
  scorer on a synthetic cup, 100 particles x 100 iterations from uniform candidates.
- synthetic_train_samples, synthetic_heldout_accuracy, synthetic_heldout_positive_rate: a LeNet trained on
  geometric labels of synthetic cup scenes (small features) and tested on unseen scenes.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, GraspClassifier, SearchConfig, TrainConfig, Workspace
from glassloc_ros.grasp.features import FAST_FEATURES
from glassloc_ros.grasp.pictures import feature_grid, grasps_on_volume, write_png
from glassloc_ros.grasp.sampling import sample_uniform
from glassloc_ros.grasp.search import particle_search
from glassloc_ros.grasp.synthetic import make_scene, make_training_set, side_grasp_score

SMALL = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(25, 15, 25), image_size=32)


def _rate(fn: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    fn()
    return n / (time.perf_counter() - t0)


def _feature_difference(paper: np.ndarray, fast: np.ndarray, n_paper: tuple, n_fast: tuple) -> dict[str, float]:
    """Relative mean absolute difference per channel kind (c, a, d) of (N, 9, S, S) features."""
    out = {}
    for kind, name in enumerate(("centre", "mean", "diff")):
        chans = [3 * axis + kind for axis in range(3)]
        p, f = paper[:, chans].copy(), fast[:, chans].copy()
        if name == "diff":  # compare sum |L_i - L_i+1| (eq. 9 without the 1/n)
            p *= np.array(n_paper, dtype=np.float32)[None, :, None, None]
            f *= np.array(n_fast, dtype=np.float32)[None, :, None, None]
        out[name] = float(np.abs(f - p).mean() / max(np.abs(p).mean(), 1e-12))
    return out


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    rng = np.random.default_rng(1234)
    device = "cpu"
    scene = make_scene(rng, cups=2, voxel_size_m=0.002)
    ws = Workspace.around(scene.volume, table_height_m=0.0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    threads = torch.get_num_threads()
    progress(f"synthetic scene: volume {scene.volume.shape} at 2 mm, {threads} torch threads, load {load:.1f}")
    paper = FeatureConfig()
    fast = FAST_FEATURES
    T = sample_uniform(100, ws, rng=rng)
    ex_paper = FeatureExtractor(scene.volume, paper, device=device, chunk=16)
    ex_fast = FeatureExtractor(scene.volume, fast, device=device, chunk=128)
    ex_paper.extract(T[:2]), ex_fast.extract(T[:2])  # warm-up
    n_feat = 32 if quick else 100
    features_rate = _rate(lambda: ex_paper.extract(T[:n_feat]), n_feat)
    features_fast = _rate(lambda: ex_fast.extract(T), len(T))
    progress(f"features: {features_rate:.1f} grasps/s paper size, {features_fast:.1f} grasps/s fast")

    # Fast vs paper sampling on the same 100 x 100 images: the effect of sampling the cuboid at 2 mm.
    fast100 = FeatureConfig(points=fast.points, image_size=100)
    hit = T[:32]
    diff = _feature_difference(
        ex_paper.extract(hit).numpy(),
        FeatureExtractor(scene.volume, fast100, device=device).extract(hit).numpy(),
        paper.points,
        fast.points,
    )
    progress(f"fast vs paper features (relative mean |difference|): {diff}")

    clf = GraspClassifier(paper, device=device)
    clf_fast = GraspClassifier(fast, device=device)
    x = ex_paper.extract(T[:32]).repeat(8, 1, 1, 1)
    xf = ex_fast.extract(T).repeat(3, 1, 1, 1)
    clf.scores(x[:8]), clf_fast.scores(xf[:8])
    classifier_rate = _rate(lambda: clf.scores(x), len(x))
    classifier_fast = _rate(lambda: clf_fast.scores(xf), len(xf))
    progress(f"classifier: {classifier_rate:.0f} samples/s at 100 x 100, {classifier_fast:.0f} at 50 x 50")

    def timed_search(extractor: FeatureExtractor, c: GraspClassifier, iters: int) -> tuple[float, float]:
        init = sample_uniform(100, ws, rng=np.random.default_rng(5))
        t0, c0 = time.perf_counter(), time.process_time()
        particle_search(
            lambda Tq: c.scores(extractor.extract(Tq)),
            init,
            ws,
            config=SearchConfig(iterations=iters, min_score=0.0),
            rng=np.random.default_rng(6),
            progress=lambda k, n, b: progress(f"search {k}/{n}") if k % 20 == 0 else None,
        )
        return (time.perf_counter() - t0) / (iters + 1), (time.process_time() - c0) / (iters + 1)

    per_iter, _ = timed_search(ex_paper, clf, 2 if quick else 5)
    search_volume = per_iter * 101
    progress(f"search paper size: {per_iter:.2f} s per iteration -> {search_volume:.0f} s per volume (100 x 100)")
    fast_iters = 10 if quick else 100
    fast_iter, fast_cpu_iter = timed_search(ex_fast, clf_fast, fast_iters)
    progress(f"search fast: {fast_iter * 101:.1f} s ({fast_cpu_iter * 101:.1f} CPU s) per volume, {threads} threads")
    torch.set_num_threads(1)  # the node's torch_threads = 1
    try:
        one_iter, one_cpu_iter = timed_search(ex_fast, clf_fast, fast_iters)
    finally:
        torch.set_num_threads(threads)
    progress(f"search fast: {one_iter * 101:.1f} s ({one_cpu_iter * 101:.1f} CPU s) per volume, 1 thread")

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
    write_png(out_dir / "grasp_features_best.png", feature_grid(ex_paper.extract(res.poses[:1]).numpy()[0]))
    write_png(out_dir / "grasp_features_best_fast.png", feature_grid(ex_fast.extract(res.poses[:1]).numpy()[0], zoom=4))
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
            "torch_threads": torch.get_num_threads(),
            "load_average_at_start": load,
            "volume_shape": list(scene.volume.shape),
            "voxel_size_m": 0.002,
            "features": paper.to_dict(),
            "fast_features": fast.to_dict(),
            "fast_search_iterations_timed": fast_iters,
            "train_scenes": n_train,
            "test_scenes": n_test,
            "small_features": SMALL.to_dict(),
        },
        "metrics": {
            "features_grasps_per_s": features_rate,
            "features_grasps_per_s_fast": features_fast,
            "classifier_samples_per_s": classifier_rate,
            "classifier_samples_per_s_fast": classifier_fast,
            "search_s_per_iteration": per_iter,
            "search_s_per_volume": search_volume,
            "search_s_per_volume_fast": fast_iter * 101,
            "search_cpu_s_per_volume_fast": fast_cpu_iter * 101,
            "search_s_per_volume_fast_1thread": one_iter * 101,
            "search_cpu_s_per_volume_fast_1thread": one_cpu_iter * 101,
            "fast_feature_rel_diff_centre": diff["centre"],
            "fast_feature_rel_diff_mean": diff["mean"],
            "fast_feature_rel_diff_diff": diff["diff"],
            "convergence_best_error_m": err,
            "convergence_best_score": float(res.scores[0]),
            "convergence_median_final_error_m": med,
            "synthetic_train_samples": len(y),
            "synthetic_heldout_accuracy": acc,
            "synthetic_heldout_positive_rate": float(np.mean(yt == 1)),
        },
    }
