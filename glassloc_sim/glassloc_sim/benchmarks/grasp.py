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

Detection (``GraspDetector.detect`` with the shipped model; rendered volumes cached under
``$GLASSLOC_BENCH_CACHE/grasp`` (default ``out/bench_cache/grasp``), keyed by their parameters, rebuilt when absent):
- detect_s_protocol / detect_cpu_s_protocol: median wall / process CPU seconds of 5 detections at the protocol's
  setting (``_protocol_search()``: the demo's 50 particles x 20 iterations, with the convergence criterion of
  config/grasp_detector.yaml) on the demo's scene: scene_a rendered from the demo's two viewpoints
  (config/viewpoints.yaml left/right, config/world.yaml's base pose) with the demo's camera (7 x 7 views of 96^2,
  spp 4),
  its DLV over the fixed table-top box, and the demo's detector options: all from config/launch/sim_graph.yaml
  (the graph the demo and the protocol launch) and config/grasp_detector.yaml.
- detect_s_paper / detect_cpu_s_paper: one detection at the paper's 100 x 100 (fixed count, no convergence stop).
- detect_s_protocol_reference, detect_speedup_vs_reference: the protocol's detections with the previous path
  (``feature_backend="torch"``: ``grid_sample`` of the whole cuboid, then the projections), in the same run;
  the ratio reference / current of the medians.
- detect_evaluations_protocol / detect_iterations_protocol: LeNet evaluations and iterations of one of them.
- first_detect_s_cold / first_detect_s_cached: the first protocol detection of a fresh process (a new Python,
  the model and the demo volume loaded first, not timed), with an empty numba cache (``NUMBA_CACHE_DIR`` a new
  directory: the feature kernel is compiled) and with the cache that run left (the kernel is loaded from disk).
- geometric_success_protocol / geometric_success_paper: share of the returned grasps (up to 10 per scene after
  NMS, ``min_score`` 0) that the ground-truth labeller (``labels.label_grasps``, table at z = 0) accepts, pooled
  over held-out rendered scenes (``random_clutter`` seeds 13 on, which the shipped model never saw: it was
  trained on seeds 0-12) rendered and built like its training data (7 x 7 views of 96^2, spp 4, 64 depths, 2 mm),
  at each setting. The detector options there are the grasp-data mining tool's: the data set's box, the table
  check, mixed sampler; search seed 10000 + scene seed. ``convergence_sweep`` (params) gives the same share,
  evaluations and time at 50 x 20 for other ``converge_patience`` values (0 = off): how the default was chosen.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from glassloc_ros.grasp import (
    DetectorConfig,
    FeatureConfig,
    FeatureExtractor,
    GraspClassifier,
    GraspDetector,
    LikelihoodVolume,
    SearchConfig,
    TrainConfig,
    Workspace,
)
from glassloc_ros.grasp.features import FAST_FEATURES
from glassloc_ros.grasp.pictures import feature_grid, grasps_on_volume, write_png
from glassloc_ros.grasp.sampling import sample_uniform
from glassloc_ros.grasp.search import particle_search
from glassloc_ros.grasp.synthetic import make_scene, make_training_set, side_grasp_score

SMALL = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(25, 15, 25), image_size=32)


def _config_dir() -> Path:
    from glassloc_sim.benchmarks.dlv import _scene_a_path

    return _scene_a_path().parents[1]


def _yaml(path: Path) -> dict:
    import yaml

    return yaml.safe_load(path.read_text())


def _deployed_convergence() -> dict:
    """converge_patience and converge_eps of config/grasp_detector.yaml (the node's deployed values)."""
    p = _yaml(_config_dir() / "grasp_detector.yaml")["grasp_detector"]["ros__parameters"]
    return {"converge_patience": int(p["converge_patience"]), "converge_eps": float(p["converge_eps"])}


def _demo_graph() -> dict[str, dict]:
    """The demo's and the protocol's node settings (config/launch/sim_graph.yaml): executable -> params (args for
    the emulator, as a dict of its options)."""
    nodes = _yaml(_config_dir() / "launch" / "sim_graph.yaml")["nodes"]
    out = {n["executable"]: dict(n.get("params", {})) for n in nodes}
    emu = next(n for n in nodes if n["executable"] == "lytro_emulator")["args"]
    out["lytro_emulator"] = {emu[i].lstrip("-"): emu[i + 1] for i in range(0, len(emu) - 1) if emu[i].startswith("--")}
    return out


def _protocol_search() -> SearchConfig:
    """The protocol's search: the demo's 50 x 20 (config/launch/sim_graph.yaml), stopped by the deployed convergence
    criterion (config/grasp_detector.yaml)."""
    det = _demo_graph()["grasp_detector"]
    return SearchConfig(
        particles=int(det["particles"]),
        iterations=int(det["iterations"]),
        min_score=float(det["min_score"]),
        max_grasps=int(det["max_grasps"]),
        **_deployed_convergence(),
    )


