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

Detection (``GraspDetector.detect``; rendered volumes cached under ``$GLASSLOC_BENCH_CACHE/grasp`` (default
``out/bench_cache/grasp``), keyed by their parameters, rebuilt when absent). Two chains (``_chains()``; JSON
``params.chains``, and ``params.metric_chains`` names each row's): the *protocol* figures run on the deployed
simulated graph's (config/launch/sim_graph.yaml through ``protocol.graph.deployed_perception``: the executor's
``default_viewpoints`` ring_m60/ring_p60, the dlv_builder's ``fusion: nofit`` with ``cost_window_px: 3``, the
detector's ``model_path`` grasp_lenet_cue); the *paper* figures on the nodes' defaults (their params files without
the launch file's changes: left/right, eq. 3 with ``fusion: sum``, grasp_lenet). Both use the launch file's scene,
camera (7 x 7 views of 96^2, spp 4), box, voxel, depths and detector options (over config/grasp_detector.yaml).
- detect_s_protocol / detect_cpu_s_protocol: median wall / process CPU seconds of 5 detections at the protocol's
  setting (``_protocol_search()``: the graph's 50 particles x 20 iterations, with the convergence criterion of
  config/grasp_detector.yaml) on the demo's scene: scene_a rendered from the chain's viewpoints (placed with
  config/world.yaml's base pose) and built with the chain's DLV options.
- detect_s_paper / detect_cpu_s_paper: one detection at the paper's 100 x 100 (fixed count, no convergence stop),
  the paper's chain on the same scene.
- detect_s_protocol_reference, detect_speedup_vs_reference: the protocol's detections with the previous path
  (``feature_backend="torch"``: ``grid_sample`` of the whole cuboid, then the projections), in the same run;
  the ratio reference / current of the medians.
- detect_evaluations_protocol / detect_iterations_protocol: LeNet evaluations and iterations of one of them.
- first_detect_s_cold / first_detect_s_cached: the first protocol detection of a fresh process (a new Python,
  the model and the demo volume loaded first, not timed), with an empty numba cache (``NUMBA_CACHE_DIR`` a new
  directory: the feature kernel is compiled) and with the cache that run left (the kernel is loaded from disk).
- geometric_success_protocol / geometric_success_paper: share of the returned grasps (up to 10 per scene after
  NMS, ``min_score`` 0) that the ground-truth labeller (``labels.label_grasps``, table at z = 0) accepts, pooled
  over held-out rendered scenes: the same ``random_clutter`` seeds for both chains, the first after both models'
  data sets (``_first_unseen_seed``), each rendered and built like its chain's model's training data (its
  ``info.training_data`` viewpoints and DLV options), 2 scenes with --quick, 6 without. The detector options there
  are the grasp-data mining tool's: the data set's box, the table check, mixed sampler; search seed 10000 + scene
  seed. ``params.geometric_success.paper_chain_protocol_search``: the paper's chain at the protocol's search.
  ``convergence_sweep`` (params) gives the protocol chain's share, evaluations and time at 50 x 20 for other
  ``converge_patience`` values (0 = off): how the default was chosen.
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


def _graph_params() -> dict[str, dict]:
    """The simulated graph's node parameters (config/launch/sim_graph.yaml): executable -> what the launch entry
    starts the node with (:func:`glassloc_sim.protocol.graph.node_parameters`)."""
    from glassloc_sim.protocol.graph import load_sim_graph, node_parameters

    return {exe: node_parameters(entry) for exe, entry in load_sim_graph().items()}


#: The DLV builder options that make a chain; the box, voxel and depths are the launch file's for both chains.
CHAIN_DLV_OPTIONS = ("normalisation", "ray_range", "cost_window_px", "fusion")


@dataclasses.dataclass(frozen=True)
class Chain:
    """A perception chain the detection figures run on: capture viewpoints (config/viewpoints.yaml names), the DLV
    builder's options (:data:`CHAIN_DLV_OPTIONS`) and the detector's ``model_path``."""

    source: str
    viewpoints: tuple[str, ...]
    dlv: dict
    model_path: str

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "viewpoints": list(self.viewpoints), "model": self.model().stem}

    def model(self) -> Path:
        from glassloc_ros.grasp.models import resolve_model_path

        path = resolve_model_path(self.model_path)
        if path is None:
            raise FileNotFoundError(f"no grasp model for model_path {self.model_path!r}")
        return path


def _chains() -> dict[str, Chain]:
    """The chains of the "protocol" and the "paper" figures. ``protocol``: what the deployed simulated graph runs
    (:func:`glassloc_sim.protocol.graph.deployed_perception`: the executor's ``default_viewpoints``, the
    dlv_builder's options, the detector's ``model_path``). ``paper``: the nodes' own defaults (their params files
    without the launch file's changes: the ``left``/``right`` viewpoints, eq. 3, the default model)."""
    from glassloc_sim.protocol.graph import deployed_perception, load_sim_graph, node_parameters

    graph = load_sim_graph()
    default = {exe: node_parameters({"params_files": e.get("params_files", [])}) for exe, e in graph.items()}
    deployed = deployed_perception()
    return {
        "protocol": Chain(
            "config/launch/sim_graph.yaml (the deployed graph)",
            tuple(deployed["viewpoints"]),
            {k: deployed["dlv"][k] for k in CHAIN_DLV_OPTIONS},
            str(deployed["model_path"]),
        ),
        "paper": Chain(
            "the nodes' defaults (config/arm_executor.yaml, dlv_builder.yaml, grasp_detector.yaml)",
            tuple(default["arm_executor"]["default_viewpoints"]),
            {k: default["dlv_builder"][k] for k in CHAIN_DLV_OPTIONS},
            str(default["grasp_detector"].get("model_path", "")),
        ),
    }


def _protocol_search() -> SearchConfig:
    """The protocol's search: the graph's 50 x 20 (config/launch/sim_graph.yaml), stopped by the deployed
    convergence criterion (config/grasp_detector.yaml, which the launch file leaves as it is)."""
    det = _graph_params()["grasp_detector"]
    return SearchConfig(
        particles=int(det["particles"]),
        iterations=int(det["iterations"]),
        min_score=float(det["min_score"]),
        max_grasps=int(det["max_grasps"]),
        converge_patience=int(det["converge_patience"]),
        converge_eps=float(det["converge_eps"]),
    )


#: The paper's search: 100 x 100, every iteration.
PAPER_SEARCH = SearchConfig(particles=100, iterations=100, min_score=0.0, converge_patience=0)
SEARCH_SEED = 10_000  # + scene seed, as glassloc_sim.grasp_data.mining


def _first_unseen_seed(chains: dict[str, Chain]) -> int:
    """The first ``random_clutter`` seed after every chain model's data set (its ``.report.json``: the trainer
    holds out the data set's last scenes), so the held-out scenes are new to both models."""
    last = []
    for chain in chains.values():
        report = chain.model().with_suffix(".report.json")
        last.append(max(json.loads(report.read_text())["held_out_scene_seeds"]))
    return max(last) + 1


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


def _emulated_camera() -> dict:
    """The emulator's ``--width``, ``--grid`` and ``--spp`` of the launch file."""
    from glassloc_sim.protocol.graph import deployed_perception

    return deployed_perception()["camera"]


def _demo_camera():
    from glassloc_ros.lightfield import LightFieldCamera

    emu = _emulated_camera()
    return LightFieldCamera.scaled(int(emu["width"]), int(emu["grid"]))  # the emulator's scene camera


def _demo_scene(
    progress: Callable[[str], None], search: SearchConfig, chain: Chain
) -> tuple[LikelihoodVolume, DetectorConfig]:
    """The demo's scene volume as ``chain`` builds it (rendered directly from the chain's viewpoints, without the
    emulator's lenslet round trip; the launch file's scene, camera, spp, box, voxel and depths) and the graph's
    detector options (config/launch/sim_graph.yaml over config/grasp_detector.yaml)."""
    from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
    from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes.spec import load_scene

    graph = _graph_params()
    dlv_p, det_p = graph["dlv_builder"], graph["grasp_detector"]
    scene_path = _config_dir().parent / graph["fetch_bridge"]["scene_file"]
    spec = load_scene(scene_path)
    poses = list(named_viewpoints_world(chain.viewpoints).values())
    dlv_opts = {"num_depths": int(dlv_p["num_depths"]), **chain.dlv}
    lo, hi, voxel = dlv_p["workspace_min"], dlv_p["workspace_max"], float(dlv_p["voxel_size_m"])
    spp = int(_emulated_camera()["spp"])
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
            progress(f"rendering the demo's scene from {chain.viewpoints[i]} (cached afterwards)")
            lfs.append(render_lightfield(spec, cam, T, spp=spp, seed=i, ground_truth=False)[0])
        grid = WorkspaceGrid.from_box(lo, hi, voxel)
        dlv = build_dlv(lfs, grid, DLVConfig(**dlv_opts))
        return LikelihoodVolume(dlv.volume, grid.T_world_grid, grid.voxel_size_m)

    vol = _cached_volume("demo_scene_a", params, build)
    from glassloc_sim.protocol.graph import detector_config

    # The LeNet search on the graph's limits (the launch file's method may be another).
    cfg = detector_config(
        {**det_p, "method": "lenet"}, search=search, sampler=str(det_p["sampler"]), chunk=int(det_p["chunk"])
    )
    return vol, cfg


def _held_out_config(clf: GraspClassifier):
    """The DatasetConfig (one scene) that renders and builds scenes as ``clf``'s training data was: its capture
    (``info.training_data.viewpoints``; "default" for a model from before that record) and DLV options, the
    launch file's camera, spp and depths."""
    from glassloc_ros.dlv import DLVConfig
    from glassloc_sim.grasp_data.dataset import DatasetConfig

    opts = {k: clf.dlv_options.get(k, getattr(DLVConfig(), k)) for k in CHAIN_DLV_OPTIONS if k != "normalisation"}
    if opts["ray_range"] != DLVConfig().ray_range or clf.dlv_normalisation != DLVConfig().normalisation:
        raise ValueError(f"the data-set generator builds eq. 3 viewpoint-range volumes only, not {clf.dlv_options}")
    return DatasetConfig(
        scenes=1,
        camera=_demo_camera(),
        spp=int(_emulated_camera()["spp"]),
        num_depths=int(_graph_params()["dlv_builder"]["num_depths"]),
        previews=False,
        viewpoints=str(clf.info.get("training_data", {}).get("viewpoints", "default")),
        dlv_fusion=str(opts["fusion"]),
        dlv_cost_window_px=int(opts["cost_window_px"]),
    )


def _held_out_scenes(seeds: range, base, progress: Callable[[str], None]) -> list[tuple[int, LikelihoodVolume, tuple]]:
    """(seed, DLV, (surface points, normals)) of held-out clutter scenes, rendered and built as ``base`` says."""
    from glassloc_sim.grasp_data.dataset import generate_scene, scene_surface
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    out = []
    for seed in seeds:
        cfg = dataclasses.replace(base, first_seed=seed, candidates=1, min_negatives=0)
        params = {k: v for k, v in cfg.to_dict().items() if k not in ("candidates", "min_negatives", "previews")}
        say = lambda m, seed=seed: progress(f"held-out scene seed {seed} ({base.viewpoints}): {m}")  # noqa: E731
        vol = _cached_volume(
            f"heldout_{seed}", params, lambda cfg=cfg, say=say: generate_scene(0, cfg, progress=say).volume
        )
        surface = scene_surface(scene_glass_meshes(random_clutter(seed)), spacing_m=cfg.surface_spacing_m, seed=seed)
        out.append((seed, vol, surface))
    return out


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
    """Child process of :func:`_first_detections`: time the first protocol detection of this process (the deployed
    chain) and print it as JSON (one line)."""
    chain = _chains()["protocol"]
    t0 = time.perf_counter()
    clf = GraspClassifier.load(chain.model())
    volume, cfg = _demo_scene(lambda _m: None, _protocol_search(), chain)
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
    """The detection keys (see the module docstring): the protocol figures on the deployed chain, the paper figures
    on the paper's (:func:`_chains`)."""
    chains = _chains()
    models = {name: GraspClassifier.load(chain.model()) for name, chain in chains.items()}
    searches = {"protocol": _protocol_search(), "paper": PAPER_SEARCH}
    protocol_search = searches["protocol"]
    demo = {name: _demo_scene(progress, searches[name], chain) for name, chain in chains.items()}
    volume, demo_cfg = demo["protocol"]
    clf = models["protocol"]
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
    progress(f"protocol detection (deployed chain, 50 x 20, converging): {_shown(protocol)}")
    ref_cfg = dataclasses.replace(demo_cfg, feature_backend="torch")
    reference = _timed_detections(GraspDetector(clf, ref_cfg), volume, runs)
    progress(f"protocol detection, reference features (grid_sample): {_shown(reference)}")
    paper_volume, paper_cfg = demo["paper"]
    paper = _timed_detections(GraspDetector(models["paper"], paper_cfg), paper_volume, 1)
    progress(f"paper detection (paper's chain, 100 x 100): {_shown(paper)}")
    first = _first_detections(progress)

    first_seed = _first_unseen_seed(chains)
    seeds = range(first_seed, first_seed + (2 if quick else 6))
    bases = {name: _held_out_config(models[name]) for name in chains}
    scenes = {name: _held_out_scenes(seeds, bases[name], progress) for name in chains}
    success = {}
    for name in chains:
        success[name] = _geometric_success(models[name], scenes[name], bases[name], searches[name])
        progress(f"geometric success, {name} chain and search: {success[name]}")
    # The paper's chain at the protocol's search: how much of the difference is the chain, how much the search.
    success["paper_chain_protocol_search"] = _geometric_success(
        models["paper"], scenes["paper"], bases["paper"], protocol_search
    )
    progress(f"geometric success, paper chain at the protocol's search: {success['paper_chain_protocol_search']}")
    sweep = {}
    for patience in (0, 3, 5, 10):
        if patience == protocol_search.converge_patience:
            sweep[patience] = success["protocol"]
            continue
        sweep[patience] = _geometric_success(
            clf, scenes["protocol"], bases["protocol"], dataclasses.replace(protocol_search, converge_patience=patience)
        )
        progress(f"50 x 20 with converge_patience {patience}: {sweep[patience]}")
    if out_dir is not None:
        for name, timed in (("protocol", protocol), ("paper", paper)):
            det = timed["detection"]
            write_png(
                out_dir / f"detect_{name}_grasps_on_demo_dlv.png",
                grasps_on_volume(demo[name][0], det.poses, det.scores),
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
        "geometric_success_protocol": success["protocol"]["success"],
        "geometric_success_paper": success["paper"]["success"],
    }
    metric_chains = {k: ("paper" if k.endswith("_paper") else "protocol") for k in metrics}
    params = {
        "chains": {
            name: {
                **chain.to_dict(),
                "held_out_viewpoints": bases[name].viewpoints,
                "held_out_dlv": {"fusion": bases[name].dlv_fusion, "cost_window_px": bases[name].dlv_cost_window_px},
            }
            for name, chain in chains.items()
        },
        "metric_chains": metric_chains,  # which chain each detection row ran on
        "protocol_search": dataclasses.asdict(protocol_search),
        "paper_search": dataclasses.asdict(PAPER_SEARCH),
        "demo_volume_shape": list(volume.shape),
        "warmup_s": warmup_s,
        "load_average_protocol_detections": load_protocol,  # 1-minute load before and after them
        "detections": {"protocol": protocol, "reference": reference, "paper": paper},
        "first_detections": first,
        "held_out_seeds": list(seeds),
        "geometric_success": success,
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