#: The paper's search: 100 x 100, every iteration.
PAPER_SEARCH = SearchConfig(particles=100, iterations=100, min_score=0.0, converge_patience=0)
HELD_OUT_FIRST_SEED = 13  # the shipped model's data set: seeds 0-12 trained, 13-15 held out
SEARCH_SEED = 10_000  # + scene seed, as glassloc_sim.grasp_data.mining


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


def _cache_dir() -> Path:
    return Path(os.environ.get("GLASSLOC_BENCH_CACHE", "out/bench_cache")) / "grasp"


def _cached_volume(name: str, params: dict, build: Callable[[], LikelihoodVolume]) -> LikelihoodVolume:
    """``build()``'s volume, saved as ``<cache>/<name>_<hash of params>.npz`` and read back on later runs."""
    key = hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:12]
    path = _cache_dir() / f"{name}_{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return LikelihoodVolume(z["data"], z["T_world_grid"], float(z["voxel_size_m"]))
    vol = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, data=vol.data, T_world_grid=vol.T_world_grid, voxel_size_m=vol.voxel_size_m)
    tmp.replace(path)
    return vol


def _demo_camera():
    from glassloc_ros.lightfield import LightFieldCamera

    emu = _demo_graph()["lytro_emulator"]
    return LightFieldCamera.scaled(int(emu["width"]), int(emu["grid"]))  # the emulator's scene camera


def _demo_scene(progress: Callable[[str], None], search: SearchConfig) -> tuple[LikelihoodVolume, DetectorConfig]:
    """The demo's scene volume (rendered directly, without the emulator's lenslet round trip) and detector options,
    all from config/launch/sim_graph.yaml (+ config/grasp_detector.yaml for what it leaves at the defaults)."""
    from glassloc_ros.arm.viewpoints import load_viewpoints
    from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
    from glassloc_ros.world import load_world
    from glassloc_sim.lytro_emulator.scene_source import base_pose
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    graph = _demo_graph()
    dlv_p, det_p, emu = graph["dlv_builder"], graph["grasp_detector"], graph["lytro_emulator"]
    deployed = _yaml(_config_dir() / "grasp_detector.yaml")["grasp_detector"]["ros__parameters"]
    scene_path = _config_dir().parent / graph["fetch_bridge"]["scene_file"]
    spec = load_scene(scene_path)
    views = load_viewpoints(_config_dir() / "viewpoints.yaml")
    T_world_base = base_pose(load_world().base_xyz_yaw)
    poses = [T_world_base @ views[name] for name in ("left", "right")]
    dlv_opts = {k: dlv_p[k] for k in ("num_depths", "normalisation", "ray_range", "cost_window_px", "fusion")}
    lo, hi, voxel = dlv_p["workspace_min"], dlv_p["workspace_max"], float(dlv_p["voxel_size_m"])
    spp = int(emu["spp"])
    params = {
        "scene": scene_path.read_text(),
        "poses": np.round(poses, 9).tolist(),
        "box": [lo, hi, voxel],
        "camera": _demo_camera().to_dict(),
        "spp": spp,
        **dlv_opts,
    }

    def build() -> LikelihoodVolume:
        cam = _demo_camera()
        lfs = []
        for i, T in enumerate(poses):
            progress(f"rendering the demo's scene from viewpoint {i + 1}/2 (cached afterwards)")
            lfs.append(render_lightfield(spec, cam, T, spp=spp, seed=i, ground_truth=False)[0])
        grid = WorkspaceGrid.from_box(lo, hi, voxel)
        dlv = build_dlv(lfs, grid, DLVConfig(**dlv_opts))
        return LikelihoodVolume(dlv.volume, grid.T_world_grid, grid.voxel_size_m)

    vol = _cached_volume("demo_scene_a", params, build)
    cfg = DetectorConfig(
        search=search,
        workspace_min=tuple(det_p["workspace_min"]),
        workspace_max=tuple(det_p["workspace_max"]),
        table_height_m=float(det_p["table_height_m"]),
        approach_origin_xy=tuple(det_p["approach_origin_xy"]),
        max_approach_azimuth_rad=float(det_p["max_approach_azimuth_rad"]),
        approach_clearance_m=float(deployed["approach_clearance_m"]),
        sampler=str(deployed["sampler"]),
        chunk=int(deployed["chunk"]),
    )
    return vol, cfg


def _held_out_scenes(
    n: int, progress: Callable[[str], None]
) -> tuple[list[tuple[int, LikelihoodVolume, tuple]], object]:
    """(seed, DLV, (surface points, normals)) of ``n`` held-out clutter scenes, rendered like the training data."""
    from glassloc_sim.grasp_data.dataset import DatasetConfig, generate_scene, scene_surface
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    emu = _demo_graph()["lytro_emulator"]
    num_depths = int(_demo_graph()["dlv_builder"]["num_depths"])
    base = DatasetConfig(scenes=1, camera=_demo_camera(), spp=int(emu["spp"]), num_depths=num_depths, previews=False)
    out = []
    for seed in range(HELD_OUT_FIRST_SEED, HELD_OUT_FIRST_SEED + n):
        cfg = dataclasses.replace(base, first_seed=seed, candidates=1, min_negatives=0)
        params = {k: v for k, v in cfg.to_dict().items() if k not in ("candidates", "min_negatives", "previews")}
        say = lambda m, seed=seed: progress(f"held-out scene seed {seed}: {m}")  # noqa: E731
        vol = _cached_volume(
            f"heldout_{seed}", params, lambda cfg=cfg, say=say: generate_scene(0, cfg, progress=say).volume
        )
        surface = scene_surface(scene_glass_meshes(random_clutter(seed)), spacing_m=cfg.surface_spacing_m, seed=seed)
        out.append((seed, vol, surface))
    return out, base


def _shown(timed: dict) -> dict:
    return {k: v for k, v in timed.items() if k != "detection"}


def _timed_detections(detector: GraspDetector, volume: LikelihoodVolume, runs: int) -> dict:
    walls, cpus, det = [], [], None
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        det = detector.detect(volume)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {
        "wall_s": statistics.median(walls),
        "cpu_s": statistics.median(cpus),
        "walls": [round(w, 3) for w in walls],
        "evaluations": det.evaluations,
        "scored": det.scored,
        "iterations": det.iterations,
        "grasps": len(det.poses),
        "best_score": float(det.scores[0]) if len(det.scores) else 0.0,
        "detection": det,
    }


def first_detection_main() -> None:
    """Child process of :func:`_first_detections`: time the first protocol detection of this process and print
    it as JSON (one line)."""
    from glassloc_ros.grasp.models import default_model_path

    t0 = time.perf_counter()
    clf = GraspClassifier.load(default_model_path())
    volume, cfg = _demo_scene(lambda _m: None, _protocol_search())
    t1 = time.perf_counter()
    det = GraspDetector(clf, cfg).detect(volume)
    t2 = time.perf_counter()
    again = GraspDetector(clf, cfg).detect(volume)
    t3 = time.perf_counter()
    print(
        json.dumps(
            {
                "load_s": t1 - t0,
                "first_detect_s": t2 - t1,
                "second_detect_s": t3 - t2,
                "evaluations": det.evaluations,
                "same_grasps": bool(np.array_equal(det.poses, again.poses)),
            }
        )
    )


def _first_detections(progress: Callable[[str], None]) -> dict:
    """First detections in fresh processes, with an empty numba cache directory and then with the one it left."""
    out = {}
    code = "from glassloc_sim.benchmarks.grasp import first_detection_main; first_detection_main()"
    with tempfile.TemporaryDirectory(prefix="glassloc-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("cold", "cached"):
            t0 = time.perf_counter()
            run = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False, timeout=900
            )
            if run.returncode != 0:
                raise RuntimeError(f"first-detection child ({name}) failed: {run.stderr[-2000:]}")
            out[name] = {**json.loads(run.stdout.strip().splitlines()[-1]), "process_s": time.perf_counter() - t0}
            progress(f"first detection in a fresh process, numba cache {name}: {out[name]}")
    return out


def _geometric_success(clf: GraspClassifier, scenes, base, search: SearchConfig) -> dict:
    """Pooled share of returned grasps the labeller accepts, over ``scenes``, for one search setting."""
    from glassloc_ros.grasp.labels import GraspLabel, LabelConfig, label_grasps

    ok = total = evals = 0
    seconds = 0.0
    per_scene = []
    for seed, vol, (points, normals) in scenes:
        cfg = DetectorConfig(
            search=search,
            workspace_min=tuple(base.box_min),
            workspace_max=tuple(base.box_max),
            table_height_m=base.table_height_m,
            sampler="mixed",
            seed=SEARCH_SEED + seed,
            chunk=128,
        )
        det = GraspDetector(clf, cfg).detect(vol)
        seconds += det.seconds
        evals += det.evaluations
        n_ok = 0
        if len(det.poses):
            codes, _ = label_grasps(det.poses, points, normals, config=LabelConfig(table_height_m=base.table_height_m))
            n_ok = int(np.sum(codes == GraspLabel.SUCCESS))
        ok, total = ok + n_ok, total + len(det.poses)
        per_scene.append([seed, n_ok, len(det.poses)])
    return {
        "success": ok / max(total, 1),
        "successes": ok,
        "grasps": total,
        "per_scene": per_scene,
        "mean_evaluations": evals / len(scenes),
        "mean_seconds": seconds / len(scenes),
    }


def _detection(quick: bool, progress: Callable[[str], None], out_dir: Path | None = None) -> tuple[dict, dict]:
    """The detection keys (see the module docstring)."""
    from glassloc_ros.grasp.models import default_model_path

    clf = GraspClassifier.load(default_model_path())
    protocol_search = _protocol_search()
    volume, demo_cfg = _demo_scene(progress, protocol_search)
    progress(f"demo scene volume {volume.shape}; warming up (numba kernel compile or cache load)")
    t0 = time.perf_counter()
    GraspDetector(clf, dataclasses.replace(demo_cfg, search=dataclasses.replace(protocol_search, iterations=1))).detect(
        volume
    )
    warmup_s = time.perf_counter() - t0
    runs = 5  # the protocol's median of 5, also in quick mode (seconds each)
    load_before = os.getloadavg()[0]
    protocol = _timed_detections(GraspDetector(clf, demo_cfg), volume, runs)
    load_protocol = [load_before, os.getloadavg()[0]]
    progress(f"protocol detection (50 x 20, converging): {_shown(protocol)}")
    ref_cfg = dataclasses.replace(demo_cfg, feature_backend="torch")
    reference = _timed_detections(GraspDetector(clf, ref_cfg), volume, runs)
    progress(f"protocol detection, reference features (grid_sample): {_shown(reference)}")
    paper = _timed_detections(GraspDetector(clf, dataclasses.replace(demo_cfg, search=PAPER_SEARCH)), volume, 1)
    progress(f"paper detection (100 x 100): {_shown(paper)}")
    first = _first_detections(progress)

    scenes, base = _held_out_scenes(2 if quick else 6, progress)
    success_protocol = _geometric_success(clf, scenes, base, protocol_search)
    progress(f"geometric success, protocol setting: {success_protocol}")
    success_paper = _geometric_success(clf, scenes, base, PAPER_SEARCH)
    progress(f"geometric success, paper setting: {success_paper}")
    sweep = {}
    for patience in (0, 3, 5, 10):
        if patience == protocol_search.converge_patience:
            sweep[patience] = success_protocol
            continue
        sweep[patience] = _geometric_success(
            clf, scenes, base, dataclasses.replace(protocol_search, converge_patience=patience)
        )
        progress(f"50 x 20 with converge_patience {patience}: {sweep[patience]}")
    if out_dir is not None:
        for name, timed in (("protocol", protocol), ("paper", paper)):
            det = timed["detection"]
            write_png(
                out_dir / f"detect_{name}_grasps_on_demo_dlv.png", grasps_on_volume(volume, det.poses, det.scores)
            )
    for timed in (protocol, reference, paper):
        del timed["detection"]
    metrics = {
        "detect_s_protocol": protocol["wall_s"],
        "detect_cpu_s_protocol": protocol["cpu_s"],
        "detect_s_paper": paper["wall_s"],
        "detect_cpu_s_paper": paper["cpu_s"],
        "detect_s_protocol_reference": reference["wall_s"],
        "detect_speedup_vs_reference": reference["wall_s"] / protocol["wall_s"],
        "detect_evaluations_protocol": protocol["evaluations"],
        "detect_iterations_protocol": protocol["iterations"],
        "first_detect_s_cold": first["cold"]["first_detect_s"],
        "first_detect_s_cached": first["cached"]["first_detect_s"],
        "geometric_success_protocol": success_protocol["success"],
        "geometric_success_paper": success_paper["success"],
    }
    params = {
        "protocol_search": dataclasses.asdict(protocol_search),
        "paper_search": dataclasses.asdict(PAPER_SEARCH),
        "demo_volume_shape": list(volume.shape),
        "warmup_s": warmup_s,
        "load_average_protocol_detections": load_protocol,  # 1-minute load before and after them
        "detections": {"protocol": protocol, "reference": reference, "paper": paper},
        "first_detections": first,
        "held_out_seeds": [s for s, _, _ in scenes],
        "geometric_success": {"protocol": success_protocol, "paper": success_paper},
        "convergence_sweep": {str(p): {k: v for k, v in r.items() if k != "per_scene"} for p, r in sweep.items()},
    }
    return metrics, params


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
    det_metrics, det_params = _detection(quick, progress, out_dir)
    return {
        "params": {
            **det_params,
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
            **det_metrics,
        },
    }
